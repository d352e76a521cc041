"""The Trijoint 900H's error axes for the compensation stage's extended model (its ``error_axes()``).

The carriages run on two linear guides.  A guide that is not straight moves
its carriage point (``O23`` on guide 2, ``O54`` on guide 5) perpendicularly
to the guide, by ``t`` (positive to the left of the guide's direction,
``(-sin beta, cos beta)``: the convention of the simulator's guide
deviation); the drives may have a periodic error along the guide.  So the
axes are

======  =========================  ==============================
input   straightness enters as     drive error
======  =========================  ==============================
s12     auxiliary input ``t12``    yes, added to ``s12``
s15     auxiliary input ``t15``    yes, added to ``s15``
======  =========================  ==============================

and the base model is the Trijoint with the two lateral carriage coordinates
as extra inputs (:func:`lateral_class`: ``O23 = P2 + s12 e2 + t12 n2``,
``O54 = P5 + s15 e5 + t15 n5``; with ``t = 0`` exactly the plain model).
:meth:`Trijoint900H.error_axes` declares them (the capability every mechanism
may declare: :mod:`mechcal.core.capabilities`).
"""

from __future__ import annotations

from functools import lru_cache

from ..core.compensation.extended import ErrorAxes, ErrorAxis
from ..core.mechanism import Mechanism


class _Lateral:
    """The Trijoint 900H with the carriages' lateral deviations ``t12``, ``t15`` as inputs (mixed into the
    Trijoint's class by :func:`lateral_class`, so that this module does not import the Trijoint's)."""

    name = "trijoint_900h_lateral"
    description = "Trijoint 900H with lateral carriage coordinates t12, t15 (extended model's base)"
    inputs = {"s12": "length", "s15": "length", "t12": "length", "t15": "length"}

    def _geometry(self, d, s):
        import sympy as sp

        n2 = (-sp.sin(d["beta2"]), sp.cos(d["beta2"]))
        n5 = (-sp.sin(d["beta5"]), sp.cos(d["beta5"]))
        o23 = (d["x1P2"] + s["s12"] * sp.cos(d["beta2"]) + s["t12"] * n2[0],
               d["y1P2"] + s["s12"] * sp.sin(d["beta2"]) + s["t12"] * n2[1])
        o54 = (d["x1P5"] + s["s15"] * sp.cos(d["beta5"]) + s["t15"] * n5[0],
               d["y1P5"] + s["s15"] * sp.sin(d["beta5"]) + s["t15"] * n5[1])
        Dx, Dy = o23[0] - o54[0], o23[1] - o54[1]
        r = sp.sqrt(Dx**2 + Dy**2)
        cos_gamma = (d["l4"] ** 2 + r**2 - d["l3"] ** 2) / (2 * d["l4"] * r)
        return o54, Dx, Dy, r, cos_gamma

    # Four inputs for two outputs: no inverse kinematics (the extended model solves for s12, s15).
    inverse_kinematics = Mechanism.inverse_kinematics
    initial_inputs = Mechanism.initial_inputs


@lru_cache(maxsize=None)
def lateral_class(trijoint: type) -> type:
    """The Trijoint class ``trijoint`` with the lateral carriage coordinates as inputs."""
    namespace = {"__module__": __name__, "__doc__": _Lateral.__doc__}
    return type("TrijointLateral", (_Lateral, trijoint), namespace)


def error_axes(mechanism) -> ErrorAxes:
    """The Trijoint 900H's axes: straightness of both guides (lateral carriage coordinates), both drives."""
    # Built when first needed (its code is generated once, then cached in memory and on disk).
    return ErrorAxes(lambda: lateral_class(type(mechanism))(mechanism.design),
                     (ErrorAxis("s12", straightness="t12"), ErrorAxis("s15", straightness="t15")))
