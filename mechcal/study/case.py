"""One case of a study: build its mechanism, simulate its machine and data, calibrate, measure.

:func:`run_case` is what a worker runs (in this process or on a Dask
worker): it takes a task (plain data: the case's pipeline, ``simulate:`` and
``design:`` mappings, the metrics, the folders relative paths start from)
and returns the case's record as JSON text.  It never raises for the case's
own sake: a case that raises is recorded with its error and the rest of the
study goes on.

The calibration goes through the same code path as ``mechcal run``
(:func:`mechcal.pipeline.run.prepare` and :func:`~mechcal.pipeline.run.run_stages`):
the simulated data (and a changed design) are written to a temporary folder
of the worker, the pipeline points at them, and nothing else is written.
"""

from __future__ import annotations

import copy
import json
import tempfile
import time
import warnings
from collections import OrderedDict
from pathlib import Path

import numpy as np
import yaml

from .._version import __version__
from ..core.identifiability import identifiable_subset
from ..core.observability import candidates_from_targets
from ..core.parameters import resolve_free
from ..errors import UserError
from ..io.measurements import measurements_csv
from ..pipeline.run import prepare, run_stages
from ..pipeline.schema import parse_pipeline
from ..plugins import load_mechanism, registry
from ..simulation import UnmodelledErrors, parse_quantity, simulate
from . import metrics as M
from .records import seal
from .schema import DesignOverride, Simulate
from .targets import target_set

#: Where the simulated data of a case stand in the pipeline before they exist.
PLACEHOLDER = "<simulated by the study>"
#: Longest error text recorded.
MAX_ERROR = 500
_MECHANISMS: OrderedDict = OrderedDict()       # per process: the same mechanism is built once


def run_case(task: dict) -> str:
    """Run one case; its record as JSON text.

    The record: ``key``, ``mechcal_version``, ``metrics`` (name: number),
    ``vectors`` (name: one number per parameter of ``parameters``),
    ``verdict``, ``error`` (empty where the case ran) and ``run_time`` (s).
    """
    t0 = time.perf_counter()
    record = {"key": task["key"], "mechcal_version": __version__}
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")        # the verdict and the metrics say it
            record.update(evaluate(task), error="")
    except (KeyboardInterrupt, SystemExit):
        raise
    except Exception as exc:                       # recorded; the rest of the study goes on
        record.update(metrics={}, vectors={}, verdict="error", error=describe(exc))
    record["run_time"] = time.perf_counter() - t0
    return seal(record)


def describe(exc: BaseException) -> str:
    """One bounded line: a UserError's message, else the exception's type and message."""
    text = str(exc) if isinstance(exc, UserError) else f"{type(exc).__name__}: {exc}"
    text = " ".join(text.split())
    return text if len(text) <= MAX_ERROR else text[:MAX_ERROR - 3] + "..."


def checked_pipeline(raw: dict, where: str = "<study case>"):
    """The case's pipeline model (its data stand in as a placeholder)."""
    raw = {**raw, "data": {"calibration": PLACEHOLDER}}
    return parse_pipeline(raw, where, tuple(registry().stages()))


def design_mapping(design) -> dict:
    """A :class:`~mechcal.core.design.Design` as the mapping of a design file."""
    out = {"units": dict(design.units), "nominal": dict(design.nominal), **dict(design.options),
           **dict(design.extras)}
    return json.loads(json.dumps(out))            # plain lists and numbers, for YAML


def mechanism_of(spec: dict, pipeline_base: Path, override: DesignOverride | None):
    """``(mechanism, design mapping or None)`` of the pipeline's ``mechanism:`` with the override.

    The mapping is the changed design, to be written for the pipeline; None
    without an override (the pipeline's own design is used).
    """
    cache_key = json.dumps([spec, str(pipeline_base), override and override.model_dump()],
                           sort_keys=True, default=str)
    if cache_key in _MECHANISMS:
        _MECHANISMS.move_to_end(cache_key)
        return _MECHANISMS[cache_key]
    symbolic = spec.get("symbolic") and pipeline_base / spec["symbolic"]
    design = spec.get("design") and pipeline_base / spec["design"]
    options = dict(spec.get("options") or {})
    mech = load_mechanism(spec.get("name"), design, symbolic=symbolic, **options)
    mapping = None
    if override is not None:
        mapping = design_mapping(mech.design)
        unknown = [n for n in override.nominal if n not in mech.parameter_names]
        if unknown:
            raise UserError(f"unknown parameter {unknown[0]!r}; {mech.name} has "
                            f"{', '.join(mech.parameter_names)}", key="design.nominal")
        mapping["nominal"].update(override.nominal)
        for section in ("pin_plate", "manufacturing_errors"):
            if getattr(override, section) is not None:
                mapping[section] = getattr(override, section)
        mech = load_mechanism(spec.get("name"), mapping, symbolic=symbolic, **options)
    _MECHANISMS[cache_key] = (mech, mapping)
    if len(_MECHANISMS) > 16:
        _MECHANISMS.popitem(last=False)
    return mech, mapping


def _noise(mech, spec, default):
    """Output noise per channel (mechanism units): lengths ``noise``, angles ``angle_noise``."""
    noise = parse_quantity(spec.noise if spec.noise is not None else default.noise, "length",
                           mech.length_unit, "noise")
    angle = parse_quantity(spec.angle_noise if spec.angle_noise is not None else default.angle_noise,
                           "angle", mech.angle_unit, "angle_noise")
    levels = [noise if k == "length" else angle for k in mech.output_kinds]
    return levels[0] if len(set(levels)) == 1 else levels      # one level: the streams of the CLI


def _encoder_noise(mech, text):
    kinds = set(mech.input_kinds)
    if len(kinds) != 1:
        if parse_quantity(text, "length", mech.length_unit, "encoder_noise"):
            raise UserError(f"{mech.name} has inputs of kinds {', '.join(sorted(kinds))}; one noise "
                            f"level cannot serve both", key="simulate.encoder_noise")
        return 0.0
    kind = kinds.pop()
    return parse_quantity(text, kind, mech.length_unit if kind == "length" else mech.angle_unit,
                          "encoder_noise")


def _unmodelled(mech, spec):
    if spec is None:
        return None
    if spec == "suggested":
        return UnmodelledErrors.suggested(mech.length_unit)
    return UnmodelledErrors(**{k: parse_quantity(v, "length", mech.length_unit, f"unmodelled.{k}")
                               for k, v in spec.model_dump().items()})


def evaluate(task: dict) -> dict:
    """The case's ``metrics``, ``vectors`` and ``verdict`` (raises where the case cannot run)."""
    names = tuple(task["metrics"])
    pipe = checked_pipeline(task["pipeline"])
    sim_spec = Simulate.model_validate(task["simulate"])
    override = DesignOverride.model_validate(task["design"]) if task["design"] else None
    pipeline_base, study_base = Path(task["pipeline_base"]), Path(task["study_base"])
    mech, design_map = mechanism_of(pipe.mechanism.model_dump(), pipeline_base, override)
    cal_targets, cal_lines = target_set(mech, sim_spec, study_base, "simulate")
    val_targets = None
    if sim_spec.validation is not None:
        val_targets, _ = target_set(mech, sim_spec.validation, study_base, "simulate.validation")
    needs = M.needs_of(names)
    sigma = pipe.weights.sigma if pipe.weights is not None and pipe.weights.sigma else None
    out = {"metrics": {}, "vectors": {}, "verdict": "no fit"}
    if "design" in needs:
        free_names = _free_at_design(mech, cal_targets, pipe, sigma)
        out["metrics"].update(M.design_metrics(mech, names, cal_targets, val_targets, free_names, sigma))
    if not needs & {"machine", "fit"}:
        return out
    unmodelled = _unmodelled(mech, sim_spec.unmodelled)
    common = dict(encoder_noise=_encoder_noise(mech, sim_spec.encoder_noise),
                  machine_seed=sim_spec.machine_seed, unmodelled=unmodelled)
    truth = None
    if val_targets is not None:
        truth = simulate(mech, val_targets, noise=0.0, seed=sim_spec.validation.seed,
                         **{**common, "encoder_noise": 0.0})
        out["metrics"].update(M.machine_metrics(mech, names, truth))
    if "fit" not in needs:
        return out
    cal = simulate(mech, cal_targets, noise=_noise(mech, sim_spec, sim_spec), seed=sim_spec.seed,
                   line=cal_lines, **common)
    with tempfile.TemporaryDirectory(prefix="mechcal-case-") as tmp:
        tmp = Path(tmp)
        raw = copy.deepcopy(task["pipeline"])
        raw.pop("output", None)
        mspec = raw["mechanism"]
        for key in ("symbolic", "design"):
            if mspec.get(key):
                mspec[key] = str(pipeline_base / mspec[key])
        if design_map is not None:
            (tmp / "design.yaml").write_text(yaml.safe_dump(design_map, sort_keys=False))
            mspec["design"] = str(tmp / "design.yaml")
        (tmp / "calibration.csv").write_bytes(measurements_csv(mech, cal.data, "simulated by mechcal study"))
        raw["data"] = {"calibration": str(tmp / "calibration.csv")}
        if sim_spec.selection is not None:
            sel_targets, sel_lines = target_set(mech, sim_spec.selection, study_base, "simulate.selection")
            sel = simulate(mech, sel_targets, noise=_noise(mech, sim_spec.selection, sim_spec),
                           seed=sim_spec.selection.seed, line=sel_lines, **common)
            (tmp / "selection.csv").write_bytes(measurements_csv(mech, sel.data))
            raw["data"]["selection"] = str(tmp / "selection.csv")
        prep = prepare(raw, quiet=True)
        result, _ = run_stages(prep)
    scalars, vectors = M.fit_metrics(mech, names, result, cal.d_true, truth)
    out["metrics"].update(scalars)
    out["vectors"] = vectors
    out["parameters"] = list(result.parameter_names)
    out["verdict"] = result.verdict.code
    return out


def _free_at_design(mech, targets, pipe, sigma):
    """The free parameters' names as the fit will take them (``identifiable``: chosen at the design)."""
    free, fixed = pipe.parameters.free, list(pipe.parameters.fixed)
    if free == "identifiable":
        cand = candidates_from_targets(mech, targets, source="calibration targets")
        kept = identifiable_subset(mech, cand, fixed=fixed, rcond=pipe.solver.rcond, sigma=sigma).kept
        mask = np.asarray(kept, bool)
    else:
        mask = resolve_free(mech, None if free == "all" else list(free), fixed)
    return [n for n, f in zip(mech.parameter_names, mask) if f]
