"""Serial arms in modified Denavit-Hartenberg parameters (Craig), measured at a tool point.

An n-joint arm: link ``i`` is ``A_i = Rx(alpha_i) Tx(a_i) Rz(theta_i + q_i) Tz(d_i)``
for a revolute joint and ``Rx(alpha_i) Tx(a_i) Rz(theta_i) Tz(d_i + q_i)`` for a
prismatic one.  The arm stands on a base frame
``T_base = Trans(base_x, base_y, base_z) Rz(base_rz) Ry(base_ry) Rx(base_rx)`` in
the measuring instrument's (world) frame and carries a tool point
``(tool_x, tool_y, tool_z)`` in the frame of the last link::

    p = T_base A_1(q_1) ... A_n(q_n) [tool; 1]

Parameters, in this order: ``alpha1, a1, theta1, d1, ..., alphan, an, thetan, dn,
base_x, base_y, base_z, base_rz, base_ry, base_rx, tool_x, tool_y, tool_z`` (and
``tool_rz, tool_ry, tool_rx`` with ``tool_orientation: true``: the tool frame is
then ``Trans(tool) Rz Ry Rx``).  Inputs ``q1 ... qn`` (angles of revolute, lengths of
prismatic joints).  Units: mm and rad.

Design options
--------------
joints : list of ``R``/``P`` (or ``revolute``/``prismatic``), or a string like ``RRPRRR``
    The joint types; default: as many revolute joints as the nominal has ``alpha``'s.
measure : ``position`` (default) or ``pose``
    ``position``: outputs ``x, y, z`` (the tool point), constraints measured minus
    computed (mm); the model is explicit.  ``pose``: also ``rx, ry, rz``, the
    measured orientation of the tool frame as a rotation vector (``R = exp([r]x)``);
    the orientation constraints are ``vee(skew(R_model^T R_measured))``
    (``= sin(angle) * axis`` of the remaining rotation, in the tool frame: the
    rotation vector of the error to first order, smooth, zero at a match).
tool_orientation : bool (default false; ``pose`` only)
    Add the tool frame's orientation ``tool_rz, tool_ry, tool_rx`` to the parameters.

Code generation
---------------
:meth:`SerialMDH.constraints` and :meth:`SerialMDH.outputs` give the model as sympy
expressions, as every :class:`~mechcal.mechanisms.symbolic.SymbolicMechanism` does.
Differentiating the nested product of a 6-joint chain symbolically and eliminating
common subexpressions takes sympy minutes, so this plugin generates its numpy code
from the same link expressions written as a sequence of small assignments (the
frames of the links), with the derivatives in closed form: a parameter that turns
the distal part of the arm about a world axis ``w`` through ``c`` moves the tool
point by ``w x (p - c)`` and turns the tool frame by ``w``; one that shifts it along
``u`` moves the point by ``u``.  The generated module has the same functions as the
generic helper's, is cached the same way (keyed by this file's source and the
options) and accepts a design ``d`` of shape ``(p,)`` or a population ``(p, P, 1)``.
The tests check it against the generic sympy derivation on small arms and against
central differences.

Kinematics
----------
Forward kinematics come from the generated code (:meth:`outputs`).  Inverse
kinematics are local: Newton's method from ``S0`` or from all joints at zero, for
a square system (a 6-joint arm measured in pose); least-squares Newton steps of
minimum norm for a redundant one (e.g. 6 joints measured in position), which
converge to *a* nearby solution of the redundant set.  Serial arms need neither
for calibration: data are joint readings with measured tool positions.
"""

from __future__ import annotations

import inspect
import re
import sys
from typing import Annotated, Literal

from pydantic import BeforeValidator, model_validator

from ...core.frames import FramePoint, Frames
from ...errors import UserError
from ...hookspecs import hookimpl
from ...io.designs import options_of, packaged_design
from ...io.models import Model, show
from ..chain_code import _HELPERS, _SERIES_U, ChainKinematics, _rotation_vector
from ..chain_code.tape import rotation_vector_expressions
from ..symbolic import SymbolicMechanism
from .chain import (
    BASE_NAMES,
    TOOL_NAMES,
    TOOL_ROTATION_NAMES,
    _chain,
    _inline,
    _orientation_error,
    _rodrigues,
)
from .codegen import generate_serial_source

__all__ = ["SerialMDH", "SerialOptions", "parameter_names", "parameter_kinds", "parse_joints",
           "_HELPERS", "_SERIES_U", "_rotation_vector"]

MEASURES = ("position", "pose")
_JOINT_WORDS = {"r": "R", "revolute": "R", "p": "P", "prismatic": "P"}
#: Bump when the generated code of this plugin changes shape.
SERIAL_GENERATOR_VERSION = "2"


def parameter_names(n: int, tool_orientation: bool = False) -> tuple[str, ...]:
    """``alpha1, a1, theta1, d1, ..., base_x ... base_rx, tool_x, tool_y, tool_z`` (+ tool angles)."""
    names = [f"{k}{i}" for i in range(1, n + 1) for k in ("alpha", "a", "theta", "d")]
    names += list(BASE_NAMES) + list(TOOL_NAMES)
    if tool_orientation:
        names += list(TOOL_ROTATION_NAMES)
    return tuple(names)


def parameter_kinds(n: int, tool_orientation: bool = False) -> tuple[str, ...]:
    kinds = ["angle", "length", "angle", "length"] * n
    kinds += ["length"] * 3 + ["angle"] * 3 + ["length"] * 3
    if tool_orientation:
        kinds += ["angle"] * 3
    return tuple(kinds)


def parse_joints(value) -> tuple[str, ...]:
    """``[R, R, P]``, ``[revolute, prismatic]`` or ``"RRP"`` -> ``('R', 'R', 'P')``."""
    if isinstance(value, str):
        items = [value] if value.lower() in _JOINT_WORDS and len(value) > 1 else list(value)
    elif isinstance(value, (list, tuple)):
        items = list(value)
    else:
        raise ValueError(f"expected a list like [R, R, P] or a string like 'RRP', got {show(value)}")
    out = []
    for item in items:
        key = str(item).strip().lower()
        if key not in _JOINT_WORDS:
            raise ValueError(f"joint type must be R, P, revolute or prismatic, got {show(item)}")
        out.append(_JOINT_WORDS[key])
    if not out:
        raise ValueError("an arm needs at least one joint")
    if len(out) > 64:
        raise ValueError(f"{len(out)} joints: at most 64")
    return tuple(out)


class SerialOptions(Model):
    """Design options of a serial arm."""

    #: Joint types; default: as many revolute joints as the nominal has alpha's.
    joints: Annotated[tuple[str, ...], BeforeValidator(parse_joints)] | None = None
    measure: Literal["position", "pose"] = "position"
    tool_orientation: bool = False

    @model_validator(mode="after")
    def _orientation_needs_pose(self):
        if self.tool_orientation and self.measure != "pose":
            raise ValueError("tool_orientation: true needs 'measure: pose' (the tool's orientation "
                             "is observable only then)")
        return self


class SerialMDH(ChainKinematics, SymbolicMechanism):
    """An n-joint serial arm in modified DH parameters, base pose and tool point."""

    name = "serial_mdh"
    description = ("serial arm, modified DH (Craig), revolute/prismatic joints, base pose, tool point; "
                   "tool position or pose measured; mm, rad")
    options_model = SerialOptions

    def __init__(self, design):
        options = options_of(type(self), design)
        joints = options.joints
        if joints is None:
            alphas = [k for k in design.nominal if re.fullmatch(r"alpha[1-9][0-9]*", k)]
            if not alphas:
                raise UserError("give 'joints' (e.g. [R, R, R, R, R, R]) or nominal alpha1, a1, ...",
                                design.source)
            joints = ("R",) * len(alphas)
        self.joints = tuple(joints)
        self.measure = options.measure
        self.tool_orientation = options.tool_orientation
        n = len(joints)
        self.parameters = dict(zip(parameter_names(n, self.tool_orientation),
                                   parameter_kinds(n, self.tool_orientation)))
        self.inputs = {f"q{i}": "angle" if j == "R" else "length" for i, j in enumerate(joints, start=1)}
        outs = ("x", "y", "z") + (("rx", "ry", "rz") if self.measure == "pose" else ())
        self.outputs = {o: "length" if k < 3 else "angle" for k, o in enumerate(outs)}
        pose = self.measure == "pose"
        self.frames = Frames(base=BASE_NAMES, points=(FramePoint(
            outputs=("x", "y", "z"), parameters=TOOL_NAMES,
            rotation_outputs=("rx", "ry", "rz") if pose else None,
            rotation_parameters=TOOL_ROTATION_NAMES if self.tool_orientation else None),))
        super().__init__(design)

    @classmethod
    def default_design(cls):
        """A UR10-like 6R arm (``designs/serial_ur10.yaml``)."""
        return packaged_design("mechcal.mechanisms", "designs/serial_ur10.yaml", cls)

    def generate(self) -> str:
        # Symbolic differentiation of a 6-joint chain takes sympy minutes: the plugin's own
        # closed-form derivatives through the shared printer (see .codegen).
        return generate_serial_source(self)

    def source_text(self) -> str:
        # The generated code depends on every module of this package and of the shared chain code.
        shared = "mechcal.mechanisms.chain_code"
        modules = [sys.modules[__name__]] + [sys.modules[f"{__name__}.{m}"] for m in ("chain", "codegen")] \
            + [sys.modules[f"{shared}.{m}"] for m in ("tape", "derive", "helpers")]
        return "\n".join(inspect.getsource(m) for m in modules)

    def cache_token(self) -> str:
        return (f"joints={''.join(self.joints)};measure={self.measure};"
                f"tool_orientation={self.tool_orientation};serial={SERIAL_GENERATOR_VERSION}")

    @property
    def n_joints(self) -> int:
        return len(self.joints)

    # --------------------------------------------------------------- sympy model
    def constraint_expressions(self, d, s, v):
        """Measured minus computed tool point (and orientation error), as sympy expressions."""
        kin = _chain(self, d, s, _inline)
        f = [v[k] - kin["p"][j] for j, k in enumerate(("x", "y", "z"))]
        if self.measure == "pose":
            f += _orientation_error(kin["R"], _rodrigues(v, _inline)["R"], _inline)[0]
        return f

    def forward_expressions(self, d, s):
        """Forward kinematics: the tool point (and the tool frame's rotation vector)."""
        kin = _chain(self, d, s, _inline)
        out = list(kin["p"])
        if self.measure == "pose":
            out += rotation_vector_expressions(kin["R"])
        return out


@hookimpl
def mechcal_register(registry):
    registry.add_mechanism(SerialMDH)
