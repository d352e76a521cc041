"""The results dataset of a :class:`~mechcal.core.result.Result`: every stage's part, merged.

docs/results.md documents the names (a public contract).  The calibration's
part comes first; each stage that ran adds its own (its ``dataset_part``).
Importing this module provides ``Result.dataset`` (the engine imports no I/O).
"""

from __future__ import annotations

from .core import result as _result
from .plugins import registry
from .stages.calibration import CalibrationStage


def dataset_of(result):
    """Build the :class:`xarray.Dataset` of ``result``."""
    import xarray as xr

    parts = [CalibrationStage.dataset_part(None, result)]
    stages = registry().by_kind["stage"]
    for name, outcome in result.stages.items():
        parts.append(stages[name].cls.dataset_part(outcome, result))
    coords, data_vars, attrs = {}, {}, {}
    for part in parts:
        coords.update(part.coords)
        data_vars.update(part.data_vars)
        attrs.update(part.attrs)
    ds = xr.Dataset({k: xr.Variable(*v) for k, v in data_vars.items()}, coords=coords, attrs=attrs)
    for name in ("d", "d_nominal", "std_error"):
        ds[name].attrs["units"] = "per parameter: see variable 'unit'"
    return ds


_result.provide_dataset(dataset_of)
