"""The calibration solve: checked values in, a :class:`~mechcal.core.result.Result` out.

:func:`mechcal.calibrate` (the public entry point, :mod:`mechcal.api`) checks
every keyword with the same settings models as the pipeline and hands the
validated values to :func:`solve` here.
"""

from __future__ import annotations

import functools
from dataclasses import replace

import numpy as np

from ..errors import RankDeficiencyWarning, UserError, warn
from .accuracy import predicted_accuracy
from .common import column_norms
from .data import Measurements, check_gross_errors, extent, missing_outputs, report_factors
from .gauge import gauge_motions, invariants
from .identifiability import analyse_linearization
from .model_selection import candidate_order, cross_validate, frames_only
from .parameters import resolve_free, resolve_holds
from .problem import CalibrationProblem, make_problem, restrict
from .result import Deferred, EstimatedOutputs, Result, ValidationResult
from .robust import ROBUST_PASSES, Loss, auto_loss_scale, robust_scale, scale_settled
from .solver import SolverOptions, Status, decompose, gauss_newton
from .start import Start, choose_start
from .uncertainty import analyse, null_space_text
from .units import small_length
from .verdict import judge, with_warning


def start_values(mechanism, d0) -> np.ndarray | None:
    """``d0`` checked (None: the start is chosen by ``solver: initial``)."""
    if d0 is None:
        return None
    d = np.asarray(d0, dtype=float).copy()
    if d.shape != mechanism.nominal.shape or not np.isfinite(d).all():
        raise UserError(f"expected {mechanism.nominal.size} finite values", key="d0")
    return d


_DEFAULTS = SolverOptions()


def solve(mechanism, data: Measurements, *, free=None, fixed=None, sigma=None, d0=None,
          options: SolverOptions = _DEFAULTS, validation: Measurements | None = None,
          provenance=None, callback=None, gauge=None, check=None, prior=None, select=None,
          folds: int = 5, seed: int = 0) -> Result:
    """Calibrate ``mechanism`` on ``data`` by Gauss-Newton with the SVD (values already checked).

    Parameters are those of :func:`mechcal.calibrate`, with the solver
    settings gathered in ``options``.  ``gauge``: parameters held at their
    start values to fix the gauge (instead of the minimum-norm default); they
    must remove null directions only.  ``check(start)``: the caller's checks of
    the data at the start values (:class:`~mechcal.core.start.Start`), before the fit, with the
    calibration data's constraints ``(n, m)`` there (mechanism units), where the start's linearisation
    has them (else None).
    ``prior``: the priors' standard deviations ``(p,)`` (NaN: none; :mod:`mechcal.core.priors`);
    ``select='cross_validation'`` (with ``free='identifiable'``): as many of the identifiable
    parameters as ``folds``-fold cross-validation supports (:mod:`mechcal.core.model_selection`).
    """
    if not isinstance(data, Measurements):
        raise TypeError("data: expected Measurements (see mechcal.read_measurements)")
    d_given = start_values(mechanism, d0)
    identifiable = isinstance(free, str) and free == "identifiable"
    mask = resolve_free(mechanism, None if identifiable else free, fixed)
    problem = make_problem(mechanism, data, mask, sigma, options.chunk_size, count=not identifiable,
                           prior=prior)
    selection = None
    state = problem.new_state()
    identifiability = None
    robust = options.loss != "linear"
    try:
        # Each start's cost from its linearisation: the solve needs the start's and the design's.
        lins = {}

        def cost(d):
            lins[d.tobytes()] = lin = problem.linearize(d, state)
            return lin.cost

        start = choose_start(mechanism, problem, state, options.initial, d_given, cost)
        # The constraints at the start, once: for the caller's data checks (in the mechanism's units)
        # and the gross-error check below.  Only where the start's linearisation succeeded: a start
        # outside the domain is the checks' to name.
        raw0 = problem.residuals(start.d, state) if start.d.tobytes() in lins else None
        if check is not None:
            check(start, None if raw0 is None else raw0 / report_factors(
                mechanism.constraint_kinds, mechanism, data.length_unit, data.angle_unit))
        lin0 = lins.get(start.d.tobytes()) or problem.linearize(start.d, state)
        # Where the model's exact redundancies are exact: the design, or the design with its frames
        # estimated (its placeholder frames -- a tool on the flange's axis, a base at the origin --
        # would cap directions the machine has); given start values are no such place.
        structural = start.initial != "given"
        lin_structure = lin0 if structural else lins.get(mechanism.nominal.tobytes())
        # With a robust loss the poses far off are what it fits around: only the check that
        # every pose is off stays.
        check_gross_errors(problem.residuals(start.d, state) if raw0 is None else raw0, data,
                           0.0 if robust else options.outlier_factor,
                           data.units_of(mechanism.constraint_kinds))
        svd0 = structure = None
        if identifiable:
            # The start's linearisation serves the analysis and the solve alike.
            kept_svd = {}

            def kept_sigma(keep):
                kept_svd["lin"] = lin = restrict(lin0, keep)
                kept_svd["svd"] = svd = decompose(lin, options.rcond, options.scaling)
                if options.scaling != "columns":
                    return np.linalg.svd(lin.R / column_norms(lin.R), compute_uv=False)
                return svd.sigma

            identifiability = analyse_linearization(mechanism, lin0, mask, start.d, options.rcond,
                                                    kept_sigma=kept_sigma)
            kept = identifiability.kept
            if select == "cross_validation":
                order = candidate_order(mechanism, identifiability)
                n_frames = sum(n in set(mechanism.frames.parameter_names) for n in order) \
                    if mechanism.frames is not None else 1
                selection = cross_validate(mechanism, data, order, n_frames, start.d, sigma, options,
                                           folds, seed)
                kept = np.isin(mechanism.parameter_names, selection.selected_names)
                kept_svd.clear()
            kept_local = np.flatnonzero(kept[mask])
            problem = problem.with_free(kept)
            if "lin" not in kept_svd:
                kept_sigma(kept_local)
            lin0 = kept_svd["lin"]
            if structural:
                structure = svd0 = kept_svd["svd"]
            elif lin_structure is not None:
                structure = decompose(restrict(lin_structure, kept_local), options.rcond, options.scaling)
        elif gauge:
            problem, lin0, lin_structure = _hold_gauge(mechanism, problem, lin0, lin_structure, gauge,
                                                       options)
        if structure is None and lin_structure is not None:
            structure = decompose(lin_structure, options.rcond, options.scaling)
            svd0 = structure if structural else None
        cap = None if structure is None else structure.rank
        history, status, nfev = gauss_newton(problem, start.d, options, state=state, lin0=lin0,
                                             callback=callback, svd0=svd0, rank_cap=cap)
        if robust:
            problem, history, status, nfev = _robust_passes(problem, state, history, status, nfev,
                                                            options, cap, callback)
    except UserError as exc:
        raise exc.located(data.source) from None
    result = make_result(mechanism, problem, state, history, status, nfev, start, validation, provenance,
                         identifiability=identifiability, structure=structure)
    if selection is not None:
        result = replace(result, selection=selection)
    return _against_frames_only(mechanism, data, validation, result, sigma, options, prior)


def _against_frames_only(mechanism, data, validation, result, sigma, options, prior):
    """With validation data and declared frames: warn where a fit of the frames alone predicts them better."""
    try:
        compared = frames_only(mechanism, data, validation, result, sigma, options, prior)
    except UserError:
        compared = None
    if compared is None:
        return result
    verdict = result.verdict
    if compared.worse and verdict is not None:
        verdict = with_warning(verdict, (
            f"the calibrated model predicts the validation poses worse than a fit of the "
            f"{compared.n_frames} frame parameters alone on the same calibration data (whitened RMS "
            f"{compared.calibrated:.3g} vs {compared.frames_only:.3g}): more free parameters than these "
            f"data support (parameters: {{select: cross_validation}}, priors, or more poses)"))
    return replace(result, frames_only=compared, verdict=verdict)


def _hold_gauge(mechanism, problem, lin_all, lin_design, gauge, options):
    """Hold the ``gauge`` parameters: the problem and linearisations without them, checked to lose
    no information.

    Holding a parameter the data do determine would bias the others: the
    rank with the held parameters fixed must be the rank with them free.
    """
    mask = problem.free
    keep = mask & ~resolve_holds(mechanism, gauge, mask)
    svd_all = decompose(lin_all, options.rcond, options.scaling)
    columns = np.flatnonzero(keep[mask])
    lin = restrict(lin_all, columns)
    svd = decompose(lin, options.rcond, options.scaling)
    if svd.rank < svd_all.rank:
        raise UserError(f"holding {', '.join(gauge)} fixes more than the gauge: the rank drops from "
                        f"{svd_all.rank} to {svd.rank} (hold only parameters that the gauge motions "
                        f"move, one per motion)", key="gauge.hold")
    design = None if lin_design is None else restrict(lin_design, columns)
    return problem.with_free(keep), lin, design


def _robust_passes(problem, state, history, status, nfev, options, cap, callback):
    """Iteratively reweighted Gauss-Newton from the least-squares solution (see core/robust.py).

    Started from the least-squares solution, not the design: far from the
    solution every pose looks like an outlier (a redescending loss would give
    them all zero weight).  With ``loss_scale: auto`` the scale is the robust
    scale of the residuals, re-estimated after each pass until it settles.
    Returns the problem with its final loss, the history, status and count.
    """
    auto = options.loss_scale == "auto"
    c_prev = float("nan")
    for _ in range(ROBUST_PASSES):
        d = history[-1].d
        if auto:
            white, _ = problem.whitened(d, state)
            n_res = int(np.isfinite(white).sum())
            dof = max(n_res - history[-1].svd.rank, 1)
            c = float(auto_loss_scale(options.loss, robust_scale(white), n_res, dof))
        else:
            c = float(options.loss_scale)
        if not c > 0:          # an exact fit: nothing to reweight
            break
        problem = problem.with_loss(Loss(options.loss, c))
        more, status, n = gauss_newton(problem, d, options, state=state, callback=callback, rank_cap=cap)
        history, nfev = history[:-1] + more, nfev + n
        if not auto or scale_settled(c, c_prev):
            break
        c_prev = c
    return problem, history, status, nfev


def validation_result(mechanism, d, d_before, validation, sigma=None) -> ValidationResult:
    """Residuals of held-out poses at ``d`` and at ``d_before`` (the design), in their data's units.

    Held-out self-calibration poses are solved for their unmeasured outputs
    (weighted by ``sigma``, mechanism units) at each ``d``.
    """
    fac = report_factors(mechanism.constraint_kinds, mechanism,
                         validation.length_unit, validation.angle_unit)
    try:
        if validation.self_calibration or missing_outputs(mechanism, validation) is not None:
            held_out = CalibrationProblem(mechanism, validation, np.ones(len(d), bool), sigma)
            r_after, r_before = held_out.residuals(d), held_out.residuals(d_before)
        else:
            r_after = mechanism.f(d, validation.S, validation.V) * fac
            r_before = mechanism.f(d_before, validation.S, validation.V) * fac
    except UserError as exc:
        raise exc.located(validation.source) from None
    return ValidationResult(r_after, r_before, validation.pose, validation.source, validation.sha256,
                            validation.source_file)


def make_result(mechanism, problem, state, history, status, nfev, start: Start, validation=None,
                provenance=None, extra=None, identifiability=None, structure=None) -> Result:
    """Assemble a :class:`Result` from a finished iteration history (``state``: the solve's)."""
    data, mask = problem.data, problem.free
    last = history[-1]
    names = mechanism.parameter_names
    gauge = _gauge(mechanism, history, structure) if last.svd.rank < int(mask.sum()) else None
    if last.svd.rank < int(mask.sum()):
        unc = analyse(last.svd, last.lin.rss, problem.n_equations, mask, names, structure, gauge)
        warn(
            f"rank deficient: rank {last.svd.rank} of {int(mask.sum())} free parameters; "
            f"not determined by the data: {null_space_text(unc.null_space)}. "
            f"The minimum-norm change from the start values (in the solver's scaled "
            f"coordinates) is returned.",
            RankDeficiencyWarning)
    design = mechanism.nominal.copy()
    val = None if validation is None else validation_result(mechanism, last.d, design, validation,
                                                             problem.sigma)
    white, weights = problem.whitened(last.d, state)
    raw = problem.residuals(last.d, state)
    lengths = [j for j, k in enumerate(mechanism.constraint_kinds) if k == "length"]
    verdict = judge(white, data.pose, weighted=problem.sigma is not None, rank=last.svd.rank,
                    n_free=int(mask.sum()), cost=_ls_cost(white), cost_nominal=start.design_cost,
                    # the start's cost by the same yardstick (no priors, no loss weights), where it is said
                    cost_start=None if status.converged else _ls_cost(problem.whitened(start.d, state)[0]),
                    initial=start.initial, iteration_limit=status == Status.MAX_ITERATIONS,
                    converged=status.converged, status_text=status.message, unit=data.length_unit,
                    frames=mechanism.frames is not None, priors=problem.n_equations - problem.data_equations,
                    raw_scale=robust_scale(raw[:, lengths]) if lengths else 0.0,
                    extent=extent(mechanism, data))
    prov = {"data_source": data.source, "data_sha256": data.sha256}
    if validation is not None:
        prov.update(validation_source=validation.source, validation_sha256=validation.sha256)
    prov.update(provenance or {})
    result = Result(
        mechanism=mechanism.name, parameter_names=names, parameter_units=mechanism.parameter_units,
        parameter_kinds=mechanism.parameter_kinds,
        free=mask, d_nominal=design, d=last.d, history=history, status=status, nfev=nfev,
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
            "derived": tuple(mechanism.derived_outputs), "S": data.S, "V": data.V,
            "source_file": data.source_file},
               **(extra or {})},
        weights=weights, loss=problem.loss, n_equations=problem.n_equations, gauge=gauge,
        design=mechanism.design, d_start=start.d, start=start)
    # Read by reports and datasets, not by a study's metric or a Monte Carlo draw: computed on first
    # read (the outputs on a copy of the solve's pose estimates, at this solution).
    d = last.d
    if problem.self_calibration:
        estimates = problem.new_state()
        estimates.outputs, estimates.estimated = state.outputs.copy(), state.estimated
        lean = problem.with_free(problem.free)     # without its work array: the result may live long
        result.deferred["outputs"] = Deferred(functools.partial(_estimated_outputs, lean, estimates, d))
    result.deferred["invariants"] = Deferred(functools.partial(_invariants, mechanism, d))
    return _judge_accuracy(problem, state, result)


def _judge_accuracy(problem, state, result):
    """Predict the calibrated model's positioning error beside the nominal's; warn if it is worse."""
    mech, svd = problem.mechanism, result.history[-1].svd
    V = state.outputs if problem.self_calibration else problem.data.V
    null = svd.V[:, svd.rank:] * svd.scale[:, None]
    # df/dd (and df/dv) at the solution from its linearisation, where the solve kept them.
    jac = state.jacobian
    if jac is None or jac[0] != np.asarray(result.d, float).tobytes():
        jac = (None, None, None)
    try:
        acc = predicted_accuracy(mech, result.d, problem.data.S, V, result.covariance, result.free,
                                 null, svd.scale, normal=problem.sensitivity_normal(svd.R), df_dd=jac[1],
                                 df_dv=jac[2])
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
    # The result is still the solve's own (as in Result.__post_init__): completed in place.
    object.__setattr__(result, "accuracy", acc)
    object.__setattr__(result, "verdict", verdict)
    return result


def _gauge(mechanism, history, structure):
    """The mechanism's named gauge motions at the nominal design and at the solution."""
    at_solution = gauge_motions(mechanism, history[-1].d)
    if at_solution is None:
        return None
    return {"structure": gauge_motions(mechanism, mechanism.nominal) if structure is not None else None,
            "solution": at_solution}


def _estimated_outputs(problem, state, d, result):
    """Self-calibration: the unmeasured outputs per pose at ``d`` and their standard errors (data units)."""
    free = result.free
    cov_free = result.covariance[np.ix_(free, free)]
    s2 = result.sigma_hat ** 2 if np.isfinite(result.sigma_hat) else np.nan
    V, se = problem.output_estimates(d, cov_free, s2, state)
    mech, data = problem.mechanism, problem.data
    fac = report_factors(mech.output_kinds, mech, data.length_unit, data.angle_unit)
    units = data.units_of(mech.output_kinds)
    return EstimatedOutputs(mech.output_names, units, V * fac, se * fac)


def _invariants(mechanism, d, result):
    """The mechanism's gauge-invariant quantities at the solution ``d``, with standard errors."""
    N = None
    if result.null_space:   # the null directions at the solution decide what is invariant there
        svd = result.history[-1].svd
        Nf = svd.V[:, svd.rank:] * svd.scale[:, None]
        N = np.zeros((d.size, Nf.shape[1]))
        N[result.free] = Nf
    return invariants(mechanism, d, result.covariance, N)


def _ls_cost(white) -> float:
    """The least-squares cost of whitened residuals (the same yardstick for every loss; NaN: no row)."""
    sq = white * white
    return float(sq.sum() if np.isfinite(sq).all() else np.nansum(sq))
