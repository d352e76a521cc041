"""The serial arm's modified DH chain on a tape (:mod:`mechcal.mechanisms.chain_code.tape`).

:func:`_chain` builds the frames of the links from the base to the tool; with
``let = _inline`` it returns plain sympy expressions (the model that
:meth:`SerialMDH.constraint_expressions` gives the generic helper), with a
tape it records each frame as a named assignment, which is what the shared
code generator prints.  Each parameter and joint also records how it moves
the distal part of the arm (a turn about a world axis through a point, or a
shift along a direction): the derivatives follow from that in closed form.
"""

from __future__ import annotations

from ..chain_code.tape import (
    BASE_NAMES,
    TOOL_NAMES,
    TOOL_ROTATION_NAMES,
    base_frame,
    col,
    point_on,
    turn_zyx,
)
from ..chain_code.tape import inline as _inline
from ..chain_code.tape import orientation_error as _orientation_error
from ..chain_code.tape import rodrigues as _rodrigues
from ..chain_code.tape import sympy_functions as _sympy_functions

__all__ = ["BASE_NAMES", "TOOL_NAMES", "TOOL_ROTATION_NAMES", "_chain", "_inline", "_orientation_error",
           "_rodrigues", "_sympy_functions"]


def _chain(mech, d, s, let):
    """Frames of the arm: the tool point ``p``, the tool frame ``R`` and, per parameter and
    joint, how it moves the distal part (``('rot', axis, centre)`` or ``('shift', direction)``)."""
    import sympy as sp

    cos, sin = sp.cos, sp.sin
    motion = {}
    R, o = base_frame(d, let, motion)
    for i, kind in enumerate(mech.joints, start=1):
        q = s[f"q{i}"]
        alpha, a, theta, dist = (d[f"{k}{i}"] for k in ("alpha", "a", "theta", "d"))
        angle, offset = (theta + q, dist) if kind == "R" else (theta, dist + q)
        ca, sa = let(f"_ca{i}", cos(alpha)), let(f"_sa{i}", sin(alpha))
        ct, st = let(f"_ct{i}", cos(angle)), let(f"_st{i}", sin(angle))
        x_prev, y_prev, z_prev = col(R, 0), col(R, 1), col(R, 2)
        motion[f"alpha{i}"] = ("rot", x_prev, o)
        motion[f"a{i}"] = ("shift", x_prev)
        # R' = R Rx(alpha): x' = x, y' = ca y + sa z, z' = -sa y + ca z; o' = o + a x.
        y1 = [ca * y_prev[j] + sa * z_prev[j] for j in range(3)]
        z_new = [let(f"_z{i}_{j}", -sa * y_prev[j] + ca * z_prev[j]) for j in range(3)]
        y1 = [let(f"_yp{i}_{j}", y1[j]) for j in range(3)]
        # R_i = R' Rz(angle): x = ct x' + st y', y = -st x' + ct y', z = z'.
        x_new = [let(f"_x{i}_{j}", ct * x_prev[j] + st * y1[j]) for j in range(3)]
        y_new = [let(f"_y{i}_{j}", -st * x_prev[j] + ct * y1[j]) for j in range(3)]
        o = [let(f"_o{i}_{j}", o[j] + a * x_prev[j] + offset * z_new[j]) for j in range(3)]
        R = [[x_new[r], y_new[r], z_new[r]] for r in range(3)]
        turn = ("rot", z_new, o)
        push = ("shift", z_new)
        motion[f"theta{i}"] = turn
        motion[f"d{i}"] = push
        motion[f"q{i}"] = turn if kind == "R" else push
    p = point_on(let, "_p", R, o, [d[n] for n in TOOL_NAMES])
    for k, name in enumerate(TOOL_NAMES):
        motion[name] = ("shift", col(R, k))
    if mech.tool_orientation:
        R = turn_zyx(let, "t", R, p, [d[n] for n in TOOL_ROTATION_NAMES], TOOL_ROTATION_NAMES, motion)
    return {"p": p, "points": [p], "R": R, "motion": motion}
