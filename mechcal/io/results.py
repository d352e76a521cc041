"""The result dataset (a public contract: see docs/results.md) and its files."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np

from .atomic import atomic_write


def to_dataset(result):
    """Build the :class:`xarray.Dataset` of a :class:`~mechcal.core.result.Result`."""
    import xarray as xr

    r = result
    names = list(r.parameter_names)
    free_names = [n for n, f in zip(names, r.free) if f]
    n_it = len(r.history)
    pf = len(free_names)
    lu, au = r.length_unit, r.angle_unit
    res_units = [lu if k == "length" else au for k in r.constraint_kinds]
    res_unit = res_units[0] if len(set(res_units)) == 1 else "mixed: " + ", ".join(res_units)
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
        "d_nominal": (("parameter",), r.d_nominal, {"long_name": "design (start) values"}),
        "d": (("parameter",), r.d, {"long_name": "identified values"}),
        "d_history": (("iteration", "parameter"), r.d_history,
                      {"long_name": "parameters at each iteration (0 = nominal)"}),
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
    if r.validation is not None:
        v = r.validation
        coords["validation_pose"] = ("validation_pose", np.asarray(v.pose))
        data_vars["validation_residual"] = (("validation_pose", "output"), v.residual,
                                            {"long_name": "validation residual after calibration",
                                             "units": res_unit})
        data_vars["validation_residual_nominal"] = (("validation_pose", "output"), v.residual_nominal,
                                                    {"long_name": "validation residual at the design values",
                                                     "units": res_unit})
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
    }
    if r.identifiability is not None:
        ident = r.identifiability
        attrs["identifiable_rank"] = int(ident.rank)
        attrs["identifiability_fixed"] = "; ".join(
            f"{f.name}: {f.acts_as} (null direction {f.null_direction})" for f in ident.details)
    for k, v in r.provenance.items():
        if k != "mechcal_version":
            attrs[k] = str(v)
    if r.subspace is not None:
        _add_subspace(r, coords, data_vars, attrs, res_unit)
    ds = xr.Dataset({k: xr.Variable(*v) for k, v in data_vars.items()},
                    coords={k: v for k, v in coords.items()}, attrs=attrs)
    for name in ("d", "d_nominal", "std_error"):
        ds[name].attrs["units"] = "per parameter: see variable 'unit'"
    return ds


def _add_subspace(r, coords, data_vars, attrs, unit):
    """The subspace stage's variables (docs/results.md, 'Subspace stage')."""
    o = r.subspace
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


def parameters_csv(result) -> bytes:
    """``parameters.csv``: name, nominal, identified, change, standard error, unit, note."""
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow(["name", "nominal", "identified", "change", "std_error", "unit", "note"])
    for name, nom, val, ch, se, unit, note in result.parameter_table():
        w.writerow([name, repr(float(nom)), repr(float(val)), repr(float(ch)),
                    "" if not np.isfinite(se) else repr(float(se)), unit, note])
    return out.getvalue().encode()


def write_results(result, directory) -> list[Path]:
    """Write ``results.nc`` and ``parameters.csv`` into ``directory``.

    Both files are produced in memory first and then each written to a
    temporary file and renamed, so a failure leaves no half-written file.
    """
    directory = Path(directory)
    nc_bytes = bytes(result.dataset.to_netcdf(engine="h5netcdf"))
    csv_bytes = parameters_csv(result)
    files = [directory / "results.nc", directory / "parameters.csv"]
    for path, blob in zip(files, (nc_bytes, csv_bytes)):
        atomic_write(path, blob)
    return files
