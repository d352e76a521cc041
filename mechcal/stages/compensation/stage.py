"""The compensation stage in a pipeline: checks, run (and the API's core), its report and results."""

from __future__ import annotations

import math
from dataclasses import replace

from ...core.compensation.cross_validation import spanning_poses
from ...core.compensation.extended import n_coefficients
from ...core.compensation.residual_map import check_size, minimum_centres
from ...core.parameters import resolve_free
from ...core.solver import SolverOptions
from ...errors import UserError
from ..base import DatasetPart, Stage
from . import report
from .axes import error_axes
from .choose import compensate
from .settings import CompensationSettings


def requirements(settings: CompensationSettings, mechanism, data, n_free: int, declared) -> None:
    """Everything about the data's size that the requested methods need (UserErrors keyed in the block).

    Each of ``folds`` folds holds out at least two poses (of those not spanning
    the box of the data,
    :func:`~mechcal.core.compensation.cross_validation.spanning_poses`); every
    training set (all but the largest fold) must leave the calibration more equations than free
    parameters, the map more poses than its spline's polynomial terms, and the
    extended model more equations than parameters at its highest order.
    """
    s = settings
    if data.self_calibration:
        raise UserError("needs measured outputs at every pose (the residuals are output errors); "
                        "these data leave outputs unmeasured (self-calibration)", key="")
    n, folds = data.n, s.folds
    held = n - int(spanning_poses(mechanism, data).sum())
    if held < 2 * folds:
        raise UserError(f"{folds}-fold cross-validation needs at least {2 * folds} calibration poses to "
                        f"hold out (two per fold) besides the {n - held} that span the data's box; the "
                        f"data have {n}", key="folds")
    train = n - math.ceil(held / folds)
    m = len(mechanism.constraint_names)
    if train * m <= n_free:
        raise UserError(f"a training set of {train} poses gives {train * m} equations for {n_free} free "
                        f"parameters: use fewer folds or more poses", key="folds")
    if s.method in ("auto", "residual_map"):
        rm = s.residual_map
        k = len(mechanism.input_names) if rm.space == "inputs" else \
            len(mechanism.output_names) - len(mechanism.derived_outputs)
        need = minimum_centres(k, rm.neighbors)
        if train < need:
            key = "residual_map.neighbors" if rm.neighbors and rm.neighbors >= k + 2 else "residual_map"
            raise UserError(f"the residual map needs at least {need} poses in each training set of the "
                            f"{folds}-fold cross-validation, which has {train} of the {n} calibration "
                            f"poses", key=key)
        check_size(n, k, rm.neighbors)
    if s.method in ("auto", "extended") and declared is not None:
        e = s.extended
        order = e.order if e.order != "auto" else e.max_order
        extra = n_coefficients(declared.axes, order, e.drive_pitch)
        if train * m <= n_free + extra:
            key = "extended.order" if e.order != "auto" else "extended.max_order"
            raise UserError(f"the extended model of order {order} has {n_free + extra} parameters, more "
                            f"than the {train * m} equations of a training set ({train} poses)", key=key)
    if s.method == "extended" and declared is None:
        raise UserError(f"{mechanism.name} declares no error axes for an extended model "
                        f"(docs/compensation.md: what a mechanism declares)", key="method")
    if s.method == "extended" and not s.orders():
        raise UserError("the extended model has no error terms: give an order of at least 2 or a "
                        "drive_pitch", key="extended")


_SOLVER = SolverOptions()


def run_compensation(mechanism, data, result, settings: CompensationSettings, *, sigma=None,
                     options: SolverOptions = _SOLVER, validation=None):
    """The compensation of ``data``'s plain calibration ``result``: the result with
    ``stages['compensation']``.  The checked core of :func:`mechcal.compensate` and of the stage."""
    if result.subspace is not None:
        raise UserError("compensates the plain calibration: it cannot follow the subspace stage "
                        "(run them in separate pipelines)", key="")
    declared = error_axes(mechanism) if settings.method in ("auto", "extended") else None
    requirements(settings, mechanism, data, int(result.free.sum()), declared)
    outcome = compensate(mechanism, data, result, settings, sigma=sigma, options=options,
                         declared=declared, validation=validation)
    return replace(result, stages={**result.stages, "compensation": outcome})


class CompensationStage(Stage):
    """Compensation of errors the model lacks: a residual map or an extended model, cross-validated."""

    name = "compensation"
    title = "Compensation"
    description = ("residual map or extended model (guide straightness, drive errors), chosen by "
                   "cross-validation")
    settings_model = CompensationSettings
    order = 20
    #: It compensates the plain calibration, not a subspace variant.
    conflicts = ("subspace",)
    requires = ("no_priors",)          # its refits (folds, the extended model) leave priors out

    def check(self, run) -> None:
        try:
            declared = error_axes(run.mechanism) if self.settings.method in ("auto", "extended") else None
            requirements(self.settings, run.mechanism, run.data["calibration"], _n_free(run), declared)
        except UserError as exc:
            raise run.locate(exc, "compensation") from None

    def run(self, run):
        cal = run.calibration
        try:
            return run_compensation(run.mechanism, run.data["calibration"], run.result, self.settings,
                                    sigma=cal.sigma, options=cal.options,
                                    validation=run.data.get("validation"))
        except UserError as exc:
            raise run.locate(exc, "compensation") from None

    @classmethod
    def dataset_part(cls, outcome, result) -> DatasetPart:
        return report.dataset_part(outcome)

    @classmethod
    def report_section(cls, outcome, result) -> list:
        return [""] + report.report_items(outcome)

    @classmethod
    def figures(cls, outcome, result) -> list:
        from .figures import compensation_map, compensation_scores

        return [("compensation_map", "The compensation map", lambda: compensation_map(outcome, result)),
                ("compensation_scores", "The compensation methods' errors",
                 lambda: compensation_scores(outcome, result))]


def _n_free(run) -> int:
    p = run.pipeline.parameters
    if p.free == "identifiable":
        return len(run.mechanism.parameter_names) - len(p.fixed)
    return int(resolve_free(run.mechanism, p.free, p.fixed).sum())
