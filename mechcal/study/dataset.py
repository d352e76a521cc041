"""The study's dataset: a dimension per axis, a variable per metric, written whole (``study.nc``)."""

from __future__ import annotations

import json

import numpy as np
import xarray as xr

from .._version import __version__
from ..io.atomic import atomic_write
from .metrics import METRICS, TIMING


def _coordinate(values) -> np.ndarray:
    """Axis labels as a coordinate: numbers stay numbers; anything else is text (JSON for lists)."""
    vals = list(values)
    if all(isinstance(v, bool) for v in vals):
        return np.array([str(v).lower() for v in vals], dtype=object)
    if all(isinstance(v, int) and not isinstance(v, bool) for v in vals):
        return np.array(vals, dtype=np.int64)
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
        return np.array(vals, dtype=float)
    return np.array([v if isinstance(v, str) else json.dumps(v, sort_keys=True) for v in vals], dtype=object)


def study_dataset(plan, records: list) -> xr.Dataset:
    """The dataset of ``plan`` from the case records (in case order, the first axis slowest).

    Variables: one per metric (``(axes...)``, or ``(axes..., parameter)`` for a
    per-parameter metric), ``verdict`` and ``error`` (text; ``error`` is empty
    where the case ran) and ``run_time`` (s) always, ``case_key`` (the name
    of the case's record in the work folder).  NaN where a case raised.
    """
    dims = tuple(a.name for a in plan.axes)
    shape = plan.shape
    coords = {}
    for axis in plan.axes:
        label = axis.labels if axis.labels is not None else axis.columns[0]
        coords[axis.name] = xr.Variable(axis.name, _coordinate(label),
                                        {"key": ",".join(axis.keys)} if axis.labels is None else
                                        {"description": f"zipped axis over {', '.join(axis.keys)}"})
        if axis.labels is not None:
            for key, col in zip(axis.keys, axis.columns):
                name = key if key not in coords else f"{axis.name}.{key}"
                coords[name] = xr.Variable(axis.name, _coordinate(col), {"key": key})
    data = {}
    per_param = [m for m in plan.metrics if METRICS[m].per_parameter]
    # The parameters of every case, in the mechanism's order (the union, where cases differ).
    params = list(dict.fromkeys(p for r in records if r["vectors"] for p in r.get("parameters", ())))
    if per_param:
        coords["parameter"] = xr.Variable("parameter", np.array(params, dtype=object))
    for name in plan.metrics:
        m = METRICS[name]
        if name in ("verdict", "run_time"):
            continue
        attrs = {"units": m.unit, "description": m.description, "needs": m.needs}
        if m.per_parameter:
            arr = np.full((len(records), len(params)), np.nan)
            for i, r in enumerate(records):
                if name in r["vectors"]:
                    arr[i, [params.index(p) for p in r["parameters"]]] = r["vectors"][name]
            arr = arr.reshape(shape + (len(params),))
            data[name] = xr.Variable(dims + ("parameter",), arr, attrs)
        else:
            arr = np.array([r["metrics"].get(name, np.nan) for r in records], float).reshape(shape)
            data[name] = xr.Variable(dims, arr, attrs)
    text = {"verdict": METRICS["verdict"].description,
            "error": "why the case raised (empty where it ran)",
            "case_key": "the case's record in the work folder (<output>.work/<case_key>.json)"}
    for name, description in text.items():
        arr = np.array([r[name] if name != "case_key" else r["key"] for r in records], dtype=object)
        data[name] = xr.Variable(dims, arr.reshape(shape), {"description": description})
    data["run_time"] = xr.Variable(dims, np.array([r["run_time"] for r in records], float).reshape(shape),
                                   {"units": "s", "description": METRICS["run_time"].description})
    n_err = sum(1 for r in records if r["error"])
    attrs = {
        "mechcal_version": __version__,
        "description": plan.description,
        "study_source": plan.source,
        "study_sha256": plan.sha256,
        "pipeline_source": plan.pipeline_source,
        "pipeline_sha256": plan.pipeline_sha256,
        "n_cases": plan.n_cases,
        "n_errors": n_err,
        "metrics": ",".join(plan.metrics),
        "axes": json.dumps({a.name: list(a.keys) for a in plan.axes}),
        "timing_variables": ",".join(TIMING),
    }
    return xr.Dataset(data, coords, attrs)


def without_timing(ds: xr.Dataset) -> xr.Dataset:
    """``ds`` less its timing variables: what two runs of one study agree on exactly."""
    return ds.drop_vars([v for v in TIMING if v in ds.variables])


def write_dataset(ds: xr.Dataset, path) -> None:
    """Write ``ds`` as netCDF-4 (h5netcdf) to ``path``, replacing it whole or not at all."""
    atomic_write(path, bytes(ds.to_netcdf(engine="h5netcdf")))
