"""The orientation's form in a data file's header: one step shared by every reader (docs/data.md).

A mechanism measured in pose (``serial_mdh`` and ``urdf`` with ``measure:
pose``) has orientation outputs ``rx, ry, rz``, a rotation vector (its
frames declare them: :class:`mechcal.core.frames.FramePoint`).  A file may
give the orientation in one of three forms, one form per file:

=====================  ===================  ===============================================
form                   columns              unit
=====================  ===================  ===============================================
``rotation_vector``    ``rx ry rz``         the file's angle unit
``rpy``                ``roll pitch yaw``   the file's angle unit; ``Rz(yaw) Ry(pitch) Rx(roll)``
``quaternion``         ``qw qx qy qz``      none; normalised within 1e-6 of unit norm
=====================  ===================  ===============================================

:func:`orientation_step` reads the header: the form, and the header as the
mechanism's channels (``roll pitch yaw`` -> ``rx ry rz``), on which the
readers then check for missing, unknown and unmeasured columns.  After the
values are read, :meth:`OrientationStep.rotation_vectors` turns the form's
columns into the rotation vector, in the file's angle unit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core import units as _units
from ..core.rotations import QUATERNION_TOLERANCE, quaternion_norm_error, quaternion_to_rotvec, rpy_to_rotvec
from ..errors import UserError

__all__ = ["FORMS", "OrientationStep", "orientation_step", "rotation_outputs", "form_columns"]

#: The forms and their columns (the rotation vector's are the mechanism's own output names).
FORMS = {"rpy": ("roll", "pitch", "yaw"), "quaternion": ("qw", "qx", "qy", "qz")}
ROTATION_VECTOR = "rotation_vector"


def rotation_outputs(mechanism) -> tuple:
    """The mechanism's orientation outputs (a rotation vector), from its frames; () if none."""
    for point in mechanism.frames.points if mechanism.frames is not None else ():
        if point.rotation_outputs is not None:
            return tuple(point.rotation_outputs)
    return ()


def form_columns() -> tuple:
    """Every column an orientation form may have besides the rotation vector's."""
    return tuple(c for cols in FORMS.values() for c in cols)


@dataclass(frozen=True)
class OrientationStep:
    """The orientation form of one file (see the module docstring).

    Attributes
    ----------
    form : str
        ``rotation_vector``, ``rpy``, ``quaternion``, or ``""`` (the file gives no orientation).
    targets : tuple of str
        The mechanism's orientation outputs (``rx, ry, rz``), or ().
    columns : tuple of str
        The file's columns of the form.
    """

    form: str = ""
    targets: tuple = ()
    columns: tuple = ()

    @property
    def unit_free(self) -> tuple:
        """Channels whose values carry no angle unit in the file (a quaternion's)."""
        return self.targets if self.form == "quaternion" else ()

    def channels(self, header) -> list:
        """``header`` with the form's columns replaced by the mechanism's orientation outputs."""
        if self.form in ("", ROTATION_VECTOR):
            return list(header)
        out, placed = [], False
        for h in header:
            if h in self.columns:
                if not placed:
                    out += list(self.targets)
                    placed = True
            else:
                out.append(h)
        return out

    def rotation_vectors(self, column, angle_unit: str, locate) -> dict:
        """``{rx: values, ...}`` in ``angle_unit`` from the form's columns (``column(name) -> values``).

        ``locate(row) -> where`` names a row for an error (the line of a CSV file).
        """
        if self.form in ("", ROTATION_VECTOR):
            return {}
        values = [np.asarray(column(c), float) for c in self.columns]
        if self.form == "rpy":
            to_rad = _units.factor(angle_unit, "rad")
            r = rpy_to_rotvec(*(v * to_rad for v in values))
        else:
            off = quaternion_norm_error(*values)
            bad = np.flatnonzero(~(off <= QUATERNION_TOLERANCE))
            if bad.size:
                i = int(bad[0])
                raise UserError(f"quaternion ({', '.join(f'{v[i]:.6g}' for v in values)}) has norm "
                                f"{off[i] + 1.0:.9g}, not 1 within {QUATERNION_TOLERANCE:g} (qw, qx, qy, qz "
                                f"of a rotation); {bad.size} such row(s)", locate(i))
            r = quaternion_to_rotvec(*values)
        back = _units.factor("rad", angle_unit)
        return {t: v * back for t, v in zip(self.targets, r)}


def orientation_step(header, mechanism, at: str) -> OrientationStep:
    """The orientation form of a file with columns ``header`` for ``mechanism`` (one line at ``at``).

    Raises
    ------
    UserError
        Columns of two forms (``rx`` and ``roll``), or a form's column without the others.
    """
    targets = rotation_outputs(mechanism)
    if not targets:
        return OrientationStep()
    names = set(header)
    found = {}
    if names & set(targets):
        found[ROTATION_VECTOR] = targets
    for form, cols in FORMS.items():
        if names & set(cols):
            found[form] = cols
    if len(found) > 1:
        given = [next(c for c in header if c in cols) for cols in found.values()]
        raise UserError(f"the orientation is given in two forms ({' and '.join(map(repr, given))}): one form "
                        f"per file: {', '.join(targets)}, {', '.join(FORMS['rpy'])} or "
                        f"{', '.join(FORMS['quaternion'])}", at)
    if not found:
        return OrientationStep("", targets, ())
    form, cols = next(iter(found.items()))
    if form != ROTATION_VECTOR:
        lacking = [c for c in cols if c not in names]
        if lacking:
            raise UserError(f"missing column(s) {', '.join(map(repr, lacking))} of the orientation as "
                            f"{' '.join(cols)}", at)
    return OrientationStep(form, targets, cols)
