"""A serial chain as a sequence of small sympy assignments (a tape), and its frames' building blocks.

A chain's kinematics (``serial_mdh``'s modified DH links, ``urdf``'s joint
origins) are written once with a ``let(name, expression)`` function: with
``let = inline`` they are plain sympy expressions (the model the generic
symbolic helper differentiates), with a :class:`Tape` every frame becomes a
named assignment, which is what :mod:`.derive` prints.  Each parameter and
joint also records how it moves the distal part of the chain, a *motion*:

* ``("rot", w, c)``: a turn about the world axis ``w`` through the point ``c``;
* ``("shift", u)``: a shift along the world direction ``u``;
* ``("shift", u, k)``: a shift of measured point ``k`` alone (a marker's own position).

The derivatives follow from the motions in closed form (:mod:`.derive`).
"""

from __future__ import annotations

import functools

BASE_NAMES = ("base_x", "base_y", "base_z", "base_rz", "base_ry", "base_rx")
TOOL_NAMES = ("tool_x", "tool_y", "tool_z")
TOOL_ROTATION_NAMES = ("tool_rz", "tool_ry", "tool_rx")
ROTATION_OUTPUTS = ("rx", "ry", "rz")


def inline(name, expr):
    """``let`` of the sympy model: keep the expression itself."""
    return expr


class Tape:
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


def rot(axis, c, s):
    """The rotation about a coordinate axis with cosine ``c`` and sine ``s`` (rows)."""
    if axis == "x":
        return [[1, 0, 0], [0, c, -s], [0, s, c]]
    if axis == "y":
        return [[c, 0, s], [0, 1, 0], [-s, 0, c]]
    return [[c, -s, 0], [s, c, 0], [0, 0, 1]]


def matmul(A, B):
    return [[sum(A[i][k] * B[k][j] for k in range(3)) for j in range(3)] for i in range(3)]


def matvec(A, x):
    return [sum(A[i][k] * x[k] for k in range(3)) for i in range(3)]


def col(A, j):
    return [A[0][j], A[1][j], A[2][j]]


def cross(a, b):
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def tape_mat(let, name, rows):
    return [[let(f"{name}_{i}{j}", rows[i][j]) for j in range(3)] for i in range(3)]


def turn_zyx(let, prefix, R, o, angles, names, motion):
    """``R Rz(a) Ry(b) Rx(c)`` (on the tape) for ``angles = (a, b, c)``, turning about ``o``.

    Records the motions of ``names`` (the parameters of ``a, b, c``): about
    ``R``'s z axis, then the turned y axis, then the twice-turned x axis.
    """
    import sympy as sp

    (cz, sz), (cy, sy), (cx, sx) = ((let(f"_c{prefix}{k}", sp.cos(a)), let(f"_s{prefix}{k}", sp.sin(a)))
                                    for k, a in zip("zyx", angles))
    Rzy = matmul(rot("z", cz, sz), rot("y", cy, sy))
    motion[names[0]] = ("rot", col(R, 2), o)
    motion[names[1]] = ("rot", matvec(R, [-sz, cz, 0]), o)
    motion[names[2]] = ("rot", matvec(R, [Rzy[0][0], Rzy[1][0], Rzy[2][0]]), o)
    return tape_mat(let, f"_R{prefix}", matmul(R, matmul(Rzy, rot("x", cx, sx))))


def base_frame(d, let, motion):
    """``T_base = Trans(base_x, base_y, base_z) Rz(base_rz) Ry(base_ry) Rx(base_rx)``: ``(R, o)``."""
    o = [d["base_x"], d["base_y"], d["base_z"]]
    for k, name in enumerate(BASE_NAMES[:3]):
        motion[name] = ("shift", [1 if j == k else 0 for j in range(3)])
    eye = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
    R = turn_zyx(let, "b", eye, o, [d[n] for n in BASE_NAMES[3:]], BASE_NAMES[3:], motion)
    return R, o


def point_on(let, name, R, o, t):
    """``o + R t``: a point fixed in the frame ``(R, o)`` (on the tape as ``name_0..2``)."""
    return [let(f"{name}_{j}", o[j] + sum(R[j][k] * t[k] for k in range(3))) for j in range(3)]


def rodrigues(v, let, names=ROTATION_OUTPUTS):
    """``R = I + A [r]x + B [r]x^2`` of the measured rotation vector, with ``A = sin t / t``,
    ``B = (1 - cos t) / t^2`` as functions of ``u = t^2`` that are finite at 0."""
    fn = sympy_functions()
    r = [v[n] for n in names]
    u = let("_u", r[0] ** 2 + r[1] ** 2 + r[2] ** 2)
    A, B = let("_rodA", fn["RodA"](u)), let("_rodB", fn["RodB"](u))
    K = [[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]]
    K2 = matmul(K, K)
    Rm = [[(1 if i == j else 0) + A * K[i][j] + B * K2[i][j] for j in range(3)] for i in range(3)]
    return {"R": tape_mat(let, "_Rm", Rm), "A": A, "B": B, "u": u, "K": K, "K2": K2, "r": r}


def orientation_error(Re, Rm, let):
    """``vee(skew(E))`` with ``E = Re^T Rm``: zero at a match, the error's rotation vector to
    first order (in the tool frame); and ``E``."""
    E = [[let(f"_E_{a}{b}", sum(Re[k][a] * Rm[k][b] for k in range(3))) for b in range(3)]
         for a in range(3)]
    return [(E[2][1] - E[1][2]) / 2, (E[0][2] - E[2][0]) / 2, (E[1][0] - E[0][1]) / 2], E


@functools.cache
def sympy_functions():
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


def rotation_vector_expressions(R):
    """The rotation vector of the frame ``R`` as three sympy expressions (printed as one helper call)."""
    RotVec = sympy_functions()["RotVec"]
    flat = [R[i][j] for i in range(3) for j in range(3)]
    return [RotVec(k, *flat) for k in range(3)]
