"""The calibration stage: Gauss-Newton with the SVD on the calibration data (always first)."""

from __future__ import annotations

from ...core.parameters import check_sigma, resolve_free, resolve_holds
from ...core.priors import prior_sigmas
from ...core.problem import make_problem
from ...errors import UserError
from ..base import Stage
from . import dataset
from .step import CalibrationSettings, calibration_step, check_data, check_domain, start_of

__all__ = ["CalibrationStage", "CalibrationSettings", "check_domain"]


class CalibrationStage(Stage):
    """Calibrate the mechanism on ``data.calibration`` (the pipeline's top-level keys).

    Its outcome (:class:`~mechcal.stages.calibration.step.CalibrationOutcome`)
    is ``run.calibration``: what later stages read of the calibration.
    """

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
        if s.hold:
            try:
                resolve_holds(mech, s.hold, mask)
            except UserError as exc:
                raise run.locate(exc._copy(key=None), "gauge.hold") from None
        try:
            check_sigma(mech, s.sigma)
        except UserError as exc:
            raise run.locate(exc, "weights") from None
        try:
            prior = prior_sigmas(mech, s.parameters.prior.sigma if s.parameters.prior is not None else None)
        except UserError as exc:
            raise run.locate(exc, "parameters") from None
        make_problem(mech, cal, mask, s.sigma, count=free != "identifiable", prior=prior)
        check_data(mech, run.data.values(), start_of(mech, cal, s), s.options)

    def run(self, run):
        outcome = calibration_step(run.mechanism, run.data["calibration"], self.settings,
                                   validation=run.data.get("validation"), provenance=run.provenance,
                                   checked=True)
        run.calibration = outcome
        return outcome.result

    @classmethod
    def dataset_part(cls, outcome, result):
        return dataset.dataset_part(result)

    # (The calibration's part of the printed report and of report.html is the report's body:
    # it needs the evidence of every data set, which the report layer gathers.)
