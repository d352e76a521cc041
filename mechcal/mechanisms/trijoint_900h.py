"""Trijoint 900H: planar 2-DOF hybrid machining centre (the paper's reference machine).

Two linear guides start at ``P2 = (x1P2, y1P2)`` and ``P5 = (x1P5, y1P5)`` with
directions ``beta2``, ``beta5``; carriages 2 and 5 move along them by
``s12``, ``s15``.  Arm 4 pivots on carriage 5 at ``O54``; arm 3 (``l3``) joins
carriage 2 at ``O23`` to arm 4 at distance ``l4`` from ``O54``.  The spindle
centre ``V`` sits at ``(x4V, y4V)`` in arm 4's frame.  With ``D = O23 - O54``
and ``r = |D|``::

    gamma = sign * arccos((l4^2 + r^2 - l3^2) / (2 l4 r))
    delta = atan2(e5 x D, e5 . D)
    theta = beta5 + delta - gamma
    xV = O54x + (l4 - x4V) cos(theta) + y4V sin(theta)
    yV = O54y + (l4 - x4V) sin(theta) - y4V cos(theta)

Constraints per pose: ``xV_measured - xV``, ``yV_measured - yV`` (mm).
Units: mm and rad.  Option ``assembly_mode``: ``+1`` or ``-1`` (the sign of gamma).
"""

from __future__ import annotations

from importlib import resources

import numpy as np

from ..core.design import load_design
from ..errors import DomainError, UserError, describe_rows
from ..hookspecs import hookimpl
from .symbolic import SymbolicMechanism

PARAMETERS = ("x1P2", "y1P2", "x1P5", "y1P5", "beta2", "beta5", "l3", "l4", "x4V", "y4V")
KINDS = ("length",) * 4 + ("angle",) * 2 + ("length",) * 4


class Trijoint900H(SymbolicMechanism):
    """Trijoint 900H, calibrated from spindle positions on a pin plate."""

    name = "trijoint_900h"
    description = "Trijoint 900H planar hybrid machining centre (2 guides, 2 arms); mm, rad"
    option_names = ("assembly_mode",)

    parameter_names = PARAMETERS
    parameter_kinds = KINDS
    input_names = ("s12", "s15")
    input_kinds = ("length", "length")
    output_names = ("xV", "yV")
    output_kinds = ("length", "length")
    constraint_names = ("xV", "yV")
    constraint_kinds = ("length", "length")

    def __init__(self, design):
        mode = design.options.get("assembly_mode", 1)
        if isinstance(mode, bool) or mode not in (1, -1):
            raise UserError(f"must be +1 or -1, got {mode!r}", f"{design.source}: assembly_mode")
        self.assembly_mode = int(mode)
        super().__init__(design)

    @classmethod
    def default_design(cls):
        ref = resources.files("mechcal.mechanisms") / "designs" / "trijoint_900h.yaml"
        with resources.as_file(ref) as path:
            return load_design(path, cls.option_names)

    def cache_token(self):
        return f"assembly_mode={self.assembly_mode}"

    # --------------------------------------------------------------- symbolic
    def _geometry(self, d, s):
        import sympy as sp

        o23 = (d["x1P2"] + s["s12"] * sp.cos(d["beta2"]), d["y1P2"] + s["s12"] * sp.sin(d["beta2"]))
        o54 = (d["x1P5"] + s["s15"] * sp.cos(d["beta5"]), d["y1P5"] + s["s15"] * sp.sin(d["beta5"]))
        Dx, Dy = o23[0] - o54[0], o23[1] - o54[1]
        r = sp.sqrt(Dx**2 + Dy**2)
        cos_gamma = (d["l4"] ** 2 + r**2 - d["l3"] ** 2) / (2 * d["l4"] * r)
        return o54, Dx, Dy, r, cos_gamma

    def outputs(self, d, s):
        import sympy as sp

        o54, Dx, Dy, r, cos_gamma = self._geometry(d, s)
        c5, s5 = sp.cos(d["beta5"]), sp.sin(d["beta5"])
        gamma = self.assembly_mode * sp.acos(cos_gamma)
        delta = sp.atan2(c5 * Dy - s5 * Dx, c5 * Dx + s5 * Dy)
        theta = d["beta5"] + delta - gamma
        a = d["l4"] - d["x4V"]
        xV = o54[0] + a * sp.cos(theta) + d["y4V"] * sp.sin(theta)
        yV = o54[1] + a * sp.sin(theta) - d["y4V"] * sp.cos(theta)
        return [xV, yV]

    def constraints(self, d, s, v):
        xV, yV = self.outputs(d, s)
        return [v["xV"] - xV, v["yV"] - yV]

    def domain(self, d, s, v):
        _, _, _, r, cos_gamma = self._geometry(d, s)
        return [(cos_gamma, -1.0, 1.0), (r, 1e-9, np.inf)]

    # --------------------------------------------------------------- closed-form inverse
    def _inverse(self, d, V):
        """Carriage positions for spindle positions ``V`` (closed form).

        ``O54`` is where guide 5 meets the circle of radius ``|O54 V|`` around
        ``V``; then ``A`` follows, and ``O23`` is where guide 2 meets the circle
        of radius ``l3`` around ``A``.  Of each pair of intersections the
        machine works on the one nearer the start of the guide (each carriage
        trails the point it drives), which is the branch of the design's
        workspace.  A target whose solution does not return to it through the
        forward kinematics in this assembly mode is reported as unreachable.
        """
        x1P2, y1P2, x1P5, y1P5, beta2, beta5, l3, l4, x4V, y4V = d
        e2 = np.array([np.cos(beta2), np.sin(beta2)])
        e5 = np.array([np.cos(beta5), np.sin(beta5)])
        P2, P5 = np.array([x1P2, y1P2]), np.array([x1P5, y1P5])
        a = l4 - x4V
        with np.errstate(invalid="ignore"):
            s15 = _near_root(V - P5, e5, np.hypot(a, y4V))
            o54 = P5 + s15[:, None] * e5
            rel = V - o54
            theta = np.arctan2(rel[:, 1], rel[:, 0]) - np.arctan2(-y4V, a)
            A = o54 + l4 * np.stack([np.cos(theta), np.sin(theta)], axis=1)
            s12 = _near_root(A - P2, e2, l3)
            S = np.stack([s12, s15], axis=1)
            ok = np.isfinite(S).all(axis=1)
            back = self._code.forward(d, np.where(ok[:, None], S, 0.0))
            dom, low, high = self._code.domain(d, np.where(ok[:, None], S, 0.0), V)
            ok &= np.abs(back - V).max(axis=1) <= 1e-6 * (1.0 + np.abs(V).max(axis=1))
            ok &= ((dom >= low) & (dom <= high)).all(axis=1)
        if not ok.all():
            rows = np.flatnonzero(~ok)
            raise DomainError(
                f"{len(rows)} target(s) unreachable by {self.name} in assembly mode "
                f"{self.assembly_mode:+d}: rows {describe_rows(rows)}", rows)
        return S

    def _initial_outputs(self, d, S):
        return self._code.forward(d, S)


def _near_root(w, e, radius):
    """The smaller ``t`` with ``|w - t e| = radius`` (NaN where the line misses the circle)."""
    we = w @ e
    return we - np.sqrt(we**2 - np.einsum("ij,ij->i", w, w) + radius**2)


@hookimpl
def mechcal_mechanisms():
    return [Trijoint900H]
