"""Closed-form derivatives of a serial chain's tape, printed through mechcal's one code generator.

Differentiating the nested product of a 6-joint chain symbolically and
eliminating common subexpressions takes sympy minutes.  Here the derivatives
come in closed form from how each parameter and joint moves the distal chain
(the motions of :mod:`.tape`): a turn about a world axis ``w`` through ``c``
moves a measured point ``p`` by ``w x (p - c)`` and turns the tool frame by
``w``; a shift along ``u`` moves the point by ``u``.  The tape of small
assignments is printed by :func:`mechcal.mechanisms.symbolic.codegen.emit_function`,
the same printer the generic helper uses.

A chain function ``chain(mech, d, s, let)`` returns ``{"points": [p_1, ...],
"R": tool frame, "motion": {name: motion}}``; the measured outputs are the
points' positions (``points_outputs``: three output names per point) and, with
``rotation_outputs``, the tool frame's orientation as a rotation vector (one
point only).  Constraints are measured minus computed (the orientation's:
``vee(skew(R_model^T R_measured))``).
"""

from __future__ import annotations

import inspect

from ..symbolic.codegen import emit_function, module_header, printer, unpack_lines
from .helpers import _HELPERS, _SCALAR_HELPERS, _SERIES_U
from .tape import Tape, cross, orientation_error, rodrigues, sympy_functions


def derive_chain(mech, chain, points_outputs, rotation_outputs=None):
    """The tape and the output matrices (lists of rows of sympy expressions) of a chain."""
    import sympy as sp

    d = {n: sp.Symbol(n, real=True) for n in mech.parameter_names}
    s = {n: sp.Symbol(n, real=True) for n in mech.input_names}
    v = {n: sp.Symbol(n, real=True) for n in mech.output_names}
    let = Tape()
    kin = chain(mech, d, s, let)
    points, motion, Re = kin["points"], kin["motion"], kin["R"]
    pose = rotation_outputs is not None
    if pose and len(points) != 1:
        raise ValueError("an orientation is measured with one point only")
    f = [v[n] - p[j] for p, names in zip(points, points_outputs) for j, n in enumerate(names)]
    centres = {}

    def moved(entry):
        """(dp of every point, concatenated; omega) of one parameter or joint."""
        if entry[0] == "shift":
            u, only = entry[1], (entry[2] if len(entry) > 2 else None)
            return [u[j] if only in (None, k) else 0 for k in range(len(points)) for j in range(3)], None
        _, w, c = entry
        if len(points) == 1 and c is points[0]:
            return [0, 0, 0], w
        out = []
        for k, p in enumerate(points):
            key = (k, tuple(map(str, c)))
            if key not in centres:
                centres[key] = let.vec(f"_pc{len(centres)}", [p[j] - c[j] for j in range(3)])
            out += cross(w, centres[key])
        return out, w

    if pose:
        rod = rodrigues(v, let, rotation_outputs)
        c, E = orientation_error(Re, rod["R"], let)
        f += c
        tr = let("_trE", E[0][0] + E[1][1] + E[2][2])
        # d vee(skew(E)) = -G (Re^T w) for a turn w of the tool frame, G = ((tr E) I - E) / 2.
        G = [[let(f"_G_{a}{b}", ((tr if a == b else 0) - E[a][b]) / 2) for b in range(3)]
             for a in range(3)]

    done = {}

    def column(name):
        """df/d(name): -dp, and -G Re^T w for the orientation."""
        entry = motion[name]
        if id(entry) in done:              # e.g. theta_i and a revolute q_i move the arm alike
            return done[id(entry)]
        dp, w = moved(entry)
        out = [-x for x in dp]
        if pose:
            if w is None:
                out += [0, 0, 0]
            else:
                wl = let.vec(f"_wl_{name}", [sum(Re[k][a] * w[k] for k in range(3)) for a in range(3)])
                out += [-sum(G[a][b] * wl[b] for b in range(3)) for a in range(3)]
        done[id(entry)] = out
        return out

    def columns(names):
        cols = [column(name) for name in names]
        return [[cols[j][i] for j in range(len(cols))] for i in range(len(f))]

    Jd = columns(mech.parameter_names)
    Js = columns(mech.input_names)
    q = len(mech.output_names)
    Jv = [[1 if i == j else 0 for j in range(q)] for i in range(len(f))]
    if pose:
        r, K, K2, u = rod["r"], rod["K"], rod["K2"], rod["u"]
        A, B = rod["A"], rod["B"]
        fn = sympy_functions()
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
    forward = [x for p in points for x in p]
    if pose:
        forward += [("rotvec", k, [Re[i][j] for i in range(3) for j in range(3)]) for k in range(3)]
    return {"tape": let.items, "f": f, "dd": Jd, "dv": Jv, "ds": Js, "forward": forward,
            "symbols": (d, s, v)}


def generate_chain_source(ex, title: str, explicit: bool, constants=None) -> str:
    """Python source of the vectorised functions of a derived chain (:func:`derive_chain`).

    ``constants``: ``{name: float}`` defined at the module's top (a URDF's
    numbers, exactly as read), referenced by name in the expressions.
    """
    d, s, v = ex["symbols"]
    pr = printer()
    tape = ex["tape"]
    definition = dict(tape)
    order = {sym: k for k, (sym, _) in enumerate(tape)}
    lines = module_header(title, explicit)
    for helper in _HELPERS + _SCALAR_HELPERS:
        lines += inspect.getsource(helper).splitlines() + [""]
    lines += [f"LOOP_HELPERS = {tuple(h.__name__ for h in _HELPERS)!r}", ""]
    lines += [f"_SERIES_U = {_SERIES_U!r}", ""]
    lines += [f"{name} = {float(value)!r}" for name, value in (constants or {}).items()] + [""]

    def needed(exprs):
        """The tape's assignments the expressions depend on, in tape order."""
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

    def function(fname, outputs, args="d, S, V"):
        exprs = [e for _, mat in outputs for row in mat for e in row]
        assignments = [(str(sym), pr.doprint(definition[sym])) for sym in needed(exprs)]
        rotvec = [e for e in exprs if isinstance(e, tuple)]
        if rotvec:                      # the rotation vector of the tool frame, once
            assignments.append(("_rv", f"_rotation_vector({', '.join(pr.doprint(x) for x in rotvec[0][2])})"))
        printed = []
        for name, mat in outputs:
            vector = name in ("f", "V")
            shape = (len(mat),) if vector else (len(mat), len(mat[0]) if mat else 0)
            entries = [((i,) if vector else (i, j), _print(pr, e))
                       for i, row in enumerate(mat) for j, e in enumerate(row) if not _is_zero(e)]
            printed.append((name, shape, entries))
        head = unpack_lines(d, s, v if args == "d, S, V" else {})
        return emit_function(fname, head, assignments, printed, args)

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


def _print(pr, e):
    if isinstance(e, tuple):          # computed once per function as _rv
        return f"_rv[{e[1]}]"
    return pr.doprint(e)
