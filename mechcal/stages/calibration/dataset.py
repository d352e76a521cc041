"""The calibration's part of results.nc (docs/results.md: a public contract)."""

from __future__ import annotations

import json

import numpy as np

from ..base import DatasetPart
from .rebuild import rebuild_part


def residual_unit(result) -> str:
    """The unit of the residual channels: one unit, or ``mixed: ...`` per channel."""
    units = [result.length_unit if k == "length" else result.angle_unit for k in result.constraint_kinds]
    return units[0] if len(set(units)) == 1 else "mixed: " + ", ".join(units)


def _start_attrs(r) -> dict:
    """``d_start``'s attributes: how the start was chosen and its cost."""
    st = r.start
    if st is None:
        return {"long_name": "start values", "initial": "given"}
    out = {"long_name": "start values actually used", "initial": st.initial,
           "cost": float(st.cost), "design_cost": float(st.design_cost),
           "cost_note": "whitened sum of squares (inf: poses outside the model's domain there)"}
    if st.note:
        out["note"] = st.note
    if st.estimated:
        out["estimated"] = ", ".join(st.estimated)
    return out


def dataset_part(result) -> DatasetPart:
    """Coordinates, variables and attributes of the calibration."""
    r = result
    names = list(r.parameter_names)
    free_names = [n for n, f in zip(names, r.free) if f]
    n_it = len(r.history)
    pf = len(free_names)
    lu, au = r.length_unit, r.angle_unit
    res_unit = residual_unit(r)
    coords = {
        "parameter": ("parameter", names),
        "parameter_b": ("parameter_b", names),
        "iteration": ("iteration", np.arange(n_it)),
        "pose": ("pose", np.asarray(r.pose)),
        "output": ("output", list(r.constraint_names)),
        "component": ("component", np.arange(pf)),
        "free_parameter": ("free_parameter", free_names),
    }
    units = list(r.parameter_units)
    data_vars = {
        "d_nominal": (("parameter",), r.d_nominal, {"long_name": "design values"}),
        "d_start": (("parameter",), r.d_start, _start_attrs(r)),
        "d": (("parameter",), r.d, {"long_name": "identified values"}),
        "d_history": (("iteration", "parameter"), r.d_history,
                      {"long_name": "parameters at each iteration (0 = d_start)"}),
        "damping": (("iteration",), np.array([it.damping for it in r.history], float),
                    {"long_name": "damping of the step that led to the iteration: Levenberg-Marquardt's "
                                  "lambda, or the dogleg's trust radius (scaled coordinates); 0 = an "
                                  "undamped Gauss-Newton step"}),
        "std_error": (("parameter",), r.std_error,
                      {"long_name": "standard error (NaN: not identifiable, see std_error_note; 0: fixed)"}),
        "std_error_note": (("parameter",), np.array(r.std_error_note, dtype=str)),
        "unit": (("parameter",), np.array(units, dtype=str)),
        "calibrated": (("parameter",), r.free.astype(np.int8),
                       {"long_name": "1 if free (calibrated), 0 if fixed"}),
        "correlation": (("parameter", "parameter_b"), r.correlation),
        "covariance": (("parameter", "parameter_b"), r.covariance,
                       {"units": "product of the two parameters' units"}),
        "singular_values": (("iteration", "component"), r.singular_values,
                            {"long_name": "singular values of J^T J with unit-norm columns (descending)",
                             "scaling": "columns of J normalised to unit length"}),
        "singular_values_raw": (("iteration", "component"), r.singular_values_raw,
                                {"long_name": "singular values of J^T J in the parameters' own units"}),
        "singular_vectors": (("iteration", "free_parameter", "component"),
                             np.array([it.svd.V for it in r.history]),
                             {"long_name": "V_i: right singular vectors (columns) in scaled coordinates"}),
        "residual": (("pose", "output"), r.residual,
                     {"long_name": "final residual, measured minus computed", "units": res_unit}),
        "residual_rms": (("iteration",), r.residual_rms, {"units": res_unit}),
        "residual_max": (("iteration",), r.residual_max, {"units": res_unit}),
    }
    poses = r.extra.get("calibration_poses") or {}
    files = poses.get("source_file")
    if files is None:
        files = np.full(len(r.pose), r.provenance.get("data_source", ""), dtype=object)
    data_vars["source_file"] = (("pose",), np.asarray(files).astype(str), {
        "long_name": "the file of each pose: a pose is identified by its file and its label (pose)"})
    verdict = r.verdict
    if verdict is not None:
        data_vars["outlier"] = (("pose",), np.asarray(verdict.outliers, bool), {
            "long_name": "outlying pose: largest whitened residual above outlier_threshold times "
                         "the robust scale"})
    if r.weights is not None:
        data_vars["weight"] = (("pose",), np.asarray(r.weights, float), {
            "long_name": "weight of the pose in the last iteration (1: least squares; a robust loss's "
                         "IRLS weight otherwise)"})
    if r.outputs is not None:
        coords["coordinate"] = ("coordinate", list(r.outputs.names))
        units = set(r.outputs.units)
        out_units = units.pop() if len(units) == 1 else "mixed: " + ", ".join(
            f"{n} {u}" for n, u in zip(r.outputs.names, r.outputs.units))
        data_vars["v_estimated"] = (("pose", "coordinate"), r.outputs.value, {
            "long_name": "estimated unmeasured outputs (NaN where measured)", "units": out_units})
        data_vars["v_std_error"] = (("pose", "coordinate"), r.outputs.std_error, {
            "long_name": "standard error of v_estimated (the pose's own and the parameters', in the "
                         "gauge of the solution)", "units": out_units})
    if r.invariants is not None:
        inv = r.invariants
        coords["invariant"] = ("invariant", list(inv.names))
        data_vars["invariant_value"] = (("invariant",), inv.values,
                                        {"long_name": "gauge-invariant quantity at the solution"})
        data_vars["invariant_std_error"] = (("invariant",), inv.std_error,
                                            {"long_name": "standard error (NaN: see invariant_note)"})
        data_vars["invariant_note"] = (("invariant",), np.array(inv.notes, dtype=str))
        data_vars["invariant_unit"] = (("invariant",), np.array(inv.units, dtype=str))
    if r.validation is not None:
        v = r.validation
        coords["validation_pose"] = ("validation_pose", np.asarray(v.pose))
        data_vars["validation_residual"] = (("validation_pose", "output"), v.residual,
                                            {"long_name": "validation residual after calibration",
                                             "units": res_unit})
        data_vars["validation_residual_nominal"] = (("validation_pose", "output"), v.residual_nominal,
                                                    {"long_name": "validation residual at the design values",
                                                     "units": res_unit})
        vfiles = v.source_file if v.source_file is not None else np.full(len(v.pose), v.source, dtype=object)
        data_vars["validation_source_file"] = (("validation_pose",), np.asarray(vfiles).astype(str), {
            "long_name": "the file of each validation pose (with validation_pose, what identifies it)"})
    if r.selection is not None:
        sel = r.selection
        coords["cv_candidate"] = ("cv_candidate", np.arange(sel.n_free.size))
        data_vars["cv_n_free"] = (("cv_candidate",), sel.n_free.astype(np.int64),
                                  {"long_name": "number of free parameters of the candidate (a prefix of "
                                                "cv_order)"})
        data_vars["cv_error"] = (("cv_candidate",), sel.error, {
            "long_name": "mean whitened squared residual of the held-out poses", "units": "1 (whitened)"})
        data_vars["cv_error_se"] = (("cv_candidate",), sel.error_se,
                                    {"long_name": "its standard error over the held-out poses"})
    attrs = {
        "mechanism": r.mechanism,
        "mechcal_version": r.provenance.get("mechcal_version", ""),
        "calibrability_own_units": r.calibrability["own_units"],
        "calibrability_si": r.calibrability["si"],
        "calibrability_scaled": r.calibrability["scaled"],
        "calibrability_note": ("cond(J^T J) at the solution: own_units = the parameters' units ("
                               + ", ".join(sorted(set(units))) + "); si = m and rad; "
                               "scaled = unit-norm columns"),
        "rank": r.rank,
        "n_free": int(r.free.sum()),
        "null_space": "; ".join(nd.text for nd in r.null_space),
        "status": int(r.status),
        "stop_reason": r.message,
        "n_iterations": r.n_iterations,
        "sigma_hat": r.sigma_hat,
        "dof": r.dof,
        "length_unit": lu,
        "angle_unit": au,
        "parameter_units": json.dumps(dict(zip(names, units))),
        "rank_rule": r.history[-1].svd.rank_text,
        "initial": r.start.initial if r.start is not None else "given",
    }
    if verdict is not None:
        attrs.update(verdict=verdict.code, verdict_reasons="; ".join(verdict.reasons),
                     verdict_causes="; ".join(verdict.causes), residual_scale=verdict.scale,
                     residual_scale_note=("robust scale (MAD) of the whitened residuals, in multiples "
                                          "of the stated sigma" if verdict.weighted else
                                          f"robust scale (MAD) of the residuals, {lu} (no sigma given)"),
                     outlier_threshold=verdict.threshold)
    acc = r.accuracy
    if acc is not None:
        attrs.update(predicted_positioning_rms=acc.calibrated,
                     nominal_predicted_positioning_rms=acc.nominal,
                     predicted_positioning_unit=acc.unit, predicted_positioning_note=acc.note)
    loss = r.loss
    if loss is not None:
        attrs["loss"] = loss.name
        if not loss.linear:
            attrs["loss_scale"] = loss.c
            attrs["covariance_note"] = ("s^2 (J^T W J)^-1 with the weights W of the last iteration "
                                        "held fixed (IRLS); s^2 from the weighted residuals")
    if r.identifiability is not None:
        ident = r.identifiability
        attrs["identifiable_rank"] = int(ident.rank)
        attrs["identifiability_fixed"] = "; ".join(
            f"{f.name}: {f.acts_as} (null direction {f.null_direction})" for f in ident.details)
    if r.selection is not None:
        attrs.update(selected_n_free=int(r.selection.selected), cv_order=", ".join(r.selection.order),
                     cv_folds=int(r.selection.folds), cv_seed=int(r.selection.seed))
    if r.frames_only is not None:
        attrs.update(validation_whitened_rms=r.frames_only.calibrated,
                     frames_only_validation_whitened_rms=r.frames_only.frames_only)
    for k, v in r.provenance.items():
        if k != "mechcal_version":
            attrs[k] = str(v)
    more = rebuild_part(r)
    for part, extra in zip((coords, data_vars, attrs), more):
        part.update(extra)
    return DatasetPart(coords, data_vars, attrs)
