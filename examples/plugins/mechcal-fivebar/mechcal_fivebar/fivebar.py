"""A planar five-bar parallel mechanism, written as implicit constraints.

Two base joints ``A_i = (xA_i, yA_i)`` carry proximal links of length ``r_i``
turned by the actuated angles ``s_i`` (plus encoder offsets ``th_i``); distal
links of length ``l_i`` join their ends ``B_i`` at the tool point ``V = (x, y)``::

    B_i = A_i + r_i (cos(s_i + th_i), sin(s_i + th_i))
    |V - B_i|^2 - l_i^2 = 0                                   (i = 1, 2)

Each leg is one constraint; no forward kinematics is given: mechcal solves
``f = 0`` for ``V`` by Newton's method (from :meth:`FiveBar.initial_outputs`).
The constraint is written divided by ``2 l_i``::

    f_i = (|V - B_i|^2 - l_i^2) / (2 l_i)

the same equation (the same poses satisfy it), but a length: to first order
the distance error ``|V - B_i| - l_i`` in mm, so residuals are reported in mm
and unweighted calibration weighs both legs alike.  It stays a polynomial in
``V`` and ``B_i`` (no square root).

Working mode (inverse kinematics): "elbows out", ``B_1`` to the left of the
line ``A_1 -> V`` and ``B_2`` to the right of ``A_2 -> V``.  Assembly mode
(forward kinematics): ``V`` to the left of ``B_1 -> B_2`` (above the elbows).
"""

from __future__ import annotations

import numpy as np

from mechcal.plugin import DomainError, SymbolicMechanism, describe_rows, packaged_design

PARAMETERS = ("xA1", "yA1", "xA2", "yA2", "r1", "r2", "l1", "l2", "th1", "th2")
KINDS = ("length",) * 8 + ("angle",) * 2
#: Side of the line A_i -> V on which the elbow B_i lies (+1: left), per leg.
ELBOW = (+1.0, -1.0)


class FiveBar(SymbolicMechanism):
    """Planar five-bar: two actuated base joints, the tool point on the distal joint."""

    name = "fivebar"
    description = "planar five-bar parallel mechanism, implicit constraints (mechcal-fivebar); mm, rad"

    parameters = dict(zip(PARAMETERS, KINDS))
    inputs = {"s1": "angle", "s2": "angle"}
    outputs = {"x": "length", "y": "length"}
    constraints = {"leg1": "length", "leg2": "length"}   # (|V - B|^2 - l^2) / (2 l): a length, see above

    @classmethod
    def default_design(cls):
        return packaged_design(__package__, "fivebar.yaml", cls)

    # --------------------------------------------------------------- symbolic
    def constraint_expressions(self, d, s, v):
        import sympy as sp

        out = []
        for i in (1, 2):
            angle = s[f"s{i}"] + d[f"th{i}"]
            bx = d[f"xA{i}"] + d[f"r{i}"] * sp.cos(angle)
            by = d[f"yA{i}"] + d[f"r{i}"] * sp.sin(angle)
            out.append(((v["x"] - bx) ** 2 + (v["y"] - by) ** 2 - d[f"l{i}"] ** 2) / (2 * d[f"l{i}"]))
        return out

    # --------------------------------------------------------------- kinematics (numpy)
    @staticmethod
    def _legs(d):
        xA1, yA1, xA2, yA2, r1, r2, l1, l2, th1, th2 = d
        return ((np.array([xA1, yA1]), r1, l1, th1), (np.array([xA2, yA2]), r2, l2, th2))

    def elbows(self, d, S):
        """The distal joints ``B_1``, ``B_2`` ``(n, 2)`` each, at inputs ``S``."""
        S = np.asarray(S, float)
        return [A + r * np.column_stack([np.cos(S[:, i] + th), np.sin(S[:, i] + th)])
                for i, (A, r, _, th) in enumerate(self._legs(d))]

    def inverse_kinematics(self, d, V):
        """Actuated angles for tool points ``V`` (closed form, elbows out).

        ``B_i`` is where the circle of radius ``r_i`` about ``A_i`` meets the
        circle of radius ``l_i`` about ``V``, on the side ``ELBOW[i]`` of the
        line ``A_i -> V``; ``s_i`` is its angle from the offset direction ``th_i``.
        """
        S = np.empty((len(V), 2))
        with np.errstate(invalid="ignore", divide="ignore"):
            for i, (A, r, length, th) in enumerate(self._legs(d)):
                w = V - A
                dist = np.hypot(w[:, 0], w[:, 1])
                a = (r**2 - length**2 + dist**2) / (2 * dist)
                h = np.sqrt(r**2 - a**2)
                u = w / dist[:, None]
                n = np.column_stack([-u[:, 1], u[:, 0]])
                b = a[:, None] * u + ELBOW[i] * h[:, None] * n        # B_i - A_i
                e = np.array([np.cos(th), np.sin(th)])
                S[:, i] = np.arctan2(e[0] * b[:, 1] - e[1] * b[:, 0], b @ e)
        bad = ~np.isfinite(S).all(axis=1)
        if bad.any():
            rows = np.flatnonzero(bad)
            raise DomainError(f"{len(rows)} target(s) out of reach of {self.name}: rows "
                              f"{describe_rows(rows)}", rows)
        return S

    def initial_outputs(self, d, S):
        """Start of Newton's forward kinematics: above the midpoint of ``B_1 B_2``.

        Exact when ``l_1 = l_2``; it also picks the assembly mode (``V`` left of
        ``B_1 -> B_2``).
        """
        B1, B2 = self.elbows(d, S)
        c = B2 - B1
        length = np.hypot(c[:, 0], c[:, 1])
        lbar = 0.5 * (d[6] + d[7])
        height = np.sqrt(np.maximum(lbar**2 - 0.25 * length**2, 0.0))
        normal = np.column_stack([-c[:, 1], c[:, 0]]) / np.where(length > 0, length, 1.0)[:, None]
        return 0.5 * (B1 + B2) + height[:, None] * normal
