"""The calibration stage: Gauss-Newton with the SVD on the calibration data (always first)."""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from ...core.calibrate import make_problem, solve
from ...core.data import check_gross_errors
from ...core.parameters import check_sigma, resolve_free
from ...errors import DomainError, FitWarning, UserError, describe_rows
from ..base import Stage
from . import dataset, report
from .diagnosis import every_pose_off, explain_error, with_causes
from .settings import Gauge, Parameters, Solver, Weights


@dataclass(frozen=True)
class CalibrationSettings:
    """The pipeline's ``parameters:``, ``weights:`` and ``solver:`` blocks together."""

    parameters: Parameters
    weights: Weights | None
    solver: Solver
    gauge: Gauge | None = None

    @property
    def hold(self):
        return list(self.gauge.hold) if self.gauge is not None else []

    @property
    def sigma(self):
        return None if self.weights is None or not self.weights.sigma else dict(self.weights.sigma)


class CalibrationStage(Stage):
    """Calibrate the mechanism on ``data.calibration`` (the pipeline's top-level keys)."""

    name = "calibration"
    description = "Gauss-Newton with the SVD of the column-scaled Jacobian (parameters, weights, solver)"
    order = 0

    @classmethod
    def configured(cls, pipeline):
        return CalibrationSettings(pipeline.parameters, pipeline.weights, pipeline.solver, pipeline.gauge)

    def check(self, run) -> None:
        s = self.settings
        mech, cal = run.mechanism, run.data["calibration"]
        free = s.parameters.free
        try:
            # 'identifiable' is resolved on the data when the stage runs; check the names only.
            mask = resolve_free(mech, None if free == "identifiable" else free, s.parameters.fixed)
        except UserError as exc:
            raise run.locate(exc, "parameters") from None
        try:
            resolve_free(mech, s.hold or None, None)
        except UserError as exc:       # the names are the gauge block's, not parameters.free's
            raise run.locate(exc._copy(key=None), "gauge.hold") from None
        try:
            check_sigma(mech, s.sigma)
        except UserError as exc:
            raise run.locate(exc, "weights") from None
        make_problem(mech, cal, mask, s.sigma, count=free != "identifiable")
        # Every measured pose must lie in the model's domain at the start values (poses with
        # unmeasured outputs are solved, and reported, in the fit).
        factor = s.solver.outlier_factor if s.solver.loss == "linear" else 0.0
        for data in run.data.values():
            data = data.subset(np.concatenate([np.arange(b.start, b.stop) for b in data.parts
                                               if not b.unmeasured] or [np.zeros(0, int)]))
            if data.n == 0:
                continue
            try:
                check_domain(mech, mech.nominal, data)
            except DomainError as exc:
                # Most poses outside: a data problem more likely than a few unreachable poses.
                raise (explain_error(exc, mech, data) if len(exc.poses) > data.n // 2 else exc) from None
            residual = mech.f(mech.nominal, data.S, data.V)
            every_pose_off(mech, data, residual)
            check_gross_errors(residual, data, factor, mech.length_unit)

    def run(self, run):
        s = self.settings
        cal = run.data["calibration"]
        result = solve(run.mechanism, cal, free=s.parameters.free, fixed=s.parameters.fixed,
                       sigma=s.sigma, options=s.solver.options(), validation=run.data.get("validation"),
                       provenance=run.provenance, gauge=s.hold)
        result = with_causes(result, run.mechanism, cal)
        if result.verdict.code == "warning":
            warnings.warn(result.verdict.text(), FitWarning, stacklevel=2)
        return result

    @classmethod
    def dataset_part(cls, outcome, result):
        return dataset.dataset_part(result)

    @classmethod
    def report_section(cls, outcome, result, correlation_threshold=0.9):
        return report.report_lines(result, correlation_threshold)


def check_domain(mech, d, data):
    """Raise naming the poses (by label) that are outside the mechanism's domain at ``d``."""
    try:
        mech.check_domain(d, data.S, data.V)
    except DomainError as exc:
        labels = data.pose[list(exc.poses)]
        raise DomainError(f"{len(labels)} pose(s) outside the domain of {mech.name} at the design "
                          f"values (unreachable or on another assembly branch): poses "
                          f"{describe_rows(labels)}", exc.poses, data.source) from None
