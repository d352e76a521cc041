"""The serial arm's kinematic chain as a sequence of small sympy assignments (a tape).

:func:`_chain` builds the frames of the links from the base to the tool; with
``let = _inline`` it returns plain sympy expressions (the model that
:meth:`SerialMDH.constraint_expressions` gives the generic helper), with a
:class:`_Tape` it records each frame as a named assignment, which is what the
plugin's own code generator prints.  Each parameter and joint also records how
it moves the distal part of the arm (a turn about a world axis through a
point, or a shift along a direction): the derivatives follow from that in
closed form.
"""

from __future__ import annotations

import functools

BASE_NAMES = ("base_x", "base_y", "base_z", "base_rz", "base_ry", "base_rx")
TOOL_NAMES = ("tool_x", "tool_y", "tool_z")
TOOL_ROTATION_NAMES = ("tool_rz", "tool_ry", "tool_rx")

def _inline(name, expr):
    """``let`` of the sympy model: keep the expression itself."""
    return expr


class _Tape:
    """Straight-line code: every ``let`` becomes a named assignment of a small expression."""

    def __init__(self):
        import sympy as sp

        self.sp = sp
        self.items: list = []          # (symbol, expression)
        self.names: set = set()

    def __call__(self, name, expr):
        sp = self.sp
        expr = sp.sympify(expr)
        if expr.is_Atom or (expr.is_Mul and len(expr.args) == 2 and expr.args[0] == -1
                            and expr.args[1].is_Symbol):
            return expr                # a number, a symbol or its negative: no assignment
        base, k = name, 1
        while name in self.names:
            k += 1
            name = f"{base}_{k}"
        self.names.add(name)
        sym = sp.Symbol(name, real=True)
        self.items.append((sym, expr))
        return sym

    def vec(self, name, exprs):
        return [self(f"{name}_{j}", e) for j, e in enumerate(exprs)]

    def mat(self, name, rows):
        return [[self(f"{name}_{i}{j}", rows[i][j]) for j in range(3)] for i in range(3)]


def _rot(axis, c, s):
    if axis == "x":
        return [[1, 0, 0], [0, c, -s], [0, s, c]]
    if axis == "y":
        return [[c, 0, s], [0, 1, 0], [-s, 0, c]]
    return [[c, -s, 0], [s, c, 0], [0, 0, 1]]


def _matmul(A, B):
    return [[sum(A[i][k] * B[k][j] for k in range(3)) for j in range(3)] for i in range(3)]


def _matvec(A, x):
    return [sum(A[i][k] * x[k] for k in range(3)) for i in range(3)]


def _col(A, j):
    return [A[0][j], A[1][j], A[2][j]]


def _cross(a, b):
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def _chain(mech, d, s, let):
    """Frames of the arm: the tool point ``p``, the tool frame ``R`` and, per parameter and
    joint, how it moves the distal part (``('rot', axis, centre)`` or ``('shift', direction)``)."""
    import sympy as sp

    cos, sin = sp.cos, sp.sin
    motion = {}
    cz, sz = let("_cbrz", cos(d["base_rz"])), let("_sbrz", sin(d["base_rz"]))
    cy, sy = let("_cbry", cos(d["base_ry"])), let("_sbry", sin(d["base_ry"]))
    cx, sx = let("_cbrx", cos(d["base_rx"])), let("_sbrx", sin(d["base_rx"]))
    Rzy = _matmul(_rot("z", cz, sz), _rot("y", cy, sy))
    R = _tape_mat(let, "_R0", _matmul(Rzy, _rot("x", cx, sx)))
    o = [d["base_x"], d["base_y"], d["base_z"]]
    for k, name in enumerate(("base_x", "base_y", "base_z")):
        motion[name] = ("shift", [1 if j == k else 0 for j in range(3)])
    motion["base_rz"] = ("rot", [0, 0, 1], o)
    motion["base_ry"] = ("rot", [-sz, cz, 0], o)
    motion["base_rx"] = ("rot", [Rzy[0][0], Rzy[1][0], Rzy[2][0]], o)
    for i, kind in enumerate(mech.joints, start=1):
        q = s[f"q{i}"]
        alpha, a, theta, dist = (d[f"{k}{i}"] for k in ("alpha", "a", "theta", "d"))
        angle, offset = (theta + q, dist) if kind == "R" else (theta, dist + q)
        ca, sa = let(f"_ca{i}", cos(alpha)), let(f"_sa{i}", sin(alpha))
        ct, st = let(f"_ct{i}", cos(angle)), let(f"_st{i}", sin(angle))
        x_prev, y_prev, z_prev = _col(R, 0), _col(R, 1), _col(R, 2)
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
    tool = [d[n] for n in TOOL_NAMES]
    p = [let(f"_p_{j}", o[j] + sum(R[j][k] * tool[k] for k in range(3))) for j in range(3)]
    for k, name in enumerate(TOOL_NAMES):
        motion[name] = ("shift", _col(R, k))
    if mech.tool_orientation:
        tz, tsz = let("_ctrz", cos(d["tool_rz"])), let("_strz", sin(d["tool_rz"]))
        ty, tsy = let("_ctry", cos(d["tool_ry"])), let("_stry", sin(d["tool_ry"]))
        tx, tsx = let("_ctrx", cos(d["tool_rx"])), let("_strx", sin(d["tool_rx"]))
        Tzy = _matmul(_rot("z", tz, tsz), _rot("y", ty, tsy))
        motion["tool_rz"] = ("rot", _col(R, 2), p)
        motion["tool_ry"] = ("rot", _matvec(R, [-tsz, tz, 0]), p)
        motion["tool_rx"] = ("rot", _matvec(R, [Tzy[0][0], Tzy[1][0], Tzy[2][0]]), p)
        R = _tape_mat(let, "_Rt", _matmul(R, _matmul(Tzy, _rot("x", tx, tsx))))
    return {"p": p, "R": R, "motion": motion}


def _tape_mat(let, name, rows):
    return [[let(f"{name}_{i}{j}", rows[i][j]) for j in range(3)] for i in range(3)]


def _rodrigues(v, let):
    """``R = I + A [r]x + B [r]x^2`` of the measured rotation vector, with ``A = sin t / t``,
    ``B = (1 - cos t) / t^2`` as functions of ``u = t^2`` that are finite at 0."""
    fn = _sympy_functions()
    r = [v["rx"], v["ry"], v["rz"]]
    u = let("_u", r[0] ** 2 + r[1] ** 2 + r[2] ** 2)
    A, B = let("_rodA", fn["RodA"](u)), let("_rodB", fn["RodB"](u))
    K = [[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]]
    K2 = _matmul(K, K)
    Rm = [[(1 if i == j else 0) + A * K[i][j] + B * K2[i][j] for j in range(3)] for i in range(3)]
    return {"R": _tape_mat(let, "_Rm", Rm), "A": A, "B": B, "u": u, "K": K, "K2": K2, "r": r}


def _orientation_error(Re, Rm, let):
    """``vee(skew(E))`` with ``E = Re^T Rm``: zero at a match, the error's rotation vector to
    first order (in the tool frame); and ``E``."""
    E = [[let(f"_E_{a}{b}", sum(Re[k][a] * Rm[k][b] for k in range(3))) for b in range(3)]
         for a in range(3)]
    return [(E[2][1] - E[1][2]) / 2, (E[0][2] - E[2][0]) / 2, (E[1][0] - E[0][1]) / 2], E


@functools.cache
def _sympy_functions():
    """sympy functions of ``u = angle^2`` (Rodrigues' coefficients) that print as numpy helpers."""
    import sympy as sp

    def make(name, helper, derivative=None):
        def fdiff(self, argindex=1):
            if derivative is None:
                raise NotImplementedError(f"{name}: second derivatives are not needed")
            return funcs[derivative](self.args[0])

        def _numpycode(self, printer):
            return f"{helper}({printer._print(self.args[0])})"

        return type(name, (sp.Function,), {"nargs": 1, "fdiff": fdiff, "_numpycode": _numpycode})

    funcs = {}
    funcs["RodDA"] = make("RodDA", "_rod_da")
    funcs["RodDB"] = make("RodDB", "_rod_db")
    funcs["RodA"] = make("RodA", "_rod_a", "RodDA")
    funcs["RodB"] = make("RodB", "_rod_b", "RodDB")

    def _numpycode(self, printer):
        k = int(self.args[0])
        return f"_rotation_vector({', '.join(printer._print(a) for a in self.args[1:])})[{k}]"

    funcs["RotVec"] = type("RotVec", (sp.Function,), {"nargs": 10, "_numpycode": _numpycode})
    return funcs
