"""The calibration solve: checked values in, a :class:`~mechcal.core.result.Result` out.

:func:`mechcal.calibrate` (the public entry point, :mod:`mechcal.api`) checks
every keyword with the same settings models as the pipeline and hands the
validated values to :func:`solve` here.
"""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np

from ..errors import RankDeficiencyWarning, UserError
from .accuracy import predicted_accuracy
from .common import column_norms
from .data import Measurements, check_gross_errors, extent, report_factors
from .gauge import gauge_motions, invariants
from .identifiability import analyse_linearization
from .parameters import resolve_free, sigma_in_mechanism_units
from .problem import CalibrationProblem, restrict
from .result import EstimatedOutputs, Result, ValidationResult
from .robust import DEFAULT_K, Loss, robust_scale
from .solver import SolverOptions, Status, decompose, gauss_newton
from .uncertainty import analyse, null_space_text
from .units import small_length
from .verdict import judge, with_warning


def start_values(mechanism, d0) -> np.ndarray:
    """The start values: ``d0`` checked, or the nominal design."""
    if d0 is None:
        return mechanism.nominal.copy()
    d = np.asarray(d0, dtype=float).copy()
    if d.shape != mechanism.nominal.shape or not np.isfinite(d).all():
        raise UserError(f"expected {mechanism.nominal.size} finite values", key="d0")
    return d


_DEFAULTS = SolverOptions()


def solve(mechanism, data: Measurements, *, free=None, fixed=None, sigma=None, d0=None,
          options: SolverOptions = _DEFAULTS, validation: Measurements | None = None,
          provenance=None, callback=None, gauge=None) -> Result:
    """Calibrate ``mechanism`` on ``data`` by Gauss-Newton with the SVD (values already checked).

    Parameters are those of :func:`mechcal.calibrate`, with the solver
    settings gathered in ``options``.  ``gauge``: parameters held at their
    start values to fix the gauge (instead of the minimum-norm default); they
    must remove null directions only.
    """
    if not isinstance(data, Measurements):
        raise TypeError("data: expected Measurements (see mechcal.read_measurements)")
    d_start = start_values(mechanism, d0)
    identifiable = isinstance(free, str) and free == "identifiable"
    mask = resolve_free(mechanism, None if identifiable else free, fixed)
    problem = make_problem(mechanism, data, mask, sigma, options.chunk_size, count=not identifiable)
    identifiability = None
    robust = options.loss != "linear"
    try:
        lin0 = problem.linearize(d_start)
        # With a robust loss the poses far off are what it fits around: only the check that
        # every pose is off stays.
        check_gross_errors(problem.residuals(d_start), data, 0.0 if robust else options.outlier_factor,
                           data.length_unit)
        structure = None
        if identifiable:
            # The candidates' first linearisation serves the analysis and the solve alike.
            lin_all, kept_svd = lin0, {}

            def kept_sigma(keep):
                kept_svd["lin"] = lin = restrict(lin_all, keep)
                kept_svd["svd"] = svd = decompose(lin, options.rcond, options.scaling)
                if options.scaling != "columns":
                    return np.linalg.svd(lin.R / column_norms(lin.R), compute_uv=False)
                return svd.sigma

            identifiability = analyse_linearization(mechanism, lin_all, mask, d_start, options.rcond,
                                                    kept_sigma=kept_sigma)
            kept_local = np.flatnonzero(identifiability.kept[mask])
            problem.set_free(identifiability.kept)
            if "lin" not in kept_svd:
                kept_sigma(kept_local)
            lin0 = kept_svd["lin"]
            if np.array_equal(d_start, mechanism.nominal):
                structure = kept_svd["svd"]
        elif gauge:
            lin0, structure = _hold_gauge(mechanism, problem, lin0, gauge, d_start, options)
        structure = structure or _structure(problem, d_start, lin0, options)
        start = np.array_equal(d_start, mechanism.nominal)
        cap = None if structure is None else structure.rank
        history, status, nfev = gauss_newton(problem, d_start, options, lin0=lin0, callback=callback,
                                             svd0=structure if start else None, rank_cap=cap)
        if robust:
            history, status, nfev = _robust_passes(problem, history, status, nfev, options, cap,
                                                   callback)
    except UserError as exc:
        raise exc.located(data.source) from None
    return make_result(mechanism, problem, history, status, nfev, d_start, validation, provenance,
                       identifiability=identifiability, structure=structure)


def _hold_gauge(mechanism, problem, lin_all, gauge, d_start, options):
    """Hold the ``gauge`` parameters: the linearisation without them, checked to lose no information.

    Holding a parameter the data do determine would bias the others: the
    rank with the held parameters fixed must be the rank with them free.
    """
    held = resolve_free(mechanism, list(gauge), None)
    mask = problem.free
    if (held & ~mask).any():
        name = mechanism.parameter_names[int(np.flatnonzero(held & ~mask)[0])]
        raise UserError(f"{name!r} is fixed already", key="gauge.hold")
    svd_all = decompose(lin_all, options.rcond, options.scaling)
    keep = mask & ~held
    lin = restrict(lin_all, np.flatnonzero(keep[mask]))
    problem.set_free(keep)
    svd = decompose(lin, options.rcond, options.scaling)
    if svd.rank < svd_all.rank:
        raise UserError(f"holding {', '.join(gauge)} fixes more than the gauge: the rank drops from "
                        f"{svd_all.rank} to {svd.rank} (hold only parameters that the gauge motions "
                        f"move, one per motion)", key="gauge.hold")
    return lin, (svd if np.array_equal(d_start, mechanism.nominal) else None)


def make_problem(mechanism, data, mask, sigma, chunk_size=_DEFAULTS.chunk_size, count=True):
    """The checked problem: weights usable for every block, more equations than free parameters.

    ``sigma`` in the data's units; ``count``: check the equations against ``mask``.
    """
    sigma_mech = sigma_in_mechanism_units(mechanism, sigma, data)
    try:
        problem = CalibrationProblem(mechanism, data, mask, sigma_mech, chunk_size)
    except UserError as exc:
        raise exc.located(data.source) from None
    pf = int(np.sum(mask))
    if count and problem.n_equations <= pf:
        unknowns = " (after the unmeasured outputs)" if problem.self_calibration else ""
        raise UserError(f"{data.n} poses give {problem.n_equations} equations{unknowns}, but {pf} "
                        f"parameters are free: need more than {pf} equations", data.source)
    return problem


#: Passes of the robust fit whose loss scale is re-estimated (``loss_scale: auto``).
ROBUST_PASSES = 3


def _robust_passes(problem, history, status, nfev, options, cap, callback):
    """Iteratively reweighted Gauss-Newton from the least-squares solution (see core/robust.py).

    Started from the least-squares solution, not the design: far from the
    solution every pose looks like an outlier (a redescending loss would give
    them all zero weight).  With ``loss_scale: auto`` the scale is the robust
    scale of the residuals, re-estimated after each pass until it settles.
    """
    auto = options.loss_scale == "auto"
    c_prev = None
    for _ in range(ROBUST_PASSES):
        d = history[-1].d
        if auto:
            white, _ = problem.whitened(d)
            n_res = int(np.isfinite(white).sum())
            dof = max(n_res - history[-1].svd.rank, 1)
            c = DEFAULT_K[options.loss] * robust_scale(white) * np.sqrt(n_res / dof)
        else:
            c = float(options.loss_scale)
        if not c > 0:          # an exact fit: nothing to reweight
            break
        problem.loss = Loss(options.loss, c)
        more, status, n = gauss_newton(problem, d, options, callback=callback, rank_cap=cap)
        history, nfev = history[:-1] + more, nfev + n
        if not auto or (c_prev is not None and abs(c - c_prev) <= 0.02 * c_prev):
            break
        c_prev = c
    return history, status, nfev


def _structure(problem, d_start, lin0, options):
    """The SVD at the nominal design, whose rank caps the iterates' (None if it cannot be had)."""
    nominal = problem.mechanism.nominal
    if np.array_equal(d_start, nominal):
        lin = lin0
    else:
        try:
            lin = problem.linearize(nominal)
        except UserError:          # the data do not fit the nominal design at all: no cap
            return None
    return decompose(lin, options.rcond, options.scaling)


def validation_result(mechanism, d, d_start, validation, sigma=None) -> ValidationResult:
    """Residuals of held-out poses at ``d`` and at the start values, in their data's units.

    Held-out self-calibration poses are solved for their unmeasured outputs
    (weighted by ``sigma``, mechanism units) at each ``d``.
    """
    fac = report_factors(mechanism.constraint_kinds, mechanism,
                         validation.length_unit, validation.angle_unit)
    try:
        if validation.self_calibration:
            held_out = CalibrationProblem(mechanism, validation, np.ones(len(d), bool), sigma)
            r_after, r_before = held_out.residuals(d), held_out.residuals(d_start)
        else:
            r_after = mechanism.f(d, validation.S, validation.V) * fac
            r_before = mechanism.f(d_start, validation.S, validation.V) * fac
    except UserError as exc:
        raise exc.located(validation.source) from None
    return ValidationResult(r_after, r_before, validation.pose, validation.source, validation.sha256)


def make_result(mechanism, problem, history, status, nfev, d_start, validation=None,
                provenance=None, extra=None, identifiability=None, structure=None) -> Result:
    """Assemble a :class:`Result` from a finished iteration history."""
    data, mask = problem.data, problem.free
    last = history[-1]
    names = mechanism.parameter_names
    gauge = _gauge(mechanism, history, structure) if last.svd.rank < int(mask.sum()) else None
    if last.svd.rank < int(mask.sum()):
        unc = analyse(last.svd, last.lin.rss, problem.n_equations, mask, names, structure, gauge)
        warnings.warn(
            f"rank deficient: rank {last.svd.rank} of {int(mask.sum())} free parameters; "
            f"not determined by the data: {null_space_text(unc.null_space)}. "
            f"The minimum-norm change from the start values (in the solver's scaled "
            f"coordinates) is returned.",
            RankDeficiencyWarning, stacklevel=3)
    val = None if validation is None else validation_result(mechanism, last.d, d_start, validation,
                                                             problem.sigma)
    white, weights = problem.whitened(last.d)
    converged = status in (Status.DEVIATIONS_STALLED, Status.SMALL_STEP)
    raw = problem.residuals(last.d)
    lengths = [j for j, k in enumerate(mechanism.constraint_kinds) if k == "length"]
    verdict = judge(white, data.pose, weighted=problem.sigma is not None, rank=last.svd.rank,
                    n_free=int(mask.sum()), cost=_ls_cost(white), cost_nominal=history[0].lin.rss,
                    converged=converged, status_text=status.message, unit=data.length_unit,
                    raw_scale=robust_scale(raw[:, lengths]) if lengths else 0.0,
                    extent=extent(mechanism, data))
    prov = {"data_source": data.source, "data_sha256": data.sha256}
    if validation is not None:
        prov.update(validation_source=validation.source, validation_sha256=validation.sha256)
    prov.update(provenance or {})
    result = Result(
        mechanism=mechanism.name, parameter_names=names, parameter_units=mechanism.parameter_units,
        parameter_kinds=mechanism.parameter_kinds,
        free=mask, d_nominal=d_start, d=last.d, history=history, status=status, nfev=nfev,
        rank=last.svd.rank, residual=raw, pose=data.pose,
        constraint_names=mechanism.constraint_names,
        constraint_kinds=mechanism.constraint_kinds, length_unit=data.length_unit,
        angle_unit=data.angle_unit, weighted=problem.sigma is not None,
        identifiability=identifiability, validation=val,
        provenance=prov, structure=structure, verdict=verdict,
        # the poses, so that the results record the region they calibrate (mechcal command)
        extra={"calibration_poses": {
            "inputs": mechanism.input_names, "input_units": mechanism.units_of(mechanism.input_kinds),
            "outputs": mechanism.output_names, "output_units": mechanism.units_of(mechanism.output_kinds),
            "derived": tuple(mechanism.derived_outputs), "S": data.S, "V": data.V},
               **(extra or {})},
        weights=weights, loss=problem.loss, n_equations=problem.n_equations, gauge=gauge,
        design=getattr(mechanism, "design", None))
    result = replace(result, outputs=_estimated_outputs(problem, result),
                     invariants=_invariants(mechanism, result))
    return _judge_accuracy(problem, result)


def _judge_accuracy(problem, result):
    """Predict the calibrated model's positioning error beside the nominal's; warn if it is worse."""
    mech, svd = problem.mechanism, result.history[-1].svd
    V = problem.outputs if problem.self_calibration else problem.data.V
    null = svd.V[:, svd.rank:] * svd.scale[:, None]
    try:
        acc = predicted_accuracy(mech, result.d, problem.data.S, V, result.covariance, result.free,
                                 null, svd.scale)
    except (np.linalg.LinAlgError, ValueError, UserError):   # no prediction is no verdict
        return result
    if acc is None:
        return result
    verdict = result.verdict
    if not acc.clearly_better and verdict is not None:
        unit = mech.length_unit
        how = "worse than" if acc.worse_than_nominal else "not clearly better than"
        verdict = with_warning(verdict, (
            f"the calibrated model is predicted to position {how} the nominal design "
            f"({small_length(acc.calibrated, unit)} vs {small_length(acc.nominal, unit)} RMS, from the "
            f"parameters' covariance and the design's manufacturing tolerances; this machine may well be "
            f"worse): the data do not determine the parameters well enough (more poses, a larger "
            f"workspace; for self-calibration, larger rotations)"))
    return replace(result, accuracy=acc, verdict=verdict)


def _gauge(mechanism, history, structure):
    """The mechanism's named gauge motions at the nominal design and at the solution."""
    at_solution = gauge_motions(mechanism, history[-1].d)
    if at_solution is None:
        return None
    return {"structure": gauge_motions(mechanism, mechanism.nominal) if structure is not None else None,
            "solution": at_solution}


def _estimated_outputs(problem, result):
    """Self-calibration: the unmeasured outputs per pose and their standard errors (data units)."""
    if not problem.self_calibration:
        return None
    free = result.free
    cov_free = result.covariance[np.ix_(free, free)]
    s2 = result.sigma_hat ** 2 if np.isfinite(result.sigma_hat) else np.nan
    V, se = problem.output_estimates(result.d, cov_free, s2)
    mech, data = problem.mechanism, problem.data
    fac = report_factors(mech.output_kinds, mech, data.length_unit, data.angle_unit)
    units = tuple(data.length_unit if k == "length" else data.angle_unit for k in mech.output_kinds)
    return EstimatedOutputs(mech.output_names, units, V * fac, se * fac)


def _invariants(mechanism, result):
    """The mechanism's gauge-invariant quantities at the solution, with standard errors."""
    N = np.column_stack([nd.coefficients for nd in result.null_space]) if result.null_space else None
    if N is not None:       # the null directions at the solution decide what is invariant there
        svd = result.history[-1].svd
        Nf = svd.V[:, svd.rank:] * svd.scale[:, None]
        N = np.zeros((result.d.size, Nf.shape[1]))
        N[result.free] = Nf
    return invariants(mechanism, result.d, result.covariance, N)


def _ls_cost(white) -> float:
    """The least-squares cost of whitened residuals (the same yardstick for every loss)."""
    return float(np.nansum(white * white))
