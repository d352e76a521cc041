"""``mechcal plugins --check NAME``: a registered plugin checked in full.

Shapes on sample poses, the Jacobians against Richardson-extrapolated central
differences (:mod:`mechcal.testing`), and the agreement of the single and
population evaluations; for objectives and optimizers, a small evaluation;
for a stage, its settings model.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..core.units import factor
from ..errors import UserError
from ..stages.subspace.optimizer import SearchProblem
from ..testing import column_errors, richardson
from .build import build_mechanism
from .contract import describe, shapes
from .registry import KINDS, registry

FD_TOLERANCE = 1e-6
FD_STEP = 1e-4
#: Columns smaller than this fraction of the largest are judged against it.  A derivative that is
#: zero in exact arithmetic (a measured point on a joint's axis) comes out as rounding: the central
#: differences' eps |f| / FD_STEP, up to ~1e-11 of the largest column with Richardson's weights, which
#: FD_TOLERANCE of a smaller floor would call an error.  A column computed as zero that should not be
#: is still caught down to FD_TOLERANCE * FD_FLOOR of the largest.
FD_FLOOR = 1e-5


@dataclass
class CheckReport:
    """What :func:`check_plugin` found for one registered name.

    ``rows`` are ``(what, result, ok)`` with ``ok`` True, False or None (information).
    """

    name: str
    kind: str
    where: str
    rows: list = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return all(ok is not False for _, _, ok in self.rows)

    @property
    def failed(self) -> list[str]:
        return [what for what, _, ok in self.rows if ok is False]

    def add(self, what, result, ok=None):
        self.rows.append((what, result, None if ok is None else bool(ok)))


def check_plugin(name: str, n_poses: int = 5, *, design=None, options=None) -> list[CheckReport]:
    """Check everything registered as ``name`` (a mechanism, objective or optimizer).

    For a mechanism: the first-use checks, then at ``n_poses`` sample poses of
    the default design (the pin plate by inverse kinematics where the design
    has one, else inputs near zero by forward kinematics): the constraints at
    the poses, the forward kinematics back, ``df/dd``, ``df/dv`` and ``df/ds``
    against Richardson-extrapolated central differences (relative steps
    ``FD_STEP``; the max error per column relative to the column's size must
    stay below ``FD_TOLERANCE``), and the agreement of ``f``, ``f_and_df_dd``,
    ``derivatives`` and the population functions.  ``design`` (a file, mapping
    or Design) and ``options`` (``{name: value}``) check the mechanism as built
    from them instead of its default design.

    Raises
    ------
    UserError
        ``name`` is registered as nothing (the message lists what is); the
        design or an option is bad (the user's fault, not the plugin's).
    """
    reg = registry()
    found = [kind for kind in KINDS if name in reg.by_kind[kind] or name in reg.rejected[kind]]
    if not found:
        known = ", ".join(sorted({n for t in reg.by_kind.values() for n in t})) or "none"
        raise UserError(f"unknown plugin {name!r}: nothing of that name is registered (registered: {known})")
    reports = []
    for kind in found:
        if name not in reg.by_kind[kind]:
            info, reason = reg.rejected[kind][name]
            report = CheckReport(name, kind, info.where if info else "")
            report.add("registration", reason, False)
            reports.append(report)
            continue
        info = reg.by_kind[kind][name]
        report = CheckReport(name, kind, info.where)
        if kind == "mechanism":
            _check_mechanism(reg, info, report, n_poses, design, options)
        else:
            {"objective": _check_objective, "optimizer": _check_optimizer,
             "stage": _check_stage}[kind](reg, info, report, n_poses)
        reports.append(report)
    return reports


def _check_mechanism(reg, info, report, n_poses, design=None, options=None):
    from .contract import PluginError

    report.add("registration", "class, name, names and kinds", True)
    try:
        reg.mechanism(info.name)
        mech = build_mechanism(info.name, design, options)
    except UserError as exc:
        if not isinstance(exc, PluginError) and (design is not None or options):
            raise                        # the user's design or option, not the plugin
        report.add("build and shapes", describe(exc), False)
        return
    except Exception as exc:
        report.add("build and shapes", describe(exc), False)
        return
    if options:
        report.add("options", ", ".join(f"{k}={v!r}" for k, v in options.items()))
    s = mech.shape
    report.add("design", mech.design.source)
    report.add("sizes", f"p={s['p']} parameters, r={s['r']} inputs, q={s['q']} outputs, "
                        f"m={s['m']} constraints")
    report.add("shapes", "f, df/dd, df/dv, df/ds on a sample pose", True)
    report.add("frames", _frames_text(mech.frames))
    caps = mech.capabilities()
    report.add("capabilities", "supported: " + (", ".join(n for n, (ok, _) in caps.items() if ok) or "none")
               + "; not: " + (", ".join(n for n, (ok, _) in caps.items() if not ok) or "none"))
    S, V, how, real = sample_poses(mech, n_poses)
    report.add("sample poses", f"{len(S)}, {how}")
    d = mech.nominal
    try:
        f, Jd, Js, Jv = (np.asarray(a, float) for a in mech.evaluate(d, S, V))
        shapes(mech, S, V)
    except Exception as exc:
        report.add("evaluation", describe(exc), False)
        return
    if not all(np.isfinite(a).all() for a in (f, Jd, Jv, Js)):
        hint = "" if real else ": give the design a pin_plate or the mechanism its kinematics"
        report.add("finite values", f"f or a Jacobian is not finite at the sample poses{hint}", False)
        return
    scale = 1.0 + max(np.abs(V).max(initial=0.0), np.abs(S).max(initial=0.0))
    fmax = float(np.abs(f).max(initial=0.0))
    if real:
        report.add("f at the poses", f"max |f| {fmax:.1e} (mechanism units): the kinematics satisfy "
                                     f"the constraints", fmax <= 1e-8 * scale)
    try:
        # From the mechanism's own start (closed form, or Newton from _initial_outputs).
        back = np.asarray(mech.forward(d, S), float)
        diff = np.abs(back - V)
        err = float(diff.max(initial=0.0))
        if real:
            report.add("forward kinematics", "max |V - forward(S)| " + _by_kind(mech, diff),
                       err <= 1e-7 * scale)
    except NotImplementedError as exc:
        report.add("forward kinematics", f"none: {exc}")
    except Exception as exc:
        report.add("forward kinematics", describe(exc), False)
    def f_only(dd, SS, VV):
        return mech.evaluate_f(dd, SS, VV)[0]

    fun = {"df/dd": (lambda x: f_only(x, S, V), d[None], mech.parameter_names, Jd),
           "df/dv": (lambda x: f_only(d, S, x), V, mech.output_names, Jv),
           "df/ds": (lambda x: f_only(d, x, V), S, mech.input_names, Js)}
    for label, (g, x0, names, J) in fun.items():
        try:
            err, worst = _fd_error(g, x0, names, J, per_pose=label != "df/dd")
        except Exception as exc:
            report.add(label, f"finite differences failed: {describe(exc)}", False)
            continue
        text = f"max relative error {err:.1e} vs central differences"
        if worst and err > FD_TOLERANCE:
            text += f" (worst: {worst})"
        report.add(label, text, bool(err <= FD_TOLERANCE))
    report.add(*_consistency(mech, S, V, f, Jd))


def _frames_text(frames) -> str:
    """The frames declaration in one line (what ``solver: {initial: auto}`` estimates)."""
    if frames is None:
        return "none declared (the solver starts at the design)"
    points = "; ".join(f"({', '.join(p.outputs)}) at ({', '.join(p.parameters)})"
                       + (f", rotation ({', '.join(p.rotation_parameters)})" if p.rotation_parameters else "")
                       for p in frames.points)
    return f"base ({', '.join(frames.base)}, {frames.convention}); points {points}"


def _by_kind(mech, diff) -> str:
    """The largest of ``diff (n, q)`` per kind of output, each in its unit: ``5.7e-14 mm, 2.0e-16 rad``."""
    parts = []
    for kind, unit in (("length", mech.length_unit), ("angle", mech.angle_unit)):
        cols = [j for j, k in enumerate(mech.output_kinds) if k == kind]
        if cols:
            parts.append(f"{float(diff[:, cols].max(initial=0.0)):.1e} {unit}")
    return ", ".join(parts)


def _fd_error(g, x0, names, J, per_pose):
    """Max over columns of |J - J_fd| / max|column|; and the worst column's name.

    ``g(x)`` evaluates ``f (n, m)``; ``x0`` is ``(1, k)`` (the design, shared by
    all poses) or ``(n, k)`` (per pose).
    """
    k = x0.shape[1]
    if k == 0:
        return 0.0, ""
    call = g if per_pose else (lambda x: g(x[0]))
    numeric = np.stack([richardson(call, x0, j, FD_STEP * max(1.0, float(np.abs(x0[:, j]).max())))
                        for j in range(k)], axis=-1)
    rel = column_errors(J, numeric, floor=FD_FLOOR)
    worst = int(np.argmax(rel))
    return float(rel[worst]), names[worst]


def _consistency(mech, S, V, f, Jd):
    """``evaluate``, ``evaluate_f``, ``evaluate_f_dd``, ``derivatives`` and the population agree."""
    d = mech.nominal
    try:
        f1 = np.asarray(mech.evaluate_f(d, S, V)[0])
        f2, J2 = (np.asarray(a) for a in mech.evaluate_f_dd(d, S, V)[:2])
        step = FD_STEP * np.maximum(1.0, np.abs(d))
        D = np.stack([d, d + step])
        fb, outside = mech.f_batch(D, S, V)
        fb2, Jb2, _ = mech.f_and_df_dd_batch(D, S, V)
        f_other, Jd_other = (np.asarray(a, float) for a in mech.evaluate(D[1], S, V)[:2])
        fj, Jj = (np.asarray(a, float) for a in mech.derivatives(d, S, V)[:2])
        diffs = [np.abs(f1 - f), np.abs(f2 - f), np.abs(J2 - Jd), np.abs(fb[0] - f),
                 np.abs(fb[1] - f_other), np.abs(fb2[0] - f), np.abs(Jb2[1] - Jd_other),
                 np.abs(fj - f), np.abs(Jj - Jd)]
        if np.shape(outside) != (2,):
            raise TypeError(f"the population's domain mask has shape {np.shape(outside)}, expected (2,)")
    except Exception as exc:
        return ("consistency", f"evaluate, evaluate_f, evaluate_f_dd, derivatives and a population of "
                               f"designs: {describe(exc)}", False)
    scale = 1.0 + max(float(np.abs(f).max(initial=0.0)), float(np.abs(Jd).max(initial=0.0)))
    err = max(float(x.max(initial=0.0)) for x in diffs) / scale
    return ("consistency", f"evaluate, evaluate_f, evaluate_f_dd, derivatives and a population agree "
                           f"to {err:.1e}", err <= 1e-9)


def sample_poses(mech, n=5):
    """``(S, V, how, real)``: ``n`` sample poses of ``mech`` at its nominal design, for checks.

    The routes, in order (``how`` names the one taken and why each earlier
    one was not):

    1. the design's ``pin_plate`` (centre and inner corners) by inverse
       kinematics, for a mechanism with exactly two commanded outputs (the
       plate's x and y);
    2. the mechanism's ``random_poses(n, rng)`` (its workspace) by inverse kinematics;
    3. inputs inside the design's ``input_ranges`` (every input given one)
       by forward kinematics;
    4. inputs near zero (1 mm, 0.01 rad) by forward kinematics;
    5. failing all, arbitrary points near zero (``real`` False: the
       constraints need not vanish there, but derivatives can still be
       compared where ``f`` is finite).
    """
    d = mech.nominal
    r, q = mech.shape["r"], mech.shape["q"]
    plate = mech.design.extras.get("pin_plate")
    why = []
    fractions = [(0.5, 0.5), (0.25, 0.25), (0.75, 0.25), (0.25, 0.75), (0.75, 0.75), (0.5, 0.2),
                 (0.2, 0.5), (0.8, 0.5), (0.5, 0.8)]

    def taken(route):
        return route + (f" (not the earlier routes: {'; '.join(why)})" if why else "")

    commanded = [n for n in mech.output_names if n not in set(mech.derived_outputs)]
    if not isinstance(plate, dict):
        why.append("pin plate: the design has no pin_plate section")
    elif len(commanded) != 2:
        why.append(f"pin plate: its targets are (x, y) points for exactly two commanded outputs; "
                   f"{mech.name} has {len(commanded)} ({', '.join(commanded)})")
    else:
        try:
            (x0, x1), (y0, y1) = plate["x"], plate["y"]
            V = np.full((min(n, len(fractions)), q), np.nan)
            cols = [mech.output_names.index(c) for c in commanded]
            V[:, cols] = [(x0 + a * (x1 - x0), y0 + b * (y1 - y0)) for a, b in fractions[:n]]
            S = np.asarray(mech.inverse(d, V), float)
            if S.shape == (len(V), r) and np.isfinite(S).all():
                V = np.asarray(mech.forward(d, S), float) if np.isnan(V).any() else V
                return S, V, taken("inside the design's pin plate, by inverse kinematics"), True
            why.append(f"pin plate: inverse kinematics gave shape {S.shape} or non-finite values")
        except Exception as exc:
            why.append(f"pin plate: inverse kinematics failed: {describe(exc)}")
    rng = np.random.default_rng(0)
    if not mech.supports("random_poses"):
        why.append("random poses: the mechanism has no random_poses(n, rng) method")
    else:
        # A redundant mechanism's arbitrary readings are no pose: its own workspace gives real ones.
        try:
            V = np.asarray(mech.random_poses(n, rng), float)
            S = np.asarray(mech.inverse(d, V), float)
            if S.shape == (n, r) and np.isfinite(S).all():
                return S, V, taken("random poses of the design's workspace, by inverse kinematics"), True
            why.append(f"random poses: inverse kinematics gave shape {S.shape} or non-finite values")
        except Exception as exc:
            why.append(f"random poses: {describe(exc)}")
    limits = mech.input_ranges
    if not limits or set(limits) != set(mech.input_names):
        why.append("input ranges: the design gives no input_ranges for every input")
    else:
        lo, hi = (np.array([limits[name][k] for name in mech.input_names]) for k in (0, 1))
        S = lo + rng.uniform(0.25, 0.75, (n, r)) * (hi - lo)
        V = _forward_or_why(mech, d, S, "input ranges", why)
        if V is not None:
            return S, V, taken("inputs inside the design's input_ranges, by forward kinematics"), True
    S = rng.uniform(-1.0, 1.0, (n, r)) * _unit_sizes(mech, mech.input_kinds)
    V = _forward_or_why(mech, d, S, "inputs near zero", why)
    if V is not None:
        return S, V, taken("inputs near zero (1 mm, 0.01 rad), by forward kinematics"), True
    V = rng.uniform(-1.0, 1.0, (n, q)) * _unit_sizes(mech, mech.output_kinds)
    return S, V, taken("arbitrary points near zero: no real pose found"), False


def _forward_or_why(mech, d, S, what, why):
    """The outputs of a plugin's forward kinematics at ``S`` if finite and of the right shape, else
    None with the reason appended to ``why`` (the plugin under check may raise anything)."""
    try:
        V = np.asarray(mech.forward(d, S), float)
    except Exception as exc:
        why.append(f"{what}: forward kinematics failed: {describe(exc)}")
        return None
    if V.shape == (len(S), len(mech.output_names)) and np.isfinite(V).all():
        return V
    why.append(f"{what}: forward kinematics gave non-finite values")
    return None


def _unit_sizes(mech, kinds):
    """1 mm per length and 0.01 rad per angle, in the mechanism's units."""
    length, angle = factor("mm", mech.length_unit), 0.01 * factor("rad", mech.angle_unit)
    return np.array([length if k == "length" else angle for k in kinds])


def _check_objective(reg, info, report, n_poses):
    rng = np.random.default_rng(0)
    try:
        obj = info.cls()
    except Exception as exc:
        report.add("construct with default options", describe(exc), False)
        return
    report.add("construct with default options", "no error", True)
    n, P = 10, 3
    half = n // 2
    positions = np.column_stack([np.linspace(-1, 1, n), np.r_[np.zeros(half), np.linspace(-1, 1, n - half)]])
    lines = np.array(["h0"] * half + ["v0"] * (n - half))
    try:
        values = np.asarray(obj.prepare(positions, lines)(rng.normal(0, 1e-3, (P, n, 2))))
        ok = values.shape == (P,) and np.isfinite(values).all()
        report.add(f"evaluate errors ({P}, {n}, 2)", f"values of shape {values.shape}"
                   + ("" if ok else ", expected finite values of shape (3,)"), ok)
    except Exception as exc:
        report.add(f"evaluate errors ({P}, {n}, 2)", describe(exc), False)


def _check_optimizer(reg, info, report, n_poses):
    try:
        opt = info.cls(population=8, evaluations=40, seed=0)
    except Exception as exc:
        report.add("construct (population 8, 40 evaluations)", describe(exc), False)
        return
    n_obj = 2 if getattr(info.cls, "multi_objective", False) else 1

    def evaluate(X):
        X = np.asarray(X, float)
        return np.column_stack([((X - 0.3 * k) ** 2).sum(axis=1) for k in range(n_obj)])

    problem = SearchProblem(evaluate, -np.ones(2), np.ones(2), tuple(f"f{k}" for k in range(n_obj)),
                            np.ones(n_obj))
    try:
        res = opt.minimize(problem)
        report.add(f"minimise a {n_obj}-objective quadratic", f"{len(res.X)} variant(s), "
                   f"{res.n_evaluations} evaluations", True)
    except Exception as exc:
        report.add(f"minimise a {n_obj}-objective quadratic", describe(exc), False)


def _check_stage(reg, info, report, n_poses):
    model = getattr(info.cls, "settings_model", None)
    if model is None:
        report.add("settings", "its keys are the pipeline's own (parameters, weights, solver)")
        return
    try:
        model.model_validate({})
        report.add("settings with defaults", f"{len(model.model_fields)} keys", True)
    except Exception as exc:
        report.add("settings with defaults", f"some keys are required: {describe(exc)}")
