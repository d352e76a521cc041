"""What rebuilds the calibrated model from results.nc: the format version, the design, the poses.

Part of the calibration's dataset part (docs/results.md, "What rebuilds the
model"); :func:`mechcal.load_results` reads it back.  The design is the one the
fit started from (nominal values with their units, the mechanism's options, the
other sections such as ``pin_plate`` and ``manufacturing_errors``), as JSON;
the calibrated model is that design with the identified values.  The
calibration poses (inputs and outputs, the mechanism's units) are the region the
model was calibrated on.
"""

from __future__ import annotations

import json
import math
from pathlib import PurePath

import numpy as np

from ...core import units as _units
from ...core.commanding import Region, positional_columns

#: The version of the layout of results.nc that :func:`mechcal.load_results` reads; raised when a
#: change would make older readers rebuild a different model.
RESULTS_FORMAT = 1


def plain(value):
    """``value`` as JSON-ready data: mappings, lists, str, finite float, int, bool, None."""
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else repr(float(value))
    if isinstance(value, PurePath):
        return str(value)
    if value is None or isinstance(value, str):
        return value
    if hasattr(value, "model_dump"):
        return plain(value.model_dump())
    return str(value)


def design_record(design) -> dict:
    """The design as a JSON-ready mapping: ``nominal``, ``units``, ``options``, ``extras``, ``source``,
    and ``input_ranges`` (the travel limits, in ``input_range_units`` where given, else ``units``)."""
    record = {"nominal": {k: float(v) for k, v in design.nominal.items()}, "units": plain(dict(design.units)),
              "options": plain(dict(design.options)), "extras": plain(dict(design.extras)),
              "source": str(design.source)}
    ranges = design.input_ranges
    if ranges:
        record["input_ranges"] = {str(k): [float(lo), float(hi)] for k, (lo, hi) in ranges.items()}
        if design.input_range_units:
            record["input_range_units"] = plain(dict(design.input_range_units))
    return record


def rebuild_part(result):
    """``(coords, data_vars, attrs)`` that rebuild the model of ``result`` and its calibrated region."""
    coords, data_vars = {}, {}
    attrs = {"mechcal_results_format": RESULTS_FORMAT}
    if result.design is not None:
        record = design_record(result.design)
        attrs["design"] = json.dumps(record)
        attrs["mechanism_options"] = json.dumps(record["options"])
    poses = result.extra.get("calibration_poses")
    if poses is None:
        return coords, data_vars, attrs
    V = np.array(poses["V"], float)
    est = result.outputs
    if est is not None:           # self-calibration: the unmeasured outputs as estimated (data units)
        to_mech = np.array([_units.factor(a, b) for a, b in zip(est.units, poses["output_units"])])
        V = np.where(np.isnan(V), est.value * to_mech, V)
    coords["input"] = ("input", list(poses["inputs"]))
    coords["coordinate"] = ("coordinate", list(poses["outputs"]))
    data_vars["calibration_inputs"] = (("pose", "input"), np.asarray(poses["S"], float), {
        "long_name": "inputs of the calibration poses", "units": "the mechanism's: see input_unit"})
    data_vars["calibration_outputs"] = (("pose", "coordinate"), V, {
        "long_name": "outputs of the calibration poses (measured; estimated where unmeasured)",
        "units": "the mechanism's: see coordinate_unit"})
    data_vars["input_unit"] = (("input",), np.array(poses["input_units"], dtype=str))
    data_vars["coordinate_unit"] = (("coordinate",), np.array(poses["output_units"], dtype=str))
    _region_part(poses, V, coords, data_vars, attrs)
    return coords, data_vars, attrs


def _region_part(poses, V, coords, data_vars, attrs):
    """The calibrated region (mechanism units): computed once here, read by every ``mechcal command``."""
    names = list(poses["outputs"])
    kinds = [_units.kind_of(u) for u in poses["output_units"]]
    cols = positional_columns(names, kinds, poses.get("derived", ()))
    try:
        region = Region.of(V, cols)
    except ValueError:              # no pose with finite outputs: no region
        return
    coords["region_coordinate"] = ("region_coordinate", [names[j] for j in region.columns])
    data_vars["region_lower"] = (("region_coordinate",), region.lower)
    data_vars["region_upper"] = (("region_coordinate",), region.upper)
    if region.facets is not None:
        coords["region_facet"] = ("region_facet", np.arange(len(region.facets)))
        coords["region_term"] = ("region_term", [names[j] for j in region.columns] + ["offset"])
        data_vars["region_facets"] = (("region_facet", "region_term"), region.facets, {
            "long_name": "facets n.x + offset <= 0 of the convex hull, unit outward normals n"})
    attrs.update(region_method=region.method, region_note=region.why, region_margin=region.margin)
