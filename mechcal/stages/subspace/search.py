"""The modified calibration: tune the weak step components against error norms, pick a variant.

Three data sets play three roles (the protocol the method needs to be honest):
the calibration set is fitted (the optimizer sees only its errors); an
optional *selection* set (straightness lines, a second grid) chooses among the
variants; the validation set is only reported.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ...core.calibrate import validation_result
from ...core.data import Measurements, report_factors
from ...errors import UserError
from .optimizer import SearchProblem
from .parametrisation import INFEASIBLE, WeakSubspace

SETS = ("calibration", "selection", "validation")


@dataclass(frozen=True)
class ObjectiveTerm:
    """An objective with its weight in the weighted sum."""

    objective: object
    weight: float

    @property
    def label(self) -> str:
        return self.objective.label


@dataclass(frozen=True)
class SubspaceOutcome:
    """Everything the subspace stage found.

    Attributes
    ----------
    labels : tuple of str
        Names of the free variables (``i<iteration>_c<component>``).
    lower, upper : ndarray (n_var,)
        Their bounds (scaled step coordinates).
    X : ndarray (V, n_var)
        The variants' free variables.
    D : ndarray (V, p)
        The variants' parameters.
    objective_labels : tuple of str
    F : dict of str to ndarray (V, n_obj)
        Objectives of every variant on each data set present (``calibration``,
        ``selection``, ``validation``), in the data's units.
    F_gauss_newton : dict of str to ndarray (n_obj,)
        The same for the plain Gauss-Newton solution.
    d_gauss_newton : ndarray (p,)
    best_history : ndarray (E, 2)
        Evaluations so far and best weighted-sum objective so far.
    selected : int
        Index of the chosen variant; -1 where the plain Gauss-Newton solution was kept.
    rule : str
        The selection rule, as written.
    optimizer, message : str
    """

    labels: tuple
    lower: np.ndarray
    upper: np.ndarray
    X: np.ndarray
    D: np.ndarray
    objective_labels: tuple
    weights: np.ndarray
    F: dict
    F_gauss_newton: dict
    d_gauss_newton: np.ndarray
    best_history: np.ndarray
    selected: int
    rule: str
    optimizer: str
    message: str

    @property
    def d_selected(self) -> np.ndarray:
        return self.d_gauss_newton if self.selected < 0 else self.D[self.selected]


def parse_rule(rule: str, terms, sets_present, make_objective=None, sets_with_lines=None) -> tuple:
    """``'weights'``, ``'knee'`` or ``'<set>:<objective>'`` -> ``(rule,)`` or ``(set, objective)``.

    The objective of a set-based rule is one of ``terms`` (by label or name)
    or, through ``make_objective(name)``, any registered objective: a
    criterion for choosing need not be one the search minimises.  Errors are
    keyed ``select``.
    """
    if rule in ("weights", "knee"):
        return (rule,)
    parts = rule.split(":")
    if len(parts) != 2 or parts[0] not in SETS:
        raise UserError(f"expected 'weights', 'knee' or '<set>:<objective>' with <set> one of "
                        f"{', '.join(SETS)}, got {rule!r}", key="select")
    where, name = parts
    if where not in sets_present:
        raise UserError(f"{rule!r} needs {where} data (data.{where} is not given)", key="select")
    objective = next((t.objective for t in terms if name in (t.label, t.objective.name)), None)
    if objective is None:
        if make_objective is None:
            raise UserError(f"objective {name!r} is not among the stage's objectives "
                            f"({', '.join(t.label for t in terms)})", key="select")
        try:
            objective = make_objective(name)
        except UserError as exc:
            raise UserError(exc.bare_message, key="select") from None
    # A criterion that needs lines chooses nothing on a set without them (all NaN).
    if objective.needs_lines and sets_with_lines is not None and where not in sets_with_lines:
        raise UserError(f"{rule!r}: objective {name!r} needs line labels (a 'line' column) in the "
                        f"{where} data, which has none", key="select")
    return (where, objective)


def _has_lines(ds) -> bool:
    return ds.line is not None and bool(np.any(ds.line != ""))


def optimize_subspace(space: WeakSubspace, terms, optimizer, d_gauss_newton, *, rule="weights",
                      selection: Measurements | None = None, validation: Measurements | None = None,
                      progress=None, make_objective=None) -> SubspaceOutcome:
    """Run the search and choose a variant.

    Parameters
    ----------
    space : WeakSubspace
    terms : list of ObjectiveTerm
        The objectives the search minimises (on the calibration data).
    optimizer : Optimizer
    d_gauss_newton : ndarray (p,)
        The plain (converged) Gauss-Newton solution, reported beside the variants
        and kept where no variant beats it on a set-based selection rule.
    rule : str
        ``weights`` (least weighted sum on the calibration set), ``knee`` (the
        Pareto variant nearest the ideal point in normalised objectives), or
        ``<set>:<objective>`` (least objective on that set).
    make_objective : callable, optional
        ``name -> Objective`` for criteria that are not search objectives: the
        selection rule's, and ``straightness`` wherever a set has line labels.
    """
    data = space.problem.data
    sets = {"calibration": data, "selection": selection, "validation": validation}
    sets = {k: v for k, v in sets.items() if v is not None}
    parsed = parse_rule(rule, terms, sets, make_objective,
                        {k for k, ds in sets.items() if _has_lines(ds)})
    for t in terms:
        if t.objective.needs_lines and not _has_lines(data):
            raise UserError(f"objective {t.label!r} needs line labels (a 'line' column) in the data",
                            data.source)
    # Reported beside the search objectives (weight 0): the selection criterion, and
    # straightness on data that has lines (the paper's acceptance test).
    columns = list(terms)
    extra = [parsed[1]] if len(parsed) == 2 else []
    if make_objective is not None and any(_has_lines(ds) for ds in sets.values()):
        extra.append(make_objective("straightness"))
    for obj in extra:
        if obj.label not in [c.label for c in columns]:
            columns.append(ObjectiveTerm(obj, 0.0))
    n_search = len(terms)
    prepared = {
        name: [(j, c.objective.prepare(ds.V * _to_data_units(space, ds), ds.line, where=ds.source))
               for j, c in enumerate(columns) if not c.objective.needs_lines or _has_lines(ds)]
        for name, ds in sets.items()}

    def objectives_on(name, D, only_search=False):
        E, bad = space.errors(D, sets[name])
        ncol = n_search if only_search else len(columns)
        F = np.full((len(D), ncol), np.nan)
        for j, fn in prepared[name]:
            if j < ncol:
                F[:, j] = fn(E)
        F[bad] = INFEASIBLE
        return F

    def evaluate(T):
        D, bad = space.designs(T)
        F = objectives_on("calibration", D, only_search=True)
        F[bad] = INFEASIBLE
        return F

    weights = np.array([t.weight for t in terms], dtype=float)
    search = SearchProblem(evaluate, space.lower, space.upper, tuple(t.label for t in terms), weights,
                           progress)
    res = optimizer.minimize(search)
    D, _ = space.designs(res.X)
    F = {name: objectives_on(name, D) for name in sets}
    d_gn = np.asarray(d_gauss_newton, float)
    F_gn = {name: objectives_on(name, d_gn[None, :])[0] for name in sets}
    labels = tuple(c.label for c in columns)
    all_weights = np.array([c.weight for c in columns], dtype=float)
    if len(parsed) == 2:
        parsed = (parsed[0], labels.index(parsed[1].label))
    selected = _select(parsed, F, F_gn, all_weights, n_search)
    return SubspaceOutcome(space.labels, space.lower, space.upper, res.X, D, labels, all_weights,
                           F, F_gn, d_gn, res.best_history, selected, rule, optimizer.name,
                           res.message)


def _to_data_units(space, ds):
    mech = space.problem.mechanism
    return report_factors(mech.output_kinds, mech, ds.length_unit, ds.angle_unit)


def _select(parsed, F, F_gn, weights, n_search) -> int:
    cal = F["calibration"][:, :n_search]
    if parsed[0] == "weights":
        return int(np.argmin(cal @ weights[:n_search]))
    if parsed[0] == "knee":
        lo, hi = cal.min(axis=0), cal.max(axis=0)
        span = np.where(hi > lo, hi - lo, 1.0)
        return int(np.argmin(np.linalg.norm((cal - lo) / span, axis=1)))
    where, j = parsed
    values = F[where][:, j]
    best = int(np.nanargmin(values))
    # A variant is taken only if it beats the plain solution on the chosen criterion.
    return best if values[best] < F_gn[where][j] else -1


def modified_result(result, problem, outcome: SubspaceOutcome, validation=None):
    """The calibration result with ``d`` (and residuals) of the selected variant."""
    d = outcome.d_selected
    val = result.validation
    if validation is not None:
        val = validation_result(problem.mechanism, d, result.d_nominal, validation)
    return replace(result, d=d, residual=problem.residuals(d), validation=val,
                   stages={**result.stages, "subspace": outcome})
