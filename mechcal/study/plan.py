"""A study file read and checked: its base pipeline, its axes, its metrics, the task of every case.

Everything that can be checked before a case runs is checked here, with the
file, the key and the line: the study's keys, the base pipeline (its data
block is the study's to make), every value of every axis applied alone to
the base, the metrics and what they need, the files the cases read, the
number of cases.
"""

from __future__ import annotations

import difflib
import hashlib
import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from .._version import __version__
from ..errors import UserError
from ..io import yamlfile
from ..io.models import validate
from ..io.userfiles import read_bytes
from ..pipeline.schema import pipeline_model
from ..plugins import registry
from .case import PLACEHOLDER, check_task, mechanism_of
from .grid import FORBIDDEN, STUDY_ROOTS, Axis, apply, parse_axes
from .metrics import METRICS, NEEDS_VALIDATION
from .schema import TARGET_KINDS, DesignOverride, Simulate, Study

#: The target sets of ``simulate:`` (a targets file of each is hashed into the case's key).
TARGET_SETS = ((), ("selection",), ("validation",))


@dataclass
class Plan:
    """A checked study: what :func:`mechcal.study.run_study` runs.

    Attributes
    ----------
    source, sha256 : str
        The study file and the SHA-256 of its bytes.
    folder : Path
        The study file's folder (targets files are relative to it).
    trees : dict
        The base ``pipeline``, ``simulate`` and ``design`` mappings the axes override.
    pipeline_source, pipeline_sha256 : str
        The base pipeline (a file, or the study file for an inline one).
    pipeline_base : Path
        The folder the pipeline's paths are relative to.
    axes : list of Axis
    metrics : tuple of str
    output : Path
        The study's dataset (``study.nc``).
    """

    source: str
    sha256: str
    folder: Path
    trees: dict
    pipeline_source: str
    pipeline_sha256: str
    pipeline_base: Path
    axes: list
    metrics: tuple
    output: Path
    description: str = ""
    _digests: dict = field(default_factory=dict, repr=False)

    @property
    def shape(self) -> tuple:
        return tuple(a.size for a in self.axes)

    @property
    def n_cases(self) -> int:
        return math.prod(self.shape)

    @property
    def work(self) -> Path:
        """The work folder beside the output: one record per finished case."""
        return self.output.with_name(self.output.name + ".work")

    def cases(self):
        """``(index tuple, overrides)`` of every case, the first axis slowest."""
        for index in itertools.product(*(range(a.size) for a in self.axes)):
            yield index, [kv for a, k in zip(self.axes, index) for kv in a.overrides(k)]

    def task(self, overrides) -> dict:
        """The case's task for :func:`mechcal.study.case.run_case`, keyed by its definition."""
        trees = apply(self.trees, overrides)
        definition = {"mechcal_version": __version__, **trees, "metrics": sorted(self.metrics),
                      "files": self._files(trees)}
        text = json.dumps(definition, sort_keys=True, default=repr, allow_nan=True)
        return {"key": hashlib.sha256(text.encode()).hexdigest()[:40], **trees,
                "design": trees["design"] or None, "metrics": list(self.metrics),
                "pipeline_base": str(self.pipeline_base.resolve()), "study_base": str(self.folder.resolve())}

    def _files(self, trees) -> dict:
        """SHA-256 of every file a case reads (a changed file is a changed case), and the plugin's version."""
        out = {}
        mech = trees["pipeline"].get("mechanism") or {}
        if isinstance(mech.get("name"), str):
            out["mechanism.name"] = self._plugin(mech["name"])
        for key in ("design", "symbolic"):
            if isinstance(mech.get(key), str):
                out[f"mechanism.{key}"] = self._digest(self.pipeline_base / mech[key], self.pipeline_source,
                                                       f"mechanism.{key}")
        for path in TARGET_SETS:
            node = trees["simulate"]
            for part in path:
                node = node.get(part) if isinstance(node, dict) else None
            kind = node.get("targets") if isinstance(node, dict) else None
            if isinstance(kind, str) and kind not in TARGET_KINDS:
                key = ".".join(("simulate", *path, "targets"))
                p = Path(kind)
                out[key] = self._digest(p if p.is_absolute() else self.folder / p, self.source, key)
        return out

    def _plugin(self, name: str) -> str:
        """``distribution version`` of the mechanism's plugin (a new version is a new case)."""
        if name not in self._digests:
            try:
                info = registry().get("mechanism", name)
            except UserError as exc:
                raise exc._copy(where=self.pipeline_source, key="mechanism.name") from None
            self._digests[name] = f"{info.distribution} {info.version}"
        return self._digests[name]

    def _digest(self, path: Path, where: str, key: str) -> str:
        if path not in self._digests:
            try:
                raw = read_bytes(path)
            except UserError as exc:
                raise UserError(f"{exc.bare_message}: {path}", where, key=key) from None
            self._digests[path] = hashlib.sha256(raw).hexdigest()
        return self._digests[path]


def load_study(path, output=None) -> Plan:
    """Read and check a study file (see :mod:`mechcal.study.plan` for what is checked)."""
    path = Path(path)
    doc = yamlfile.load_file(path, "study file")
    where = str(path)
    if not isinstance(doc.data, dict):
        raise UserError("a study must be a mapping of keys to values", where)
    study = validate(Study, doc.data, where, document=doc)
    folder = path.parent
    if isinstance(study.pipeline, str):
        ppath = folder / study.pipeline
        if not ppath.is_file():
            raise UserError(f"pipeline file not found: {ppath}", where, key="pipeline",
                            line=doc.line(["pipeline"]))
        pdoc = yamlfile.load_file(ppath, "pipeline file")
        if not isinstance(pdoc.data, dict):
            raise UserError("a pipeline must be a mapping of keys to values", str(ppath))
        praw, pwhere, pbase, psha, prefix = dict(pdoc.data), str(ppath), ppath.parent, pdoc.sha256, []
    else:
        praw, pwhere, pbase, psha, prefix, pdoc = dict(study.pipeline), where, folder, doc.sha256, \
            ["pipeline"], doc
    for key in FORBIDDEN:
        praw.pop(key, None)            # the study simulates the data and writes one file
    model = pipeline_model(tuple(registry().stages()))
    validate(model, {**praw, "data": {"calibration": PLACEHOLDER}}, pwhere, document=pdoc, prefix=prefix)
    raw_sim = dict(doc.data.get("simulate") or {})
    raw_design = dict(doc.data.get("design") or {})
    trees = {"pipeline": praw, "simulate": raw_sim, "design": raw_design}
    roots = tuple(k for k in model.model_fields if k not in FORBIDDEN) + STUDY_ROOTS
    axes = parse_axes(study.axes, roots, where, doc)
    metrics = _metrics(study.metrics, where, doc)
    _check_validation(metrics, trees, axes, where, doc)
    for axis in axes:
        _check_axis(axis, trees, model, where)
    if any(a_key.startswith("design.") for a in axes for a_key in a.keys) or raw_design:
        _check_design(trees, axes, pbase, where, doc)
    out = Path(output) if output is not None else folder / (study.output or f"{path.stem}.nc")
    plan = Plan(where, doc.sha256, folder, trees, pwhere, psha, pbase, axes, metrics, out,
                study.description or "")
    plan.task([])                   # the files every case reads exist (a missing one is named here)
    _check_cases(plan, where, doc)
    return plan


def _check_cases(plan: Plan, where, doc) -> None:
    """The base, then every value of every axis applied alone to it, through a case's own checks.

    :func:`mechcal.study.case.check_task` builds what the case builds (the
    mechanism, its design, the target sets, the noise levels, the pipeline
    prepared on the nominal machine's data), so that a value a case would
    refuse is refused here, with the axis and the value, before anything runs.
    """
    try:
        check_task(plan.task([]))
    except UserError as exc:
        raise UserError(_inner(exc), where) from None
    for axis in plan.axes:
        for k in range(axis.size):
            try:
                check_task(plan.task(axis.overrides(k)))
            except UserError as exc:
                key = axis.keys[0] if axis.labels is None else axis.name
                value = axis.labels[k] if axis.labels is not None else axis.columns[0][k]
                what = "value" if axis.labels is None else "label"
                raise UserError(f"{what} {value!r}: {_inner(exc)}", where, key=f"axes.{key}",
                                line=axis.line) from None


def _inner(exc: UserError) -> str:
    """A case's error as a clause: its file (where it is a real one), key and message."""
    parts = [p for p in (exc.where, exc.key) if p and not str(p).startswith("<")]
    text = ": ".join([*parts, exc.bare_message])
    return text if exc.line is None else f"{text} (line {exc.line})"


def _metrics(names, where, doc) -> tuple:
    for j, name in enumerate(names):
        if name not in METRICS:
            close = difflib.get_close_matches(name, METRICS, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise UserError(f"unknown metric {name!r}{hint}; known: {', '.join(METRICS)}", where,
                            key=f"metrics[{j}]", line=doc.line(["metrics", j]))
    if len(set(names)) != len(names):
        raise UserError("a metric is listed twice", where, key="metrics", line=doc.line(["metrics"]))
    return tuple(names)


def _check_validation(metrics, trees, axes, where, doc) -> None:
    needing = [m for m in metrics if m in NEEDS_VALIDATION]
    varied = any(k.startswith("simulate.validation") for a in axes for k in a.keys)
    if needing and trees["simulate"].get("validation") is None and not varied:
        raise UserError(f"metric {needing[0]!r} needs validation targets: add simulate.validation "
                        f"(e.g. {{targets: grid, nx: 30, ny: 30}})", where, key="metrics",
                        line=doc.line(["metrics"]))


def _check_axis(axis: Axis, trees, model, where) -> None:
    """Each value of ``axis`` applied alone to the base: a valid pipeline, simulate and design block."""
    for k in range(axis.size):
        try:
            case = apply(trees, axis.overrides(k))
            validate(model, {**case["pipeline"], "data": {"calibration": PLACEHOLDER}})
            validate(Simulate, case["simulate"], prefix=["simulate"])
            validate(DesignOverride, case["design"], prefix=["design"])
        except UserError as exc:
            key = axis.keys[0] if axis.labels is None else axis.name       # a zipped axis by its name
            inner = f"{exc.key}: " if exc.key and exc.key not in (key, key.partition(".")[2]) else ""
            value = axis.labels[k] if axis.labels is not None else axis.columns[0][k]
            what = "value" if axis.labels is None else "label"
            raise UserError(f"{what} {value!r}: {inner}{exc.bare_message}", where, key=f"axes.{key}",
                            line=axis.line) from None


def _check_design(trees, axes, pbase, where, doc) -> None:
    """The parameters a design override names are the mechanism's (loads the base mechanism once)."""
    try:
        spec = validate(pipeline_model(tuple(registry().stages())),
                        {**trees["pipeline"], "data": {"calibration": PLACEHOLDER}}).mechanism
        mech, _ = mechanism_of(spec.model_dump(), pbase, None)
    except UserError:
        return              # the mechanism itself is wrong: every case says so
    names = set(mech.parameter_names)
    for name in trees["design"].get("nominal") or {}:
        if name not in names:
            raise UserError(f"unknown parameter {name!r}; {mech.name} has {', '.join(mech.parameter_names)}",
                            where, key=f"design.nominal.{name}", line=doc.line(["design", "nominal", name]))
    for axis in axes:
        for key in axis.keys:
            parts = key.split(".")
            if parts[:2] == ["design", "nominal"] and len(parts) == 3 and parts[2] not in names:
                raise UserError(f"unknown parameter {parts[2]!r}; {mech.name} has "
                                f"{', '.join(mech.parameter_names)}", where, key=f"axes.{key}",
                                line=axis.line)
