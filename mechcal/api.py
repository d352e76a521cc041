"""The Python API: the same steps as the command line, each keyword checked by the pipeline's models.

Every function here checks its arguments with the settings models a pipeline
file is checked with (a value is refused with the same words either way),
then hands the validated values to the engine or to a stage.
"""

from __future__ import annotations

import numpy as np

from . import dataset as _dataset  # noqa: F401  (provides Result.dataset)
from ._threads import with_blas_limit
from ._version import __version__
from .core.data import Measurements, combine
from .core.mechanism import Mechanism
from .core.observability import candidates_from_targets
from .core.observability import observability as _observability
from .core.selection import select_poses as _select_poses
from .core.solver import SolverOptions
from .errors import UserError
from .io.measurements import read_measurements as _read_measurements
from .io.models import check_keywords
from .pipeline.run import run_pipeline as _run_pipeline
from .plugins import load_mechanism as _load_mechanism
from .plugins import registry
from .results.loaded import load_results
from .results.montecarlo import monte_carlo as _monte_carlo
from .simulation import simulate
from .stages.calibration import CalibrationSettings, calibration_step
from .stages.calibration.settings import Gauge, Parameters, Solver, Weights
from .stages.compensation import CompensationSettings, run_compensation
from .stages.subspace import run_modified
from .stages.subspace.optimizer import DEFAULT_EVALUATIONS, DEFAULT_POPULATION, DEFAULT_SEED
from .stages.subspace.parametrisation import SubspaceSpec
from .stages.subspace.settings import DEFAULT_OBJECTIVES, DEFAULT_OPTIMIZER, SubspaceSettings

__all__ = ["load_mechanism", "read_measurements", "calibrate", "modified_calibration", "compensate",
           "monte_carlo", "observability", "select_poses", "candidates_from_targets",
           "run_pipeline", "load_results",
           "simulate"]

_S = SolverOptions
_SUB = SubspaceSpec

# The engine's entry points, each with mechcal's BLAS threads (mechcal._threads).
observability = with_blas_limit(_observability)
select_poses = with_blas_limit(_select_poses)
monte_carlo = with_blas_limit(_monte_carlo)


def load_mechanism(name: str | None = None, design=None, *, symbolic=None, **options) -> Mechanism:
    """A registered mechanism, or one written in YAML, with a design.

    Parameters
    ----------
    name : str, optional
        Registry name (``mechcal plugins`` lists them), e.g. ``"trijoint_900h"``.
    design : str, Path, dict or Design, optional
        Design file or mapping; default the mechanism's own design (for a
        mechanism file: the file's nominal values, pin plate, ...).
    symbolic : str or Path, optional
        A mechanism file (docs/mechanisms.md, "Mechanisms written in YAML")
        instead of ``name``; give exactly one of the two.
    **options
        Mechanism options overriding the design's (e.g. ``assembly_mode=-1``).

    Raises
    ------
    UserError
        Unknown name (the message lists the known ones), a bad mechanism file
        (naming the file, the key and the line) or a bad design.
    mechcal.plugins.PluginError
        The mechanism's plugin broke the contract (a UserError naming the
        plugin, its distribution and the class).
    """
    return _load_mechanism(name, design, symbolic=symbolic, **options)


def read_measurements(path, mechanism: Mechanism, units=None, unmeasured=None):
    """Read measurements from CSV or netCDF (see docs/data.md).

    Parameters
    ----------
    path : str or Path
    mechanism : Mechanism
    units : dict, optional
        ``{"length": "mm", "angle": "rad"}`` of the file, where the file does
        not declare them (a file that does must agree).
    unmeasured : 'outputs' or list of str, optional
        Self-calibration data: ``'outputs'`` for every output the file has no
        column for, or the names of the outputs it does not measure.  Their
        values are estimated per pose with the parameters (docs/selfcal.md).
        Without it a missing column is an error.
    """
    return _read_measurements(path, mechanism, units, unmeasured=unmeasured)


@with_blas_limit
def run_pipeline(path_or_dict, output=None, quiet=True, keep_failed=False, report=True):
    """Run a pipeline (a YAML file or its content as a dict); write and return the result.

    A calibration that fails its verdict raises :class:`~mechcal.errors.FitFailed`
    (carrying the result) and writes nothing, unless ``keep_failed``.  With
    ``report`` (the default) ``report.html`` and ``figures/`` are written too.
    """
    return _run_pipeline(path_or_dict, output=output, quiet=quiet, keep_failed=keep_failed, report=report)


def _free_names(mechanism, free):
    """A boolean mask of ``free`` as the names it selects (the settings model takes names)."""
    if isinstance(free, np.ndarray) or (isinstance(free, (list, tuple)) and free
                                         and all(isinstance(x, (bool, np.bool_)) for x in free)):
        mask = np.asarray(free, bool)
        if mask.shape == (len(mechanism.parameter_names),):
            return [n for n, f in zip(mechanism.parameter_names, mask) if f]
    return list(free) if isinstance(free, tuple) else free


@with_blas_limit
def calibrate(mechanism, data, *, free=None, fixed=None, sigma=None, d0=None,
              loss: str = _S.loss, loss_scale=_S.loss_scale, max_iterations: int = _S.max_iterations,
              ftol: float = _S.ftol, xtol: float = _S.xtol,
              rcond: float = _S.rcond, scaling: str = _S.scaling, chunk_size: int = _S.chunk_size,
              outlier_factor: float = _S.outlier_factor, step_control: str = _S.step_control,
              initial: str = _S.initial, select: str | None = None, folds: int = 5, seed: int = 0,
              prior=None, validation=None, provenance=None, callback=None, gauge=None):
    """Calibrate ``mechanism`` on ``data`` by Gauss-Newton with the SVD.

    Parameters
    ----------
    mechanism : Mechanism
        The mechanism, with its nominal design (the reference; the start is chosen by ``initial``
        unless ``d0``).
    data : Measurements or list of Measurements
        Calibration measurements (see :func:`mechcal.read_measurements`); a
        list is combined (e.g. a few externally measured poses and many
        self-measured ones: mixed calibration; a pose is identified by its file and label).
    free : 'all', 'identifiable' or list of str, optional
        Parameters to calibrate (default all).  ``'identifiable'``: a maximal
        identifiable subset of all parameters (less ``fixed``), chosen by QR
        with column pivoting on the scaled Jacobian at the start values; the
        others are fixed and ``Result.identifiability`` says why.
    fixed : list of str, optional
        Parameters to keep at their start values.
    select : {'cross_validation'}, optional
        With ``free='identifiable'``: keep as many of the identifiable parameters
        (frames first, then the best determined) as ``folds``-fold cross-validation
        of the calibration data, seeded by ``seed``, supports
        (``Result.selection`` holds the curve).
    prior : dict, optional
        ``{name or glob: sigma}``: Gaussian priors on the corrections from the design,
        sigma in the mechanism's units or as a quantity (``'1mm'``, ``'0.5deg'``); not
        together with ``select``.
    sigma : dict, optional
        Standard deviation of each measured channel, in the data's units.
    d0 : array_like (p,), optional
        Start values (default: chosen by ``initial``); ``Result.d_start``
        records the start used, ``Result.start`` how it was chosen.
    max_iterations, ftol, xtol, rcond, scaling, chunk_size, outlier_factor, loss, loss_scale
        The solver's settings, as in a pipeline's ``solver:`` block
        (:class:`mechcal.core.solver.SolverOptions` says what each means;
        ``loss``: ``linear``, ``huber``, ``soft_l1``, ``cauchy`` or ``tukey``,
        see :mod:`mechcal.core.robust`).
    step_control : {'dogleg', 'lm'}
        What follows a Gauss-Newton step that raises the cost: a dogleg trust
        region (default) or Levenberg-Marquardt damping (docs/method.md).
    initial : {'auto', 'design'}
        ``auto`` (default): where the mechanism declares frames (a serial arm's
        base frame and tool point), start from their closed-form estimate if it
        fits better than the design; ``design``: start at the design.
    validation : Measurements or list of Measurements, optional
        Held-out poses: residuals before and after are reported.
    provenance : dict, optional
        Extra provenance (pipeline hash) recorded in the result.
    callback : callable, optional
        Called with a :class:`mechcal.core.solver.IterationInfo` at the start
        values and after every accepted step.
    gauge : list of str, optional
        Self-calibration: parameters held at their start values to fix the
        gauge (one per gauge motion), instead of the default minimum-norm
        change from the design; holding a parameter the data determine is an
        error (docs/selfcal.md).

    Returns
    -------
    Result
        With ``result.verdict``: whether the fit explains its data
        (:mod:`mechcal.core.verdict`); a verdict other than ``explains`` is
        also a :class:`~mechcal.errors.FitWarning`.  A failed fit is returned,
        not raised: look at ``result.verdict.code``.

    Raises
    ------
    UserError
        Bad arguments (the same messages as the pipeline's keys), too few
        poses, or poses outside the model's domain.
    """
    params = check_keywords(Parameters, free=_free_names(mechanism, "all" if free is None else free),
                            fixed=list(fixed or []), select=select or "none", folds=folds, seed=seed,
                            prior=None if prior is None else {"sigma": prior})
    weights = None if sigma is None else check_keywords(Weights, sigma=sigma)
    hold = check_keywords(Gauge, hold=list(gauge or []))
    solver = check_keywords(Solver, max_iterations=max_iterations, ftol=ftol, xtol=xtol, rcond=rcond,
                            scaling=scaling, chunk_size=chunk_size, outlier_factor=outlier_factor,
                            loss=loss, loss_scale=loss_scale, step_control=step_control, initial=initial)
    prov = {"mechcal_version": __version__, **(provenance or {})}
    data = _combined(data)
    validation = None if validation is None else _combined(validation)
    if not isinstance(data, Measurements):
        raise TypeError("data: expected Measurements (see mechcal.read_measurements)")
    settings = CalibrationSettings(params, weights, solver, hold)
    return calibration_step(mechanism, data, settings, d0=d0, validation=validation, provenance=prov,
                            callback=callback).result


def _combined(data):
    """One data set from a list of them (each keeps what it measures)."""
    if isinstance(data, (list, tuple)):
        if not all(isinstance(x, Measurements) for x in data):
            raise UserError("expected Measurements or a list of them (see mechcal.read_measurements)",
                            key="data")
        return combine(data)
    return data


@with_blas_limit
def modified_calibration(mechanism: Mechanism, data, result, *, sigma=None,
                         iterations: int = _SUB.iterations, free_directions: int = _SUB.free_directions,
                         freed: str = _SUB.freed, bound_factor: float = _SUB.bound_factor,
                         bounds=_SUB.bounds, objectives=DEFAULT_OBJECTIVES,
                         optimizer: str = DEFAULT_OPTIMIZER, population: int = DEFAULT_POPULATION,
                         evaluations: int = DEFAULT_EVALUATIONS, seed: int = DEFAULT_SEED,
                         select: str = "weights", selection=None, validation=None,
                         rcond: float = _S.rcond, scaling: str = _S.scaling, progress=None,
                         optimizer_options=None):
    """The paper's modified calibration: optimise the weak components of the Newton steps.

    Parameters
    ----------
    mechanism, data
        As for :func:`calibrate`.
    result : Result
        The plain calibration of ``data`` (its free parameters are used, and its
        solution is reported beside the variants).
    sigma : dict, optional
        The same weights as given to :func:`calibrate`.
    iterations, free_directions, freed, bound_factor, bounds
        See :class:`mechcal.stages.subspace.SubspaceSpec`.
    objectives : sequence of (name, weight) or (name, weight, options)
        Error norms (``mechcal plugins`` lists them) and their weights (>= 0).
    optimizer : str
        ``weighted_sum_ga`` (the best weighted sum) or ``nsga2`` (the Pareto set).
    population, evaluations, seed
        Optimizer settings; the same seed gives the same result.
    select : str
        ``weights``, ``knee`` or ``<set>:<objective>`` with ``<set>`` one of
        ``calibration``, ``selection``, ``validation``.
    selection, validation : Measurements, optional
        The selection set (chooses the variant) and the test set (reported only).
    rcond, scaling
        As for :func:`calibrate`.
    progress : callable, optional
        Called with the number of evaluations after each population.
    optimizer_options : dict, optional
        Options of the optimizer (``optimizer.options`` in a pipeline).

    Returns
    -------
    Result
        ``d`` is the selected variant; ``result.subspace`` holds the variants.
    """
    objs = []
    for entry in objectives:
        name, weight, *rest = entry
        objs.append({"name": name, "weight": weight, "options": rest[0] if rest else {}})
    settings = check_keywords(
        SubspaceSettings, prefix="subspace", iterations=iterations, free_directions=free_directions,
        freed=freed, bound_factor=bound_factor, bounds=bounds, objectives=objs, select=select,
        optimizer={"name": optimizer, "population": population, "evaluations": evaluations,
                   "seed": seed, "options": dict(optimizer_options or {})})
    solver = check_keywords(Solver, rcond=rcond, scaling=scaling)
    try:
        return run_modified(mechanism, data, result, settings, registry(), sigma=sigma,
                            selection=selection, validation=validation, rcond=solver.rcond,
                            scaling=solver.scaling, progress=progress)
    except UserError as exc:
        raise exc.under("subspace") from None


@with_blas_limit
def compensate(mechanism: Mechanism, data, result, *, method: str = "auto", folds: int = 5, seed: int = 0,
               margin: float = 2.0, residual_map=None, extended=None, sigma=None, validation=None,
               solver=None):
    """Compensation beyond the parametric model: a residual map or an extended model, cross-validated.

    Parameters
    ----------
    mechanism, data
        As for :func:`calibrate`.
    result : Result
        The plain calibration of ``data`` (its free parameters and solver
        settings are those the folds are fitted with).
    method : str
        ``auto`` (chosen by cross-validation), ``none``, ``residual_map`` or ``extended``.
    folds, seed, margin
        k of the k-fold cross-validation, the seed of the folds, and how many
        paired standard errors a compensation must gain over the plain model.
    residual_map, extended : dict, optional
        The methods' options, as in a pipeline's ``compensation:`` block
        (``{space, smoothing, neighbors}``, ``{order, max_order, drive_pitch,
        criterion}``; docs/compensation.md).
    sigma : dict, optional
        The same weights as given to :func:`calibrate`.
    validation : Measurements, optional
        Held-out data: only reported, never used for a choice.
    solver : dict, optional
        The solver's settings of the fits (a pipeline's ``solver:`` block).

    Returns
    -------
    Result
        ``result`` with ``stages["compensation"]``
        (:class:`mechcal.stages.compensation.CompensationOutcome`); its
        ``compensation`` commands the machine
        (:func:`mechcal.stages.compensation.command`).
    """
    settings = check_keywords(CompensationSettings, prefix="compensation", method=method, folds=folds,
                              seed=seed, margin=margin, residual_map=dict(residual_map or {}),
                              extended=dict(extended or {}))
    options = check_keywords(Solver, prefix="solver", **dict(solver or {})).options()
    if sigma is not None:
        check_keywords(Weights, sigma=sigma)
    data = _combined(data)
    validation = None if validation is None else _combined(validation)
    try:
        return run_compensation(mechanism, data, result, settings, sigma=sigma, options=options,
                                validation=validation)
    except UserError as exc:
        raise exc.under("compensation") from None
