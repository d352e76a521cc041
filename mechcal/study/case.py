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
import time
import warnings
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._version import __version__
from ..core.identifiability import identifiable_subset
from ..core.observability import candidates_from_targets
from ..core.parameters import resolve_free
from ..errors import DomainError, GrossError, UserError
from ..pipeline.run import prepare, run_stages
from ..pipeline.schema import parse_pipeline
from ..plugins import load_mechanism, registry
from ..simulation import UnmodelledErrors, check_unmodelled, parse_level, simulate, unmodelled_errors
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
    noise = parse_level(spec.noise if spec.noise is not None else default.noise, "length",
                        mech.length_unit, "noise")
    angle = parse_level(spec.angle_noise if spec.angle_noise is not None else default.angle_noise,
                        "angle", mech.angle_unit, "angle_noise")
    levels = [noise if k == "length" else angle for k in mech.output_kinds]
    return levels[0] if len(set(levels)) == 1 else levels      # one level: the streams of the CLI


def _encoder_noise(mech, text):
    kinds = set(mech.input_kinds)
    if len(kinds) != 1:
        if parse_level(text, "length", mech.length_unit, "encoder_noise"):
            raise UserError(f"{mech.name} has inputs of kinds {', '.join(sorted(kinds))}; one noise "
                            f"level cannot serve both", key="simulate.encoder_noise")
        return 0.0
    kind = kinds.pop()
    return parse_level(text, kind, mech.length_unit if kind == "length" else mech.angle_unit,
                       "encoder_noise")


def _unmodelled(mech, spec):
    if spec is None:
        return None
    if spec == "suggested":
        return UnmodelledErrors.suggested(mech.length_unit)
    return unmodelled_errors(spec.model_dump(), mech.length_unit, "unmodelled.")


@dataclass
class _Setup:
    """A case's settings, built and checked: everything before a machine is simulated."""

    names: tuple
    pipe: object
    spec: Simulate
    mech: object
    design_map: dict | None
    sets: dict                  # "simulate", "simulate.selection", "simulate.validation" -> (targets, lines)
    noise: dict                 # the same keys (calibration, selection) -> output noise levels
    common: dict                # encoder noise, machine seed, unmodelled errors


def _setup(task: dict) -> _Setup:
    """The case's models, mechanism, target sets (bounded before they are made) and noise levels."""
    pipe = checked_pipeline(task["pipeline"])
    spec = Simulate.model_validate(task["simulate"])
    override = DesignOverride.model_validate(task["design"]) if task["design"] else None
    pipeline_base, study_base = Path(task["pipeline_base"]), Path(task["study_base"])
    mech, design_map = mechanism_of(pipe.mechanism.model_dump(), pipeline_base, override)
    sets, noise = {}, {}
    for key, sub in (("simulate", spec), ("simulate.selection", spec.selection),
                     ("simulate.validation", spec.validation)):
        if sub is not None:
            sets[key] = target_set(mech, sub, study_base, key)
            if key != "simulate.validation":
                noise[key] = _noise(mech, sub, spec)
    unmodelled = _unmodelled(mech, spec.unmodelled)
    check_unmodelled(mech, unmodelled)
    common = dict(encoder_noise=_encoder_noise(mech, spec.encoder_noise), machine_seed=spec.machine_seed,
                  unmodelled=unmodelled)
    return _Setup(tuple(task["metrics"]), pipe, spec, mech, design_map, sets, noise, common)


def _prepared(task: dict, s: _Setup, data: dict):
    """The case's pipeline prepared (as ``mechcal run`` prepares it) on ``data`` ({"calibration": ...}),
    in memory: no file is written (the data are recorded as ``<memory: ROLE>`` with the SHA-256 of the
    CSV bytes they would be written as)."""
    raw = copy.deepcopy(task["pipeline"])
    raw.pop("output", None)
    raw.pop("data", None)
    mspec = raw["mechanism"]
    pipeline_base = Path(task["pipeline_base"])
    for key in ("symbolic", "design"):
        if mspec.get(key):
            mspec[key] = str(pipeline_base / mspec[key])
    if s.design_map is not None:
        mspec.pop("design", None)
    return prepare(raw, quiet=True, data=data, design=s.design_map)


#: The most poses of a data set that :func:`check_task` takes (the checks are of the settings).
CHECK_POSES = 500


def check_task(task: dict) -> None:
    """Everything a case checks before it simulates, on the nominal machine (raises as the case would).

    The same models and functions as :func:`evaluate`: the pipeline, ``simulate:``
    and ``design:`` blocks, the mechanism with its design, the target sets and
    noise levels, then the pipeline prepared (every stage's ``check``) on
    data that the nominal machine gives at (at most :data:`CHECK_POSES` of) the
    targets.  Errors that depend on the simulated data (poses outside the
    domain, gross errors) are the case's to record, not the settings'.
    """
    s = _setup(task)
    if "fit" not in M.needs_of(s.names):
        return
    data = {}
    for name, key in (("calibration", "simulate"), ("selection", "simulate.selection")):
        if key in s.sets:
            targets, _ = s.sets[key]
            keep = np.unique(np.linspace(0, len(targets) - 1, min(len(targets), CHECK_POSES)).astype(int))
            try:
                data[name] = candidates_from_targets(s.mech, targets[keep], source=f"<{key} targets>")
            except UserError:
                return      # targets the nominal machine cannot reach: the cases say so, each its own
    try:
        _prepared(task, s, data)
    except (DomainError, GrossError):
        pass
    except UserError as exc:           # about the simulated data: named as the study's
        if exc.where and exc.where.startswith("<memory: "):
            name = exc.where[len("<memory: "):].split(">")[0]
            raise exc._copy(where=f"the {name} data the study simulates") from None
        raise


def evaluate(task: dict) -> dict:
    """The case's ``metrics``, ``vectors`` and ``verdict`` (raises where the case cannot run)."""
    s = _setup(task)
    mech, names, spec = s.mech, s.names, s.spec
    cal_targets, cal_lines = s.sets["simulate"]
    val_targets = s.sets.get("simulate.validation", (None, None))[0]
    needs = M.needs_of(names)
    sigma = s.pipe.weights.sigma if s.pipe.weights is not None and s.pipe.weights.sigma else None
    out = {"metrics": {}, "vectors": {}, "verdict": "no fit"}
    if "design" in needs:
        free_names = _free_at_design(mech, cal_targets, s.pipe, sigma)
        out["metrics"].update(M.design_metrics(mech, names, cal_targets, val_targets, free_names, sigma))
    if not needs & {"machine", "fit"}:
        return out
    truth = None
    if val_targets is not None:
        truth = simulate(mech, val_targets, noise=0.0, seed=spec.validation.seed,
                         **{**s.common, "encoder_noise": 0.0})
        out["metrics"].update(M.machine_metrics(mech, names, truth))
    if "fit" not in needs:
        return out
    cal = simulate(mech, cal_targets, noise=s.noise["simulate"], seed=spec.seed, line=cal_lines, **s.common)
    data = {"calibration": cal.data}
    if spec.selection is not None:
        sel_targets, sel_lines = s.sets["simulate.selection"]
        data["selection"] = simulate(mech, sel_targets, noise=s.noise["simulate.selection"],
                                     seed=spec.selection.seed, line=sel_lines, **s.common).data
    result, _ = run_stages(_prepared(task, s, data))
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
