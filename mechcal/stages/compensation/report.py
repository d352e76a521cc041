"""The compensation stage's part of results.nc (docs/results.md, "Compensation stage") and of the report."""

from __future__ import annotations

import json

import numpy as np

from ...core import units as _units
from ...core.compensation.extended import term_records
from ...core.compensation.residual_map import DEGREE, KERNEL
from ..base import DatasetPart
from ..table import Column, Table, text_lines
from .choose import LABELS, describe


def dataset_part(o) -> DatasetPart:
    """Every method's scores (data length unit); the applied map or extended model (mechanism units)."""
    to_data = _units.factor(o.mechanism_unit, o.length_unit)
    coords, data_vars = {}, {}
    names = list(o.cv)
    coords["compensation_candidate"] = ("compensation_candidate", names)
    unit = {"units": o.length_unit}

    def table(prefix, scores, dim, what):
        data_vars[f"{prefix}_rms"] = ((dim,), np.array([s.rms for s in scores]) * to_data,
                                      {**unit, "long_name": f"RMS of the length outputs' errors, {what}"})
        data_vars[f"{prefix}_max"] = ((dim,), np.array([s.max for s in scores]) * to_data,
                                      {**unit, "long_name": f"largest absolute length output error, {what}"})
        data_vars[f"{prefix}_loss"] = ((dim,), np.array([s.mean for s in scores]), {
            "long_name": f"mean per-pose loss sum_q (u_q / sigma_q)^2, {what}", "units": "1 (whitened)"})

    table("compensation_cv", [o.cv[m] for m in names], "compensation_candidate", "cross-validated")
    if o.validation:
        vnames = list(o.validation)
        coords["compensation_validated"] = ("compensation_validated", vnames)
        data_vars["compensation_validation_rms"] = (("compensation_validated",), np.array(
            [o.validation[m].rms for m in vnames]) * to_data, {**unit, "long_name": "validation data: RMS"})
        data_vars["compensation_validation_max"] = (("compensation_validated",), np.array(
            [o.validation[m].max for m in vnames]) * to_data, {**unit, "long_name": "validation data: max"})
    data_vars["compensation_gain"] = (("compensation_candidate",), np.array(
        [o.gains.get(m, (np.nan, np.nan))[0] for m in names]), {
        "long_name": "cross-validated mean loss gained over the plain model", "units": "1 (whitened)"})
    data_vars["compensation_gain_se"] = (("compensation_candidate",), np.array(
        [o.gains.get(m, (np.nan, np.nan))[1] for m in names]), {"long_name": "its paired standard error"})
    if o.smoothings:
        coords["map_smoothing"] = ("map_smoothing", np.array(o.smoothings, float))
        table("map_cv", o.map_scores, "map_smoothing", "cross-validated, per smoothing")
    if o.orders:
        coords["extended_order"] = ("extended_order", np.array(o.orders, int))
        table("extended_cv", o.order_scores, "extended_order", "cross-validated, per order")
        data_vars["extended_bic"] = (("extended_order",), np.array(o.order_bic, float),
                                     {"long_name": "BIC of the fit to all calibration data"})
    s = o.settings
    attrs = {"compensation_method": o.method, "compensation_requested": o.requested,
             "compensation_reason": o.reason, "compensation_folds": int(s.folds),
             "compensation_seed": int(s.seed), "compensation_margin": float(s.margin),
             "compensation_notes": "; ".join(o.notes), "compensation_units": o.mechanism_unit}
    c = o.compensation
    if c.method == "residual_map":
        rm = c.map
        coords["map_coordinate"] = ("map_coordinate", list(rm.names))
        coords["map_centre"] = ("map_centre", np.arange(len(rm.centres)))
        data_vars["map_centres"] = (("map_centre", "map_coordinate"), rm.centres, {
            "long_name": "the calibration poses, scaled: (x - map_offset) / map_scale", "units": "1"})
        data_vars["map_values"] = (("map_centre", "map_coordinate"), rm.values, {
            "long_name": "residual displacements at the centres", "units": "mechanism units"})
        data_vars["map_offset"] = (("map_coordinate",), rm.offset, {"units": "mechanism units"})
        data_vars["map_scale"] = (("map_coordinate",), rm.scale, {"units": "mechanism units"})
        attrs.update(map_space=rm.space, map_kernel=KERNEL, map_degree=DEGREE,
                     map_smoothing_selected=float(rm.smoothing),
                     map_neighbors=-1 if rm.neighbors is None else int(rm.neighbors))
    elif c.method == "extended":
        fit = o.extended
        coords["extended_parameter"] = ("extended_parameter", list(c.extended_names))
        data_vars["d_extended"] = (("extended_parameter",), c.extended_d, {
            "long_name": "the extended model's parameters (dimensions, then error coefficients)",
            "units": "per parameter: see extended_unit"})
        data_vars["extended_std_error"] = (("extended_parameter",), fit.std_error)
        data_vars["extended_unit"] = (("extended_parameter",), np.array(list(fit.parameter_units)))
        attrs.update(extended_order_selected=int(o.order), extended_criterion=s.extended.criterion,
                     extended_terms=json.dumps(term_records(c.terms)), extended_rank=int(fit.rank),
                     extended_base=o.extended_mechanism.base.name,
                     extended_drive_pitch=float("nan") if s.extended.drive_pitch is None
                     else float(s.extended.drive_pitch))
    return DatasetPart(coords, data_vars, attrs)


def score_table(o) -> Table:
    """Each method's cross-validated (and validation) output errors, and how it was tuned."""
    u = o.mechanism_unit
    cols = [Column("method", align="left"), Column("CV RMS"), Column("CV max")]
    if o.validation:
        cols += [Column("valid. RMS"), Column("valid. max")]
    details = {m: _detail(o, m) for m in o.cv}
    if any(details.values()):
        cols.append(Column("how", align="left", wrap=True))
    t = Table(cols, css="compensation",
              title=f"{o.settings.folds}-fold cross-validation of the calibration data (seed "
                    f"{o.settings.seed}); output errors after compensation:")
    for m, sc in o.cv.items():
        row = [LABELS[m], *describe(sc, u)]
        if o.validation:
            row += list(describe(o.validation[m], u)) if m in o.validation else ["-", "-"]
        t.add(*row, *((details[m],) if any(details.values()) else ()))
    return t


def report_items(o) -> list:
    """The methods' errors side by side (a table), the choice and whether it helps."""
    items = [f"Compensation stage: {LABELS[o.method]} applied ({o.reason})", score_table(o)]
    for m, (mean, se) in o.gains.items():
        ratio = mean / se if se > 0 else float("inf")
        items.append(f"{LABELS[m]}: cross-validated loss {'lower' if mean > 0 else 'higher'} than the "
                     f"plain model's by {abs(ratio):.1f} standard errors")
    items += _verdict(o)
    items += [f"Note: {n}" for n in o.notes]
    return items


def report_lines(o) -> list:
    """:func:`report_items` as lines of text."""
    return text_lines(report_items(o))


def _detail(o, m) -> str:
    if m == "residual_map" and o.smoothing is not None:
        grid = "" if len(o.smoothings) == 1 else f" of {len(o.smoothings)} tried"
        return f"smoothing {o.smoothing:.3g}{grid}, {o.settings.residual_map.space} space"
    if m == "extended" and o.order is not None:
        fit = o.extended
        rng = f" of {o.orders[0]}..{o.orders[-1]}" if len(o.orders) > 1 else ""
        return (f"order {o.order}{rng} ({o.settings.extended.criterion}), "
                f"{len(fit.parameter_names)} parameters, rank {fit.rank}")
    return ""


def _verdict(o) -> list:
    out = []
    if o.method == "none" and o.requested == "auto":
        out.append("Compensation does not help on these data: the plain model is kept (the "
                   "cross-validated errors are those of noise or of errors no method here captures).")
    if o.validation and o.method != "none" and o.method in o.validation:
        a, b = o.validation[o.method], o.validation["none"]
        if a.rms < b.rms and a.max < b.max:
            word = "better than"
        elif a.rms > b.rms and a.max > b.max:
            word = "WORSE than"
        else:
            word = "mixed (better on one of RMS and max, worse on the other) against"
        out.append(f"On the validation data the {LABELS[o.method]} is {word} the plain model "
                   f"(RMS {describe(a, o.mechanism_unit)[0]} vs {describe(b, o.mechanism_unit)[0]}, "
                   f"max {describe(a, o.mechanism_unit)[1]} vs {describe(b, o.mechanism_unit)[1]}).")
    return out
