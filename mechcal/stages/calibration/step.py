"""The calibration step: data checks, solve, verdict and warnings, once for the API and the pipeline.

:func:`mechcal.calibrate` and the pipeline's calibration stage both call
:func:`calibration_step` and get a :class:`CalibrationOutcome`: the result and
what later stages need of the calibration (the resolved free set, sigma in
the mechanism's units, the solver options used, the start used), so that no
stage reads the calibration's settings back from the raw pipeline.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from ...core.calibrate import solve
from ...core.data import Measurements, check_gross_errors, fill_lost_markers, missing_outputs
from ...core.parameters import resolve_free, sigma_in_mechanism_units
from ...core.priors import prior_sigmas
from ...core.problem import make_problem
from ...core.solver import SolverOptions
from ...core.start import Start, choose_start
from ...errors import DomainError, FitWarning, describe_rows, warn
from .diagnosis import every_pose_off, explain_error, with_causes


@dataclass(frozen=True)
class CalibrationSettings:
    """The pipeline's ``parameters:``, ``weights:``, ``solver:`` and ``gauge:`` blocks, checked."""

    parameters: object
    weights: object | None
    solver: object
    gauge: object | None = None

    @property
    def hold(self) -> list:
        return list(self.gauge.hold) if self.gauge is not None else []

    @property
    def sigma(self):
        """Sigma as stated (the data's units), or None."""
        return None if self.weights is None or not self.weights.sigma else dict(self.weights.sigma)

    @functools.cached_property
    def options(self) -> SolverOptions:
        """The solver's options (built once: the settings are frozen, the options immutable)."""
        return self.solver.options()


@dataclass(frozen=True)
class CalibrationOutcome:
    """What the calibration hands the stages after it.

    Attributes
    ----------
    result : Result
    settings : CalibrationSettings
    options : SolverOptions
        The solver's options as used.
    sigma : dict or None
        The stated standard deviations, in the data's units.
    sigma_mechanism : dict or None
        The same in the mechanism's units (what the problem whitens with).
    """

    result: object
    settings: CalibrationSettings
    options: SolverOptions
    sigma: dict | None
    sigma_mechanism: dict | None

    @property
    def free(self) -> np.ndarray:
        """The resolved free set (``free: identifiable`` decided)."""
        return self.result.free

    @property
    def start(self) -> Start:
        return self.result.start

    @property
    def d_start(self) -> np.ndarray:
        return self.result.d_start


def start_of(mechanism, data: Measurements, settings: CalibrationSettings, d0=None) -> Start:
    """The start the solve will use (the same rule, from the constraints alone): for checks before it."""
    params = settings.parameters
    mask = resolve_free(mechanism, None if params.free == "identifiable" else params.free, params.fixed)
    # With the priors, as the solve compares the costs of its candidate starts.
    prior = prior_sigmas(mechanism, params.prior.sigma if params.prior is not None else None)
    problem = make_problem(mechanism, data, mask, settings.sigma, settings.options.chunk_size, count=False,
                           prior=prior)
    return choose_start(mechanism, problem, problem.new_state(), settings.options.initial, d0)


def check_data(mechanism, data_sets, start: Start, options: SolverOptions, residual=None) -> None:
    """Every measured pose of every data set in the model's domain at the start values, and not every
    pose far off for a reason found (columns swapped, units, an option); gross errors refused.

    Poses with unmeasured outputs are solved, and reported, in the fit.  ``residual``: the first data
    set's constraints at the start values (mechanism units) where the caller has them (the solve's
    first linearisation): used, instead of evaluating them again, where every output is measured.
    """
    factor = options.outlier_factor if options.loss == "linear" else 0.0
    d = start.d
    for i, data in enumerate(data_sets):
        if data is None:
            continue
        if (i == 0 and residual is not None and residual.shape[0] == data.n
                and not any(b.unmeasured for b in data.parts) and missing_outputs(mechanism, data) is None):
            every_pose_off(mechanism, data, residual, d)
            check_gross_errors(residual, data, factor, mechanism.units_of(mechanism.constraint_kinds))
            continue
        data = data.subset(np.concatenate([np.arange(b.start, b.stop) for b in data.parts
                                           if not b.unmeasured] or [np.zeros(0, int)]))
        if data.n == 0:
            continue
        data = fill_lost_markers(mechanism, d, data)       # lost markers: no residual
        try:
            residual = check_domain(mechanism, d, data, start.initial)
        except DomainError as exc:
            # Most poses outside: a data problem more likely than a few unreachable poses.
            raise (explain_error(exc, mechanism, data, d) if len(exc.poses) > data.n // 2 else exc) from None
        every_pose_off(mechanism, data, residual, d)
        check_gross_errors(residual, data, factor, mechanism.units_of(mechanism.constraint_kinds))


def check_domain(mech, d, data, initial: str = "design") -> np.ndarray:
    """The constraints ``(n, m)`` at ``d``; raise naming the poses (by label) outside the domain there."""
    try:
        return mech.f(d, data.S, data.V)
    except DomainError as exc:
        labels = data.pose[list(exc.poses)]
        where = "the design values" if initial == "design" else "the start values"
        raise DomainError(f"{len(labels)} pose(s) outside the domain of {mech.name} at {where} "
                          f"(unreachable or on another assembly branch): poses "
                          f"{describe_rows(labels)}", exc.poses, data.source) from None


def calibration_step(mechanism, data: Measurements, settings: CalibrationSettings, *, d0=None,
                     validation=None, others=(), provenance=None, callback=None,
                     checked: bool = False) -> CalibrationOutcome:
    """Check the data at the start values, solve, judge, warn: the one calibration of the API and the stage.

    ``others``: further data sets checked with the calibration's (a pipeline's
    selection data); ``checked``: the stage's :meth:`check` did the data checks already.
    A verdict other than ``explains`` is a :class:`~mechcal.errors.FitWarning`.
    """
    options = settings.options

    def check(start, residual=None):
        if not checked:
            check_data(mechanism, [data, validation, *others], start, options, residual)

    params = settings.parameters
    prior = prior_sigmas(mechanism, params.prior.sigma if params.prior is not None else None)
    result = solve(mechanism, data, free=params.free, fixed=params.fixed, sigma=settings.sigma, d0=d0,
                   options=options, validation=validation, provenance=provenance, callback=callback,
                   gauge=settings.hold, check=check, prior=prior,
                   select=None if params.select == "none" else params.select, folds=params.folds,
                   seed=params.seed)
    result = with_causes(result, mechanism, data)
    if result.verdict.code != "explains":
        warn(result.verdict.text(), FitWarning)
    return CalibrationOutcome(result, settings, options, settings.sigma,
                              sigma_in_mechanism_units(mechanism, settings.sigma, data))


__all__ = ["CalibrationSettings", "CalibrationOutcome", "calibration_step", "check_data", "start_of",
           "check_domain"]
