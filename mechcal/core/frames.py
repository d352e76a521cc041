"""Frames a mechanism declares: its base frame and the points (markers, tool points) it is measured at.

A robot stands somewhere in the measuring instrument's frame and is measured
at points fixed on its last link.  Where a mechanism says which parameters
place its base frame and which place each measured point, the engine can
estimate them in closed form before the full fit (:func:`estimate_frames`):
real machines start far from their calibrated values mostly there (a base
frame 0.3 m and 40° away from the instrument's origin, a marker whose
position on the hand nobody measured).

The declaration (``Mechanism.frames``, default ``None``)::

    Frames(base=("base_x", "base_y", "base_z", "base_rz", "base_ry", "base_rx"),
           points=(FramePoint(outputs=("x", "y", "z"),
                              parameters=("tool_x", "tool_y", "tool_z")),))

``base`` are six parameters in the convention ``T = Trans(x, y, z) Rz Ry Rx``
(lengths in the mechanism's length unit, angles in its angle unit); each
point's model position is affine in its three parameters:
``p = T_base (o(s) + R(s) t)`` with ``o``, ``R`` the last link's frame in the
base frame.  A point measured in pose (position and rotation vector) names
its rotation outputs and, where the mechanism has them, the three tool
rotation parameters (``Rz Ry Rx``).
"""

from __future__ import annotations

from dataclasses import dataclass

#: The only base-frame convention so far: translation, then rotations about z, y and x.
CONVENTIONS = ("Trans·Rz·Ry·Rx",)


@dataclass(frozen=True)
class FramePoint:
    """One measured point fixed on the last link.

    Attributes
    ----------
    outputs : tuple of 3 str
        The output columns of its position (``x, y, z`` in the measuring frame).
    parameters : tuple of 3 str
        The parameters of its position in the last link's frame.
    rotation_outputs : tuple of 3 str, optional
        Output columns of the measured orientation (rotation vector), if measured.
    rotation_parameters : tuple of 3 str, optional
        The tool frame's rotation parameters ``(rz, ry, rx)``, if the model has them.
    """

    outputs: tuple
    parameters: tuple
    rotation_outputs: tuple | None = None
    rotation_parameters: tuple | None = None

    def __post_init__(self):
        for name in ("outputs", "parameters", "rotation_outputs", "rotation_parameters"):
            value = getattr(self, name)
            if value is None:
                continue
            value = tuple(value)
            if len(value) != 3 or not all(isinstance(v, str) for v in value):
                raise TypeError(f"FramePoint.{name}: expected three names, got {value!r}")
            object.__setattr__(self, name, value)
        if self.rotation_parameters is not None and self.rotation_outputs is None:
            raise TypeError("FramePoint: rotation_parameters need rotation_outputs (a measured orientation)")


@dataclass(frozen=True)
class Frames:
    """A mechanism's base frame and measured points (see the module docstring).

    Attributes
    ----------
    base : tuple of 6 str
        ``x, y, z, rz, ry, rx`` of the base frame.
    points : tuple of FramePoint
    convention : str
        ``"Trans·Rz·Ry·Rx"``.
    """

    base: tuple
    points: tuple
    convention: str = CONVENTIONS[0]

    def __post_init__(self):
        base, points = tuple(self.base), tuple(self.points)
        if len(base) != 6 or not all(isinstance(b, str) for b in base):
            raise TypeError(f"Frames.base: expected six parameter names, got {base!r}")
        if not points or not all(isinstance(p, FramePoint) for p in points):
            raise TypeError("Frames.points: expected one or more FramePoint")
        if self.convention not in CONVENTIONS:
            raise TypeError(f"Frames.convention: one of {', '.join(CONVENTIONS)}, got {self.convention!r}")
        object.__setattr__(self, "base", base)
        object.__setattr__(self, "points", points)

    @property
    def parameter_names(self) -> tuple:
        """Every parameter the frames place: the base's, then each point's (rotation last)."""
        out = list(self.base)
        for p in self.points:
            out += list(p.parameters) + list(p.rotation_parameters or ())
        return tuple(out)

    def check(self, mechanism) -> list[str]:
        """Problems of this declaration against ``mechanism``'s names (empty if none)."""
        problems = []
        params, outs = set(mechanism.parameter_names), set(mechanism.output_names)
        for n in self.parameter_names:
            if n not in params:
                problems.append(f"frames: {n!r} is not a parameter")
        for p in self.points:
            for n in p.outputs + (p.rotation_outputs or ()):
                if n not in outs:
                    problems.append(f"frames: {n!r} is not an output")
        names = self.parameter_names
        if len(set(names)) != len(names):
            problems.append("frames: a parameter is named twice")
        return problems
