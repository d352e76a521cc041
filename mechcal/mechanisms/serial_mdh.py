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

import functools
import inspect
import re

import numpy as np

from ..core.design import packaged_design
from ..core.mechanism import Mechanism
from ..errors import DomainError, UserError, describe_rows
from ..hookspecs import hookimpl
from .symbolic import SymbolicMechanism, compiled_module

MEASURES = ("position", "pose")
_JOINT_WORDS = {"r": "R", "revolute": "R", "p": "P", "prismatic": "P"}
BASE_NAMES = ("base_x", "base_y", "base_z", "base_rz", "base_ry", "base_rx")
TOOL_NAMES = ("tool_x", "tool_y", "tool_z")
TOOL_ROTATION_NAMES = ("tool_rz", "tool_ry", "tool_rx")
#: Bump when the generated code of this plugin changes shape.
SERIAL_GENERATOR_VERSION = "1"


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


def parse_joints(value, where: str) -> tuple[str, ...]:
    """``[R, R, P]``, ``[revolute, prismatic]`` or ``"RRP"`` -> ``('R', 'R', 'P')``."""
    if isinstance(value, str):
        items = [value] if value.lower() in _JOINT_WORDS and len(value) > 1 else list(value)
    elif isinstance(value, (list, tuple)):
        items = list(value)
    else:
        raise UserError(f"expected a list like [R, R, P] or a string like 'RRP', got {value!r}", where)
    out = []
    for item in items:
        key = str(item).strip().lower()
        if key not in _JOINT_WORDS:
            raise UserError(f"joint type must be R, P, revolute or prismatic, got {item!r}", where)
        out.append(_JOINT_WORDS[key])
    if not out:
        raise UserError("an arm needs at least one joint", where)
    return tuple(out)


class SerialMDH(SymbolicMechanism):
    """An n-joint serial arm in modified DH parameters, base pose and tool point."""

    name = "serial_mdh"
    description = ("serial arm, modified DH (Craig), revolute/prismatic joints, base pose, tool point; "
                   "tool position or pose measured; mm, rad")
    option_names = ("joints", "measure", "tool_orientation")

    def __init__(self, design):
        where = design.source
        if "joints" in design.options:
            joints = parse_joints(design.options["joints"], f"{where}: joints")
        else:
            alphas = [k for k in design.nominal if re.fullmatch(r"alpha[1-9][0-9]*", k)]
            if not alphas:
                raise UserError("give 'joints' (e.g. [R, R, R, R, R, R]) or nominal alpha1, a1, ...",
                                where)
            joints = ("R",) * len(alphas)
        measure = design.options.get("measure", "position")
        if measure not in MEASURES:
            raise UserError(f"must be one of {', '.join(MEASURES)}, got {measure!r}", f"{where}: measure")
        tool_rot = design.options.get("tool_orientation", False)
        if not isinstance(tool_rot, bool):
            raise UserError(f"must be true or false, got {tool_rot!r}", f"{where}: tool_orientation")
        if tool_rot and measure != "pose":
            raise UserError("the tool's orientation is observable only with 'measure: pose'",
                            f"{where}: tool_orientation")
        self.joints = joints
        self.measure = measure
        self.tool_orientation = tool_rot
        n = len(joints)
        self.parameter_names = parameter_names(n, tool_rot)
        self.parameter_kinds = parameter_kinds(n, tool_rot)
        self.input_names = tuple(f"q{i}" for i in range(1, n + 1))
        self.input_kinds = tuple("angle" if j == "R" else "length" for j in joints)
        outs = ("x", "y", "z") + (("rx", "ry", "rz") if measure == "pose" else ())
        self.output_names = outs
        self.output_kinds = ("length",) * 3 + ("angle",) * (len(outs) - 3)
        self.constraint_names = outs
        self.constraint_kinds = self.output_kinds
        Mechanism.__init__(self, design)
        self._code = compiled_module(self, generate_serial_source)

    @classmethod
    def default_design(cls):
        """A UR10-like 6R arm (``designs/serial_ur10.yaml``)."""
        return packaged_design("mechcal.mechanisms", "designs/serial_ur10.yaml", cls.option_names)

    def cache_token(self) -> str:
        return (f"joints={''.join(self.joints)};measure={self.measure};"
                f"tool_orientation={self.tool_orientation};serial={SERIAL_GENERATOR_VERSION}")

    @property
    def n_joints(self) -> int:
        return len(self.joints)

    # --------------------------------------------------------------- sympy model
    def constraints(self, d, s, v):
        """Measured minus computed tool point (and orientation error), as sympy expressions."""
        kin = _chain(self, d, s, _inline)
        f = [v[k] - kin["p"][j] for j, k in enumerate(("x", "y", "z"))]
        if self.measure == "pose":
            f += _orientation_error(kin["R"], _rodrigues(v, _inline)["R"], _inline)[0]
        return f

    def outputs(self, d, s):
        """Forward kinematics: the tool point (and the tool frame's rotation vector)."""
        kin = _chain(self, d, s, _inline)
        out = list(kin["p"])
        if self.measure == "pose":
            RotVec = _sympy_functions()["RotVec"]
            flat = [kin["R"][i][j] for i in range(3) for j in range(3)]
            out += [RotVec(k, *flat) for k in range(3)]
        return out

    # --------------------------------------------------------------- kinematics
    def _initial_inputs(self, d, V):
        """All joints at zero: Newton's method finds the solution nearest to it (a local one)."""
        return np.zeros((len(V), self.n_joints))

    def inverse(self, d, V, S0=None, *, tol=1e-11, max_iter=50) -> np.ndarray:
        """Joint values ``S`` that bring the tool to ``V`` (local; see the module docstring).

        Square systems use the engine's Newton (from ``S0`` or zeros); redundant
        ones (more joints than measured coordinates) take minimum-norm
        least-squares Newton steps from ``S0`` or zeros.
        """
        m, r = self.shape["m"], self.shape["r"]
        if m == r:
            return super().inverse(d, V, S0)
        d, _, V = self._check(d, None, V)
        S = np.zeros((len(V), r)) if S0 is None else np.array(S0, dtype=float, copy=True)
        if S.shape != (len(V), r):
            raise ValueError(f"S0: expected shape ({len(V)}, {r}), got {S.shape}")
        for _ in range(max_iter):
            f, Js = self._code.f_ds(d, S, V)
            step = -np.einsum("nij,nj->ni", np.linalg.pinv(Js), f)
            S += step
            if (np.abs(step) <= tol * (1.0 + np.abs(S))).all():
                break
        f = self._code.f(d, S, V)
        bad = ~(np.abs(f).max(axis=1) <= 1e-8 * (1.0 + np.abs(V).max(axis=1)))
        if bad.any():
            rows = np.flatnonzero(bad)
            raise DomainError(f"inverse kinematics of {self.name}: no solution near the start at "
                              f"rows {describe_rows(rows)}", rows)
        return S


# =========================================================================== expressions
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


# =========================================================================== numeric helpers
# These are copied verbatim into the generated module (which imports numpy as ``np``).
def _rod_a(u):
    """``sin(t) / t`` with ``u = t^2`` (finite at 0)."""
    return np.sinc(np.sqrt(u) / np.pi)


def _rod_b(u):
    """``(1 - cos t) / t^2`` with ``u = t^2`` (``= sinc(t/2)^2 / 2``, finite at 0)."""
    return 0.5 * np.sinc(np.sqrt(u) / (2 * np.pi)) ** 2


_SERIES_U = 0.1      # below it the derivatives use their Taylor series (8 terms: exact to rounding)


def _rod_da(u):
    """``d/du (sin t / t)``: ``(cos t - sin t / t) / (2u)``, its series near 0."""
    u = np.asarray(u, dtype=float)
    series = sum((-1.0) ** k * k * u ** (k - 1) / _factorial(2 * k + 1) for k in range(1, 9))
    t = np.sqrt(np.where(u < _SERIES_U, 1.0, u))
    exact = (np.cos(t) - np.sin(t) / t) / (2 * t * t)
    return np.where(u < _SERIES_U, series, exact)


def _rod_db(u):
    """``d/du ((1 - cos t) / t^2)``: ``(sin t / (2t) - (1 - cos t) / t^2) / u``, series near 0."""
    u = np.asarray(u, dtype=float)
    series = sum((-1.0) ** k * k * u ** (k - 1) / _factorial(2 * k + 2) for k in range(1, 9))
    t = np.sqrt(np.where(u < _SERIES_U, 1.0, u))
    exact = (np.sin(t) / (2 * t) - (1 - np.cos(t)) / (t * t)) / (t * t)
    return np.where(u < _SERIES_U, series, exact)


def _factorial(k):
    out = 1.0
    for j in range(2, k + 1):
        out *= j
    return out


def _rotation_vector(r00, r01, r02, r10, r11, r12, r20, r21, r22):
    """Rotation vectors (angle in [0, pi]) of rotation matrices given entry by entry.

    Via the quaternion, taken from the largest of ``1 + trace`` and the diagonal
    (Shepperd's method): accurate at every angle, 0 and pi included.
    """
    arrays = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in
                                   (r00, r01, r02, r10, r11, r12, r20, r21, r22)))
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = arrays
    tr = r00 + r11 + r22
    choice = np.argmax(np.stack([tr, r00, r11, r22]), axis=0)
    with np.errstate(all="ignore"):
        cases = []
        t = np.sqrt(np.maximum(1 + tr, 0)) * 2      # 4 qw
        cases.append((t / 4, (r21 - r12) / t, (r02 - r20) / t, (r10 - r01) / t))
        t = np.sqrt(np.maximum(1 + r00 - r11 - r22, 0)) * 2
        cases.append(((r21 - r12) / t, t / 4, (r01 + r10) / t, (r02 + r20) / t))
        t = np.sqrt(np.maximum(1 - r00 + r11 - r22, 0)) * 2
        cases.append(((r02 - r20) / t, (r01 + r10) / t, t / 4, (r12 + r21) / t))
        t = np.sqrt(np.maximum(1 - r00 - r11 + r22, 0)) * 2
        cases.append(((r10 - r01) / t, (r02 + r20) / t, (r12 + r21) / t, t / 4))
        quat = [np.choose(choice, [c[k] for c in cases]) for k in range(4)]
        sign = np.where(quat[0] < 0, -1.0, 1.0)
        w = np.abs(quat[0])
        vx, vy, vz = (sign * quat[k] for k in (1, 2, 3))
        n = np.sqrt(vx * vx + vy * vy + vz * vz)
        small = n < 1e-7
        factor = np.where(small, (2 / w) * (1 - n * n / (3 * w * w)),
                          2 * np.arctan2(n, w) / np.where(small, 1.0, n))
    return factor * vx, factor * vy, factor * vz


_HELPERS = (_rod_a, _rod_b, _rod_da, _rod_db, _factorial, _rotation_vector)


# =========================================================================== code generation
def derive_serial(mech: SerialMDH):
    """The tape and the output matrices (as lists of rows of sympy expressions)."""
    import sympy as sp

    d = {n: sp.Symbol(n, real=True) for n in mech.parameter_names}
    s = {n: sp.Symbol(n, real=True) for n in mech.input_names}
    v = {n: sp.Symbol(n, real=True) for n in mech.output_names}
    let = _Tape()
    kin = _chain(mech, d, s, let)
    p, motion = kin["p"], kin["motion"]
    pose = mech.measure == "pose"
    Re = kin["R"]
    f = [v[k] - p[j] for j, k in enumerate(("x", "y", "z"))]
    centres = {}

    def moved(entry):
        """(dp, omega) of one parameter or joint."""
        if entry[0] == "shift":
            return entry[1], None
        _, w, c = entry
        if c is p:
            return [0, 0, 0], w
        key = tuple(map(str, c))
        if key not in centres:
            centres[key] = let.vec(f"_pc{len(centres)}", [p[j] - c[j] for j in range(3)])
        return _cross(w, centres[key]), w

    if pose:
        rod = _rodrigues(v, let)
        Rm = rod["R"]
        c, E = _orientation_error(Re, Rm, let)
        f += c
        tr = let("_trE", E[0][0] + E[1][1] + E[2][2])
        # d vee(skew(E)) = -G (Re^T w) for a turn w of the tool frame, G = ((tr E) I - E) / 2.
        G = [[let(f"_G_{a}{b}", ((tr if a == b else 0) - E[a][b]) / 2) for b in range(3)]
             for a in range(3)]

    done = {}

    def column(name):
        """df/d(name): -dp, and -G Re^T w for the orientation."""
        entry = motion[name]
        if id(entry) in done:              # theta_i and a revolute q_i move the arm alike
            return done[id(entry)]
        dp, w = moved(entry)
        col = [-dp[j] for j in range(3)]
        if pose:
            if w is None:
                col += [0, 0, 0]
            else:
                wl = let.vec(f"_wl_{name}", [sum(Re[k][a] * w[k] for k in range(3)) for a in range(3)])
                col += [-sum(G[a][b] * wl[b] for b in range(3)) for a in range(3)]
        done[id(entry)] = col
        return col

    def columns(names):
        cols = [column(name) for name in names]
        m = len(cols[0]) if cols else len(f)
        return [[cols[j][i] for j in range(len(cols))] for i in range(m)]

    Jd = columns(mech.parameter_names)
    Js = columns(mech.input_names)
    q = len(mech.output_names)
    Jv = [[1 if i == j else 0 for j in range(q)] for i in range(len(f))]
    if pose:
        r, K, K2, u = rod["r"], rod["K"], rod["K2"], rod["u"]
        A, B = rod["A"], rod["B"]
        fn = _sympy_functions()
        dA, dB = let("_rodDA", fn["RodDA"](u)), let("_rodDB", fn["RodDB"](u))
        for k in range(3):
            # dRm/dr_k = 2 r_k (A' K + B' K^2) + A dK/dr_k + B dK^2/dr_k
            dK = [[sp.diff(K[i][j], r[k]) for j in range(3)] for i in range(3)]
            dK2 = [[sp.diff(K2[i][j], r[k]) for j in range(3)] for i in range(3)]
            dRm = [[let(f"_dRm{k}_{i}{j}", 2 * r[k] * (dA * K[i][j] + dB * K2[i][j])
                        + A * dK[i][j] + B * dK2[i][j]) for j in range(3)] for i in range(3)]
            dE = [[sum(Re[c][a] * dRm[c][b] for c in range(3)) for b in range(3)] for a in range(3)]
            rows = [(dE[2][1] - dE[1][2]) / 2, (dE[0][2] - dE[2][0]) / 2, (dE[1][0] - dE[0][1]) / 2]
            for i in range(3):
                Jv[3 + i][3 + k] = rows[i]
    forward = list(p)
    if pose:
        forward += [("rotvec", k, [Re[i][j] for i in range(3) for j in range(3)]) for k in range(3)]
    return {"tape": let.items, "f": f, "dd": Jd, "dv": Jv, "ds": Js, "forward": forward,
            "symbols": (d, s, v)}


def generate_serial_source(mech: SerialMDH) -> str:
    """Python source of the vectorised functions of ``mech``."""
    from sympy.printing.numpy import NumPyPrinter

    ex = derive_serial(mech)
    d, s, v = ex["symbols"]
    printer = NumPyPrinter({"fully_qualified_modules": True, "allow_unknown_functions": False})
    tape = ex["tape"]
    definition = dict(tape)
    order = {sym: k for k, (sym, _) in enumerate(tape)}
    explicit = mech.measure == "position"
    lines = [f"# Generated by mechcal's serial_mdh plugin for joints {''.join(mech.joints)}, "
             f"measure {mech.measure}; do not edit.",
             "import numpy", "np = numpy", f"EXPLICIT = {explicit}", ""]
    for helper in _HELPERS:
        lines += inspect.getsource(helper).splitlines() + [""]
    lines.append(f"_SERIES_U = {_SERIES_U!r}")
    lines.append("")

    def needed(exprs):
        todo = set()
        for e in exprs:
            todo |= {x for x in _free(e) if x in definition}
        out = set()
        while todo:
            x = todo.pop()
            if x in out:
                continue
            out.add(x)
            todo |= {y for y in definition[x].free_symbols if y in definition and y not in out}
        return sorted(out, key=order.__getitem__)

    def head(with_v=True):
        out = [f"    {', '.join(d)}, = d"]
        out += [f"    {n} = S[:, {j}]" for j, n in enumerate(s)]
        if with_v:
            out += [f"    {n} = V[:, {j}]" for j, n in enumerate(v)]
        first = next(iter(d))
        out.append(f"    shape = (S.shape[0],) if numpy.ndim({first}) == 0 else "
                   f"numpy.broadcast_shapes(numpy.shape({first}), (S.shape[0],))")
        return out

    def function(fname, outputs, args="d, S, V"):
        exprs = [e for _, mat in outputs for row in mat for e in row]
        body = [f"def {fname}({args}):", "  with numpy.errstate(all='ignore'):"]
        body += ["  " + line for line in head(args == "d, S, V")]
        for sym in needed(exprs):
            body.append(f"      {sym} = {printer.doprint(definition[sym])}")
        rotvec = [e for e in exprs if isinstance(e, tuple)]
        if rotvec:                      # the rotation vector of the tool frame, once
            entries = ", ".join(printer.doprint(x) for x in rotvec[0][2])
            body.append(f"      _rv = _rotation_vector({entries})")
        for name, mat in outputs:
            dims = (len(mat),) if name in ("f", "V") else (len(mat), len(mat[0]) if mat else 0)
            body.append(f"      {name} = numpy.zeros(shape + {dims!r})")
            for i, row in enumerate(mat):
                for j, e in enumerate(row):
                    if _is_zero(e):
                        continue
                    idx = f"[..., {i}]" if name in ("f", "V") else f"[..., {i}, {j}]"
                    body.append(f"      {name}{idx} = {_print(printer, e)}")
        body.append(f"  return {', '.join(name for name, _ in outputs)}")
        body.append("")
        return body

    fcol = [[e] for e in ex["f"]]
    lines += function("f", [("f", fcol)])
    lines += function("f_dd", [("f", fcol), ("J", ex["dd"])])
    lines += function("f_dv", [("f", fcol), ("J", ex["dv"])])
    lines += function("f_ds", [("f", fcol), ("J", ex["ds"])])
    lines += function("jacobians", [("f", fcol), ("Jd", ex["dd"]), ("Jv", ex["dv"]), ("Js", ex["ds"])])
    lines += function("forward", [("V", [[e] for e in ex["forward"]])], args="d, S")
    return "\n".join(lines) + "\n"


def _free(e):
    if isinstance(e, tuple):          # ('rotvec', k, entries)
        out = set()
        for x in e[2]:
            out |= _free(x)
        return out
    return getattr(e, "free_symbols", set())


def _is_zero(e):
    return not isinstance(e, tuple) and e == 0


def _print(printer, e):
    if isinstance(e, tuple):          # computed once per function as _rv
        return f"_rv[{e[1]}]"
    return printer.doprint(e)


@hookimpl
def mechcal_mechanisms():
    return [SerialMDH]
