"""The weak-subspace stage in a pipeline: checks, run, its part of results.nc and of the report."""

from __future__ import annotations

import numpy as np

from ...core.data import Measurements
from ...core.parameters import resolve_free, sigma_in_mechanism_units
from ...core.problem import CalibrationProblem
from ...core.solver import SolverOptions
from ...errors import UserError
from ..base import DatasetPart, Stage, lost_cells
from ..calibration.dataset import residual_unit
from ..calibration.report_errors import unit_of
from .parametrisation import WeakSubspace
from .report import report_items
from .search import ObjectiveTerm, modified_result, optimize_subspace, parse_rule
from .settings import SubspaceSettings


def _has_lines(data) -> bool:
    return data is not None and data.line is not None and bool(np.any(data.line != ""))


def prepare(settings: SubspaceSettings, registry, n_free: int, sets: dict):
    """The objective terms and the optimizer of ``settings``, everything checked.

    Raises UserErrors keyed relative to the stage's block (``objectives.0``,
    ``optimizer.name``, ``select``, ...); ``sets`` are the data sets present
    (``calibration`` and optionally ``selection``, ``validation``).
    """
    settings.spec().check(n_free)
    cal = sets["calibration"]
    terms = []
    for j, spec in enumerate(settings.objectives):
        try:
            objective = registry.objective_class(spec.name)(**spec.options)
        except UserError as exc:
            raise UserError(exc.bare_message, key=f"objectives.{j}") from None
        if objective.needs_lines and not _has_lines(cal):
            err = UserError(f"objective {spec.name!r} needs line labels (a 'line' column) in the "
                            f"calibration data", key=f"objectives.{j}")
            err.data_source = cal.source
            raise err
        terms.append(ObjectiveTerm(objective, spec.weight))
    opt = settings.optimizer
    try:
        opt_cls = registry.optimizer_class(opt.name)
    except UserError as exc:
        raise UserError(exc.bare_message, key="optimizer.name") from None
    if not opt_cls.multi_objective and not any(t.weight > 0 for t in terms):
        raise UserError("the weighted sum needs at least one positive weight", key="objectives")
    try:
        optimizer = opt_cls(population=opt.population, evaluations=opt.evaluations, seed=opt.seed,
                        **opt.options)
    except UserError as exc:
        raise UserError(exc.bare_message, key="optimizer") from None
    present = {k for k, v in sets.items() if v is not None}
    parse_rule(settings.select, terms, present, lambda name: registry.objective_class(name)(),
               {k for k, v in sets.items() if _has_lines(v)})
    return terms, optimizer


def run_modified(mechanism, data: Measurements, result, settings: SubspaceSettings, registry, *,
                 sigma=None, selection=None, validation=None, rcond=SolverOptions.rcond,
                 scaling=SolverOptions.scaling, progress=None):
    """The modified calibration of ``data`` from its plain calibration ``result``.

    The checked core of :func:`mechcal.modified_calibration` and of the
    pipeline's stage; ``rcond`` and ``scaling`` are the solver's.
    """
    sets = {"calibration": data, "selection": selection, "validation": validation}
    for ds in sets.values():
        # Its population of designs and its error norms take every output of every pose.
        lost = None if ds is None else lost_cells(mechanism, ds)
        if lost:
            raise UserError(f"the weak-subspace stage needs every output measured in every pose: {lost}",
                            ds.source)
    terms, optimizer = prepare(settings, registry, int(result.free.sum()), sets)
    weights = sigma_in_mechanism_units(mechanism, sigma, data)
    problem = CalibrationProblem(mechanism, data, result.free, weights)
    # The weak-subspace iterations start where the plain calibration started.
    space = WeakSubspace(problem, result.d_start, settings.spec(), rcond=rcond, scaling=scaling)
    outcome = optimize_subspace(space, terms, optimizer, result.d, rule=settings.select,
                                selection=selection, validation=validation, progress=progress,
                                make_objective=lambda name: registry.objective_class(name)())
    return modified_result(result, problem, outcome, validation)


class SubspaceStage(Stage):
    """The paper's modified calibration: optimise the weak components of the Newton steps."""

    name = "subspace"
    title = "Weak-subspace stage"
    description = "weak-subspace optimisation of the Newton steps against error norms (GA or NSGA-II)"
    settings_model = SubspaceSettings
    order = 10
    #: Its steps are least-squares Gauss-Newton steps, evaluated over a population of designs.
    losses = ("linear",)
    requires = ("measured_outputs", "explicit_weights", "no_priors")

    def check(self, run) -> None:
        try:
            prepare(self.settings, run.registry, _n_free(run), run.data)
        except UserError as exc:
            source = getattr(exc, "data_source", None)
            if source is not None:
                raise UserError(exc.bare_message, f"{source} (from {run.key('subspace', exc.key)})") from None
            raise run.locate(exc, "subspace") from None

    def run(self, run):
        s, cal = self.settings, run.calibration
        opt = s.optimizer
        with run.progress(opt.evaluations, f"subspace ({opt.name})", unit="eval") as update:
            return run_modified(run.mechanism, run.data["calibration"], run.result, s, run.registry,
                                sigma=cal.sigma, selection=run.data.get("selection"),
                                validation=run.data.get("validation"), rcond=cal.options.rcond,
                                scaling=cal.options.scaling, progress=update)

    @classmethod
    def dataset_part(cls, outcome, result) -> DatasetPart:
        return dataset_part(outcome, residual_unit(result))

    @classmethod
    def report_section(cls, outcome, result) -> list:
        return [""] + report_items(outcome, unit_of(result))

    @classmethod
    def figures(cls, outcome, result) -> list:
        from .figures import pareto

        return [("pareto", "Weak-subspace stage: the variants' objectives (their non-dominated front where "
                           "there are several) beside the Gauss-Newton solution's, and the chosen variant",
                 lambda: pareto(outcome, result))]


def _n_free(run) -> int:
    p = run.pipeline.parameters
    if p.free == "identifiable":
        return len(run.mechanism.parameter_names) - len(p.fixed)
    return int(resolve_free(run.mechanism, p.free, p.fixed).sum())


def dataset_part(o, unit) -> DatasetPart:
    """The subspace stage's variables (docs/results.md, 'Subspace stage')."""
    coords, data_vars, attrs = {}, {}, {}
    coords["variant"] = ("variant", np.arange(len(o.X)))
    coords["free"] = ("free", list(o.labels))
    # xarray forbids a variable named like one of its dimensions, so the variable
    # `objective` runs along the dimension `objective_name`.
    coords["objective_name"] = ("objective_name", list(o.objective_labels))
    coords["evaluation"] = ("evaluation", o.best_history[:, 0].astype(int))
    data_vars["d_gauss_newton"] = (("parameter",), o.d_gauss_newton,
                                   {"long_name": "plain Gauss-Newton solution"})
    data_vars["d_variant"] = (("variant", "parameter"), o.D)
    data_vars["subspace_variables"] = (("variant", "free"), o.X, {
        "long_name": "offsets of the freed step components from their least-squares values",
        "units": "scaled step coordinates (unit-norm columns of J)"})
    data_vars["subspace_lower"] = (("free",), o.lower)
    data_vars["subspace_upper"] = (("free",), o.upper)
    data_vars["objective_weight"] = (("objective_name",), o.weights)
    names = {"calibration": "objective", "selection": "selection_objective",
             "validation": "validation_objective"}
    for which, F in o.F.items():
        data_vars[names[which]] = (("variant", "objective_name"), F, {
            "long_name": f"objectives of each variant on the {which} data "
                         "(NaN: the objective needs line labels this data lacks)", "units": unit})
        data_vars[f"gauss_newton_{names[which]}"] = (("objective_name",), o.F_gauss_newton[which],
                                                     {"units": unit})
    data_vars["best_history"] = (("evaluation",), o.best_history[:, 1], {
        "long_name": "best weighted-sum objective after this many evaluations", "units": unit})
    data_vars["selected_variant"] = ((), np.int64(o.selected), {
        "long_name": "index of the selected variant; -1: the Gauss-Newton solution was kept"})
    attrs.update(subspace_optimizer=o.optimizer, subspace_select=o.rule,
                 subspace_message=o.message, selected_variant=int(o.selected))
    return DatasetPart(coords, data_vars, attrs)
