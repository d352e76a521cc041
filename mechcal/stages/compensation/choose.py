"""Fit every requested method, cross-validate it, choose one, score all on the validation data.

The choices, all on the calibration data's folds (docs/compensation.md):

* the map's smoothing (``auto``): the smoothest within one paired standard
  error of the best cross-validated loss;
* the extended model's order (``auto``): with ``criterion: cv`` the lowest
  within one standard error of the best, with ``bic`` the least BIC of the
  fits to all the calibration data;
* the method (``auto``): the least cross-validated loss, but a compensation
  only if it beats the plain model by more than ``margin`` paired standard
  errors.

The validation data are scored afterwards and only reported.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ...core import units as _units
from ...core.compensation import Compensation
from ...core.compensation.cross_validation import Score, bic, gain, one_se, output_error
from ...core.compensation.extended import ExtendedMechanism
from ...core.compensation.residual_map import SMOOTHING_GRID, ResidualMap
from ...errors import UserError
from . import methods
from .settings import CompensationSettings

LABELS = {"none": "plain model", "residual_map": "residual map", "extended": "extended model"}


@dataclass(frozen=True, eq=False)
class CompensationOutcome:
    """What the compensation stage found (``result.stages['compensation']``).

    Attributes
    ----------
    method, requested : str
        The method applied (``none``, ``residual_map``, ``extended``) and the one asked for.
    reason : str
        Why that method, in one sentence.
    cv, validation : dict of str to Score
        Cross-validated and (with validation data) held-out scores of every
        method evaluated, by method (mechanism units).
    gains : dict of str to (float, float)
        Per compensation: the mean loss it gains over the plain model and the
        gain's paired standard error (cross-validated).
    smoothings, map_scores, smoothing : the map's candidates, their scores, the chosen one
    orders, order_scores, order_bic, order : the extended model's candidates, their scores and
        BIC, the chosen one
    residual_map : ResidualMap or None
        The map fitted to all the calibration data (the chosen smoothing).
    extended : Result or None
        The extended model identified on all the calibration data (the chosen order).
    extended_mechanism : ExtendedMechanism or None
    compensation : Compensation
        What commanding the machine needs (the applied method).
    notes : tuple of str
        Methods left out and why.
    settings : CompensationSettings
    length_unit : str
        The data's length unit (the report's, via µm).
    mechanism_unit : str
    """

    method: str
    requested: str
    reason: str
    cv: dict
    validation: dict
    gains: dict
    settings: CompensationSettings
    compensation: Compensation
    smoothings: tuple = ()
    map_scores: list = field(default_factory=list)
    smoothing: float | None = None
    orders: tuple = ()
    order_scores: list = field(default_factory=list)
    order_bic: list = field(default_factory=list)
    order: int | None = None
    residual_map: ResidualMap | None = None
    extended: object | None = None
    extended_mechanism: ExtendedMechanism | None = None
    notes: tuple = ()
    length_unit: str = "mm"
    mechanism_unit: str = "mm"


def compensate(mechanism, data, result, settings: CompensationSettings, *, sigma=None, options,
               declared=None, validation=None) -> CompensationOutcome:
    """Run the compensation of ``data``'s plain calibration ``result`` (values already checked).

    ``declared`` are the mechanism's error axes (None: no extended model).
    """
    s = settings
    if s.method == "extended" and declared is None:
        raise UserError(f"{mechanism.name} declares no error axes for an extended model (docs/"
                        f"compensation.md says what a mechanism declares)", key="method")
    setup = methods.Setup.of(mechanism, data, result, sigma, options, s.folds, s.seed)
    cv, notes, found = {}, [], {}
    cv["none"], fold_d = methods.cv_plain(setup)
    if s.method in ("auto", "residual_map"):
        found.update(_residual_map(setup, s, fold_d, cv))
    if s.method in ("auto", "extended"):
        if declared is None:
            notes.append(f"extended model: {mechanism.name} declares no error axes")
        elif not s.orders():
            notes.append("extended model: no error terms (order below 2 and no drive_pitch)")
        else:
            found.update(_extended(setup, s, declared, data, mechanism, cv))
    gains = {}
    for m in cv:
        if m != "none":
            gains[m] = gain(cv["none"], cv[m], s.margin)[1:]
    method, reason = _choose(s, cv, gains)
    record = Compensation(method, setup.d, found["residual_map"] if method == "residual_map" else None,
                          *(_extended_record(found) if method == "extended" else ((), None, ())))
    scores = {} if validation is None else _validation(setup, validation, found)
    return CompensationOutcome(method, s.method, reason, cv, scores, gains, s, record, notes=tuple(notes),
                               length_unit=data.length_unit, mechanism_unit=mechanism.length_unit,
                               **{k: v for k, v in found.items() if k in _FIELDS})


_FIELDS = ("smoothings", "map_scores", "smoothing", "orders", "order_scores", "order_bic", "order",
           "residual_map", "extended", "extended_mechanism")


def _residual_map(setup, s, fold_d, cv) -> dict:
    rm = s.residual_map
    grid = SMOOTHING_GRID if rm.smoothing == "auto" else (float(rm.smoothing),)
    scores = methods.cv_map(setup, fold_d, rm.space, grid, rm.neighbors)
    # Simplest first: the largest smoothing (the map nearest an affine field) leads.
    order = np.argsort(grid)[::-1]
    k = int(order[one_se([scores[j] for j in order])])
    cv["residual_map"] = scores[k]
    return {"smoothings": tuple(grid), "map_scores": scores, "smoothing": grid[k],
            "residual_map": methods.full_map(setup, rm.space, grid[k], rm.neighbors)}


def _extended(setup, s, declared, data, mechanism, cv) -> dict:
    e = s.extended
    pitch = None if e.drive_pitch is None else \
        e.drive_pitch * _units.factor(data.length_unit, mechanism.length_unit)
    orders = s.orders()
    mechs = methods.extended_mechanisms(setup, declared, orders, pitch)
    scores = methods.cv_extended(setup, mechs)
    fits = [methods.fit_extended(setup, ext) for ext in mechs]
    crit = [bic(r.history[-1].lin.rss, r.n_equations or r.residual.size, r.rank) for r in fits]
    k = int(np.argmin(crit)) if e.criterion == "bic" else one_se(scores)
    cv["extended"] = scores[k]
    return {"orders": orders, "order_scores": scores, "order_bic": crit, "order": orders[k],
            "extended": fits[k], "extended_mechanism": mechs[k]}


def _choose(s, cv, gains) -> tuple[str, str]:
    if s.method != "auto":
        return s.method, f"{LABELS[s.method]} requested"
    rest = [m for m in cv if m != "none"]
    if not rest:
        return "none", "no compensation method was available"
    best = min(rest, key=lambda m: cv[m].mean)
    mean, se = gains[best]
    if mean > s.margin * se:
        return best, (f"{LABELS[best]}: the least cross-validated loss, {mean / se:.1f} standard "
                      f"errors below the plain model's (margin {s.margin:g})")
    if mean <= 0:
        why = "no compensation lowers the cross-validated loss"
    else:
        why = (f"the best, the {LABELS[best]}, gains only {mean / se:.1f} standard errors "
               f"(margin {s.margin:g})")
    return "none", f"plain model kept: {why}"


def _extended_record(found) -> tuple:
    ext, fit = found["extended_mechanism"], found["extended"]
    return tuple(ext.parameter_names), np.asarray(fit.d, float), ext.terms


def _validation(setup, data, found) -> dict:
    out = {"none": setup.score(output_error(setup.mechanism, setup.d, data.S, data.V))}
    if found.get("residual_map") is not None:
        out["residual_map"] = setup.score(methods.map_errors(setup, found["residual_map"], data))
    if found.get("extended") is not None:
        out["extended"] = setup.score(output_error(found["extended_mechanism"], found["extended"].d,
                                                   data.S, data.V))
    return out


def describe(score: Score, unit: str) -> tuple[str, str]:
    """``(rms, max)`` of a score as text (mechanism unit ``unit``, small lengths in µm)."""
    return _units.small_length(score.rms, unit), _units.small_length(score.max, unit)
