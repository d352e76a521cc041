"""The scipy side of every benchmark that compares mechcal with ``scipy.optimize.least_squares``.

A module, not a benchmark (``python benchmarks/scipy_harness.py`` only runs
the checks of the independent models, see :func:`main`).

* :class:`Residuals`: ``f_and_jac(x) -> (r, J)``, the residuals of a mechcal
  mechanism (or of an independent model of it) over the free parameters,
  **whitened by the stated sigma exactly as mechcal whitens them**
  (:func:`whiten`: per output ``f / sigma`` for an explicit mechanism with
  exact inputs; otherwise ``L⁻¹ f`` and ``L⁻¹ df/dd`` per pose with
  ``L Lᵀ = Jv Σv Jvᵀ + Js Σs Jsᵀ``; unweighted without sigma), flattened;
* :func:`whitened_cost`: the one cost every solver is judged by, recomputed
  from ``d``: the whitened residual sum of squares (mechcal's ``rss``; twice
  scipy's ``cost``);
* :func:`fun_and_jac`: scipy's ``fun`` and ``jac`` from one ``f_and_jac``
  call, cached on ``x`` (``jac`` at the ``x`` of the last ``fun`` costs nothing);
* :func:`least_squares_run`: one timed ``least_squares`` run (``'lm'`` or
  ``'trf'``, ``x_scale='jac'``) returning a :class:`ScipyRun`;
* :func:`check_model`: an independent model (``independent_models``) against
  mechcal's ``f_and_df_dd`` on the same inputs (relative errors, tolerance
  1e-10) and against central differences, and both timed, interleaved.

Units are the mechanism's (mm, rad); ``sigma`` is in the data's units, keyed by
channel name, as for :func:`mechcal.calibrate`.  Self-calibration data
(unmeasured outputs) are not handled here (selfcal_scale.py stacks them).
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass, field

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
for _p in (HERE, os.path.dirname(HERE)):
    if _p not in sys.path:
        sys.path.insert(0, _p)

from independent_models import HexapodModel, SerialModel, TrijointModel  # noqa: E402

__all__ = ["sigma_vectors", "whiten", "Residuals", "whitened_cost", "fun_and_jac", "least_squares_run",
           "ScipyRun", "check_model", "ModelCheck", "independent_model", "interleaved",
           "TrijointModel", "SerialModel", "HexapodModel"]


# ---------------------------------------------------------------------------- whitening (mechcal's rule)
def sigma_vectors(mech, sigma, data=None):
    """``(sigma_v (q,), sigma_s (r,))`` in the mechanism's units (outputs default 1, inputs 0), or None.

    ``sigma`` is keyed by channel name in the data's units (``data.length_unit``,
    ``data.angle_unit``; default the mechanism's).
    """
    if sigma is None:
        return None
    from mechcal.core.units import factor

    unknown = set(sigma) - set(mech.output_names) - set(mech.input_names)
    if unknown:
        raise ValueError(f"sigma: unknown channel(s) {sorted(unknown)}")
    units = {"length": getattr(data, "length_unit", mech.length_unit),
             "angle": getattr(data, "angle_unit", mech.angle_unit)}
    to = {k: factor(units[k], mech.units_of((k,))[0]) for k in units}
    sv = np.array([sigma.get(n, 1.0) * to[k] for n, k in zip(mech.output_names, mech.output_kinds)])
    ss = np.array([sigma.get(n, 0.0) * to[k] for n, k in zip(mech.input_names, mech.input_kinds)])
    return sv, ss


def whiten(f, Jd, Jv, Js, sig, explicit):
    """``(f_w (n, m), Jd_w (n, m, p))``: as mechcal's ``CalibrationProblem`` whitens them.

    ``sig``: ``(sigma_v, sigma_s)`` or None (unit weights).  Explicit mechanism with
    exact inputs: ``f / sigma_v`` per output; otherwise, per pose, ``L⁻¹ f`` and
    ``L⁻¹ Jd`` with ``L`` the Cholesky factor of ``Jv Σv Jvᵀ + Js Σs Jsᵀ`` (the
    Gauss-Newton Jacobian: ``L``'s own change with ``d`` is left out, as mechcal does).
    """
    if sig is None:
        return f, Jd
    sv, ss = sig
    if explicit and not ss.any():
        w = 1.0 / sv
        return f * w, Jd * w[None, :, None]
    cov = (Jv * sv**2) @ np.swapaxes(Jv, 1, 2)
    if Js is not None and ss.any():
        cov = cov + (Js * ss**2) @ np.swapaxes(Js, 1, 2)
    L = np.linalg.cholesky(cov)
    return np.linalg.solve(L, f[..., None])[..., 0], np.linalg.solve(L, Jd)


class _MechanismEvaluator:
    """mechcal's own model through its public methods (what scipy gets in the benchmarks)."""

    def __init__(self, mech):
        self.mech = mech
        self.explicit = bool(mech.explicit)

    def f_and_df_dd(self, d, S, V):
        return self.mech.f_and_df_dd(d, S, V)

    def f(self, d, S, V):
        return self.mech.f(d, S, V)

    def jacobians(self, d, S, V):
        return self.mech.jacobians(d, S, V)


class Residuals:
    """The whitened residuals of one data set over the free parameters, for scipy.

    Parameters
    ----------
    mech : Mechanism
        The mechanism (names, units; and the model unless ``model``).
    data : Measurements
        Every output measured.
    free : bool mask (p,) or list of names, optional
        Default all.
    sigma : dict, optional
        Standard deviations per channel, data units (as for ``mechcal.calibrate``).
    d : array (p,), optional
        Values of the fixed parameters and the start ``x0`` (default the nominal).
    model : optional
        An independent model with ``f_and_df_dd`` and ``jacobians`` (``independent_models``)
        used instead of mechcal's code.
    """

    def __init__(self, mech, data, free=None, sigma=None, d=None, model=None):
        if getattr(data, "self_calibration", False):
            raise ValueError("Residuals: data with unmeasured outputs are not supported")
        self.mech, self.data = mech, data
        names = list(mech.parameter_names)
        if free is None:
            free = np.ones(len(names), bool)
        elif not (isinstance(free, np.ndarray) and free.dtype == bool):
            free = np.isin(names, list(free))
        self.free = np.asarray(free, bool)
        self.idx = np.flatnonzero(self.free)
        self.d_fixed = np.array(mech.nominal if d is None else d, float)
        self.model = _MechanismEvaluator(mech) if model is None else model
        self.sig = sigma_vectors(mech, sigma, data)
        self.S, self.V = data.S, data.V
        # The per-output weights need df/dV and df/dS only where mechcal whitens per pose.
        self.per_pose = self.sig is not None and not (self.model.explicit and not self.sig[1].any())

    @property
    def x0(self) -> np.ndarray:
        return self.d_fixed[self.idx].copy()

    def full(self, x) -> np.ndarray:
        d = self.d_fixed.copy()
        d[self.idx] = x
        return d

    def whitened(self, d):
        """``(f_w (n, m), Jd_w (n, m, p))`` at the full parameter vector ``d``."""
        if self.per_pose:
            f, Jd, Jv, Js = self.model.jacobians(d, self.S, self.V)
        else:
            (f, Jd), Jv, Js = self.model.f_and_df_dd(d, self.S, self.V), None, None
        return whiten(f, Jd, Jv, Js, self.sig, self.model.explicit)

    def f_and_jac(self, x):
        """``(r (N,), J (N, k))`` at the free parameters ``x``."""
        fw, Jw = self.whitened(self.full(x))
        J = Jw if self.free.all() else Jw[:, :, self.idx]
        return fw.ravel(), J.reshape(fw.size, self.idx.size)

    def residuals(self, x):
        """``r (N,)`` alone (explicit, unit or per-output weights: without evaluating df/dd)."""
        d = self.full(x)
        if self.per_pose or not hasattr(self.model, "f"):
            return self.whitened(d)[0].ravel()
        f = self.model.f(d, self.S, self.V)
        return (f if self.sig is None else f / self.sig[0]).ravel()

    def cost(self, d) -> float:
        """The whitened residual sum of squares at the full ``d`` (mechcal's ``rss``)."""
        fw = self.whitened(np.asarray(d, float))[0]
        return float(np.sum(fw * fw))


def whitened_cost(mech, data, d, sigma=None) -> float:
    """The one cost all solvers are judged by: mechcal's whitened residual sum of squares at ``d``.

    Computed by this harness from mechcal's public ``f_and_df_dd`` / ``jacobians``
    (not from any solver's own report); ``inf`` where the model cannot be evaluated.
    """
    try:
        with np.errstate(all="ignore"):
            c = Residuals(mech, data, sigma=sigma).cost(d)
    except (ValueError, np.linalg.LinAlgError, ArithmeticError):
        return float("inf")
    except Exception as exc:                  # noqa: BLE001 - mechcal's DomainError and the like
        if type(exc).__name__ in ("DomainError", "UserError"):
            return float("inf")
        raise
    return c if np.isfinite(c) else float("inf")


# ---------------------------------------------------------------------------- scipy
def fun_and_jac(f_and_jac):
    """scipy's ``fun``, ``jac`` and a call counter from one ``f_and_jac(x) -> (r, J)``.

    ``fun`` evaluates both and keeps ``J`` for ``x``; ``jac`` at that ``x`` returns it
    (scipy's 'lm' and 'trf' ask for ``jac`` at the point ``fun`` was just called at).
    ``calls``: ``evals`` (of ``f_and_jac``), ``fun``, ``jac``, ``jac_cached``.
    """
    cache = {"x": None, "J": None}
    calls = {"evals": 0, "fun": 0, "jac": 0, "jac_cached": 0}

    def evaluate(x):
        calls["evals"] += 1
        cache["x"] = cache["J"] = None         # the old Jacobian goes first: one in memory at a time
        r, J = f_and_jac(x)
        cache["x"], cache["J"] = np.array(x, copy=True), J
        return r, J

    def fun(x):
        calls["fun"] += 1
        return evaluate(x)[0]

    def jac(x):
        calls["jac"] += 1
        if cache["x"] is not None and np.array_equal(cache["x"], x):
            calls["jac_cached"] += 1
            return cache["J"]
        return evaluate(x)[1]

    return fun, jac, calls


@dataclass
class ScipyRun:
    """One ``least_squares`` run: the solution, its cost and how it got there.

    ``cost`` is the whitened residual sum of squares at ``x`` (from the ``cost``
    callable given to :func:`least_squares_run`, default ``|fun|²`` with ``fun``
    scipy's final residual vector, None if scipy raised);
    ``status``/``message``/``success`` are scipy's (status ``-99``: scipy raised,
    ``error`` says what); ``time`` is the wall time of the ``least_squares`` call (s).
    """

    x: np.ndarray
    cost: float
    nfev: int
    njev: int
    status: int
    message: str
    success: bool
    time: float
    method: str
    calls: dict = field(default_factory=dict)
    error: str | None = None
    fun: np.ndarray | None = None


def least_squares_run(f_and_jac, x0, *, method="lm", ftol=1e-12, xtol=1e-12, gtol=1e-12, x_scale="jac",
                      max_nfev=1000, fun=None, jac=None, cost=None, report_cost=True, **kwargs) -> ScipyRun:
    """``scipy.optimize.least_squares`` from ``x0`` on ``f_and_jac``'s residuals and analytic Jacobian.

    ``fun``/``jac`` override the shared pair (e.g. ``fun=res.residuals, jac='2-point'``
    for finite differences; ``f_and_jac`` may then be None).  ``cost(x)`` gives the
    reported cost (default ``|r(x)|²``: scipy's final residuals, or one more
    evaluation where scipy raised); ``report_cost=False`` skips it (``cost`` NaN).
    """
    from scipy.optimize import least_squares

    if fun is None:
        fun, jac_shared, calls = fun_and_jac(f_and_jac)
        jac = jac_shared if jac is None else jac
    else:
        calls = {"fun": 0, "jac": 0}
        inner_fun, inner_jac = fun, jac

        def fun(x):
            calls["fun"] += 1
            return inner_fun(x)

        if callable(inner_jac):
            def jac(x):
                calls["jac"] += 1
                return inner_jac(x)
    last = {"x": np.array(x0, float)}

    def tracked(x):
        last["x"] = x
        return fun(x)

    t0 = time.perf_counter()
    try:
        with np.errstate(all="ignore"):
            sol = least_squares(tracked, np.array(x0, float), jac=jac, method=method, ftol=ftol, xtol=xtol,
                                gtol=gtol, x_scale=x_scale, max_nfev=max_nfev, **kwargs)
        elapsed = time.perf_counter() - t0
        x, nfev, njev, final = sol.x, int(sol.nfev), int(sol.njev or 0), sol.fun
        status, message, success, error = int(sol.status), str(sol.message), bool(sol.success), None
    except Exception as exc:                  # noqa: BLE001 - a solver that raises has failed the case
        elapsed = time.perf_counter() - t0
        x, nfev, njev, final = np.array(last["x"], float), calls.get("fun", 0), calls.get("jac", 0), None
        status, message, success = -99, f"raised {type(exc).__name__}", False
        error = f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
    counted = dict(calls)
    if not report_cost:
        c = float("nan")
    elif cost is None and final is not None:
        c = float(np.sum(np.square(final)))
    elif cost is None:
        try:
            r = (f_and_jac(x)[0] if f_and_jac is not None else fun(x))
            c = float(np.sum(np.square(r)))
        except Exception:                      # noqa: BLE001
            c = float("inf")
    else:
        c = float(cost(x))
    if report_cost and not np.isfinite(c):
        c = float("inf")
    return ScipyRun(x, c, nfev, njev, status, message, success, elapsed, method, counted, error, final)


# ---------------------------------------------------------------------------- independent models
def independent_model(mech):
    """The hand-written model of ``mech`` (Trijoint without encoder, serial_mdh, hexapod)."""
    if mech.name == "trijoint_900h" and getattr(mech, "encoder", "none") == "none":
        return TrijointModel(getattr(mech, "assembly_mode", 1))
    if mech.name == "serial_mdh":
        return SerialModel.of(mech)
    if mech.name == "hexapod":
        return HexapodModel(mech.legs)
    raise ValueError(f"no independent model of {mech.name}")


def interleaved(fns, rounds=9, target=0.02):
    """Per-call times ``{name: array (rounds,)}`` of zero-argument callables, interleaved.

    Each round calls every function ``number`` times (chosen so that a round of
    the slowest takes about ``target`` s), in an order rotated per round.
    """
    names = list(fns)
    for fn in fns.values():
        fn()
    t0 = time.perf_counter()
    for fn in fns.values():
        fn()
    number = max(1, int(target / max((time.perf_counter() - t0) / len(fns), 1e-7)))
    out = {k: [] for k in names}
    for rnd in range(rounds):
        for k in names[rnd % len(names):] + names[:rnd % len(names)]:
            fn = fns[k]
            t = time.perf_counter()
            for _ in range(number):
                fn()
            out[k].append((time.perf_counter() - t) / number)
    return {k: np.array(v) for k, v in out.items()}


@dataclass
class ModelCheck:
    """What :func:`check_model` found (relative errors; times in s per call)."""

    label: str
    n: int
    err_f: float
    err_jd: float
    err_jv: float
    err_fd: float
    ok: bool
    t_model: float
    t_mechcal: float
    t_generated: float
    ratio: float
    ratio_min: float

    @property
    def no_slower(self) -> bool:
        return self.ratio <= 1.0


def _rel(a, b) -> float:
    """``max |a - b| / max |b|``."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    scale = float(np.max(np.abs(b))) if b.size else 0.0
    return float(np.max(np.abs(a - b)) / scale) if scale > 0 else float(np.max(np.abs(a - b), initial=0.0))


def _rel_columns(a, b) -> float:
    """The largest per-column relative error of Jacobians ``(n, m, p)``.

    Each column against its own largest value, but at least ``1e-3`` of the whole
    Jacobian's: a column that vanishes at this design (a tool point on a joint axis)
    holds rounding only (1e-13 of the positions), which no relative error can compare.
    """
    a, b = np.asarray(a, float), np.asarray(b, float)
    diff = np.abs(a - b).max(axis=(0, 1))
    ref = np.abs(b).max(axis=(0, 1))
    floor = 1e-3 * float(ref.max(initial=0.0)) or 1.0
    return float(np.max(diff / np.maximum(ref, floor), initial=0.0))


def _central_differences(model, d, S, V):
    """``df/dd`` of ``model`` by central differences (step ``1e-6 max(1, |d_j|)``)."""
    d = np.asarray(d, float)
    cols = []
    for j in range(d.size):
        h = 1e-6 * max(1.0, abs(d[j]))
        e = np.zeros_like(d)
        e[j] = h
        cols.append((model.f_and_df_dd(d + e, S, V)[0] - model.f_and_df_dd(d - e, S, V)[0]) / (2 * h))
    return np.stack(cols, axis=-1)


def check_model(model, mech, d, S, V, *, label=None, rtol=1e-10, rounds=9, out=print) -> ModelCheck:
    """An independent model against mechcal's ``f_and_df_dd`` at ``(d, S, V)``, and both timed.

    Values: ``max |f - f_mechcal| / max |f_mechcal|`` and the largest per-column
    relative error of ``df/dd`` (and of ``df/dV`` where both give it), each
    ``<= rtol``; the model's ``df/dd`` against its own central differences
    (truncation error about 1e-9: tolerance 1e-6).  Time: ``model.f_and_df_dd``,
    ``mech.f_and_df_dd`` and mechcal's generated code alone (``mech._code.f_dd``),
    interleaved; the ratio is the median of the per-round ratios model / mechcal.
    Prints one line (``out``) and returns a :class:`ModelCheck`.
    """
    label = label or mech.name
    S, V = np.asarray(S, float), np.asarray(V, float)
    f_ref, J_ref = mech.f_and_df_dd(d, S, V)
    f, J = model.f_and_df_dd(d, S, V)
    err_f, err_jd = _rel(f, f_ref), _rel_columns(J, J_ref)
    err_jv = float("nan")
    if not getattr(model, "explicit", True):
        err_jv = _rel_columns(model.jacobians(d, S, V)[2], mech.jacobians(d, S, V)[2])
    err_fd = _rel_columns(J, _central_differences(model, d, S, V))
    ok = max(err_f, err_jd, 0.0 if np.isnan(err_jv) else err_jv) <= rtol and err_fd <= 1e-6
    fns = {"model": lambda: model.f_and_df_dd(d, S, V), "mechcal": lambda: mech.f_and_df_dd(d, S, V)}
    code = getattr(mech, "_code", None)
    if code is not None and hasattr(code, "f_dd"):
        dd = np.asarray(d, float)
        fns["generated"] = lambda: code.f_dd(dd, S, V)
    t = interleaved(fns, rounds=rounds)
    ratio = float(np.median(t["model"] / t["mechcal"]))
    ratio_min = float(t["model"].min() / t["mechcal"].min())
    med = {k: float(np.median(v)) for k, v in t.items()}
    res = ModelCheck(label, len(S), err_f, err_jd, err_jv, err_fd, ok, med["model"], med["mechcal"],
                     med.get("generated", float("nan")), ratio, ratio_min)
    jv = "" if np.isnan(err_jv) else f", df/dV {err_jv:.1e}"
    gen = "" if "generated" not in med else f" (generated code alone {med['generated'] * 1e6:.1f} us)"
    out(f"model check {label} ({len(S)} poses): f {err_f:.1e}, df/dd {err_jd:.1e}{jv} relative to mechcal "
        f"(tolerance {rtol:g}): {'OK' if ok else 'MISMATCH'}; df/dd vs central differences {err_fd:.1e}")
    out(f"  time per call (median of {rounds} interleaved rounds): independent {med['model'] * 1e6:.1f} us, "
        f"mechcal f_and_df_dd {med['mechcal'] * 1e6:.1f} us{gen}; independent/mechcal {ratio:.2f} "
        f"(of minima {ratio_min:.2f}): {'no slower' if res.no_slower else 'SLOWER'}")
    return res


# ---------------------------------------------------------------------------- self-check
def main(argv=None):
    """Check every independent model against mechcal on typical inputs, and time both."""
    import argparse

    import mechcal
    from mechcal.simulation import pin_plate

    ap = argparse.ArgumentParser(description=main.__doc__)
    ap.add_argument("--rounds", type=int, default=9, help="interleaved timing rounds (default 9)")
    args = ap.parse_args(argv)
    from _common import git_state

    print(f"scipy_harness model checks; mechcal at {git_state(os.path.dirname(HERE))}")
    checks = []
    m = mechcal.load_mechanism("trijoint_900h")
    sim = mechcal.simulate(m, pin_plate(m), noise=0.002, machine_seed=1, seed=2)
    checks.append(check_model(independent_model(m), m, m.nominal, sim.data.S, sim.data.V,
                              label="trijoint_900h pin plate, at the nominal", rounds=args.rounds))
    rng = np.random.default_rng(0)
    ur = mechcal.load_mechanism("serial_mdh")
    for measure in ("position", "pose"):
        arm = mechcal.load_mechanism("serial_mdh", design={**_design_of(ur), "measure": measure})
        S = rng.uniform(-2.5, 2.5, (50, 6))
        d_true = arm.nominal + rng.uniform(-1, 1, arm.nominal.size) * np.where(
            np.array(arm.parameter_kinds) == "length", 1.0, 2e-3)
        V = arm.forward(d_true, S)
        checks.append(check_model(independent_model(arm), arm, arm.nominal, S, V, rounds=args.rounds,
                                  label=f"serial_mdh UR10-like, {measure}, at the nominal"))
    hexa = mechcal.load_mechanism("hexapod", legs=7)
    for n in (1000, 10_000):
        V = hexa.random_poses(n, rng)
        S = hexa.inverse(hexa.nominal + rng.uniform(-0.2, 0.2, hexa.nominal.size), V)
        checks.append(check_model(independent_model(hexa), hexa, hexa.nominal, S, V,
                                  label="hexapod 7 legs, at the nominal", rounds=args.rounds))
    bad = [c.label for c in checks if not c.ok]
    slow = [c.label for c in checks if not c.no_slower]
    print(f"MODELS: {len(checks) - len(bad)}/{len(checks)} agree with mechcal to 1e-10; "
          f"{len(checks) - len(slow)}/{len(checks)} no slower than mechcal's f_and_df_dd"
          + (f" (slower: {'; '.join(slow)})" if slow else ""))
    return 1 if bad else 0


def _design_of(mech) -> dict:
    """A design mapping of ``mech`` (units, joints, measure, nominal) to vary options of."""
    design = mech.design
    return {"units": dict(design.units), "joints": list(mech.joints), "measure": mech.measure,
            "nominal": dict(design.nominal)}


if __name__ == "__main__":
    sys.exit(main())
