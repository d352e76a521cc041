"""The scipy side of every benchmark that compares mechcal with ``scipy.optimize.least_squares``.

A module, not a benchmark.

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
* :func:`check_model` (from ``model_checks.py``, re-exported here): an
  independent model (``independent_models.py``) against mechcal's
  ``f_and_df_dd`` on the same inputs (relative errors, tolerance 1e-10) and
  against central differences, and both timed, interleaved.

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
from model_checks import ModelCheck, check_model, independent_model, interleaved  # noqa: E402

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
        out = self.mech.derivatives(d, S, V)
        return out.f, out.df_dd, out.df_dv, out.df_ds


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
            unknown = set(free) - set(names)
            if unknown:
                raise ValueError(f"free: unknown parameter(s) {sorted(unknown)}")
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
        return (f if self.sig is None else f * (1.0 / self.sig[0])).ravel()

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
    except (ValueError, np.linalg.LinAlgError, ArithmeticError):   # mechcal's UserError is a ValueError
        return float("inf")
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
