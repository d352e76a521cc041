"""A pipeline's spec and its inputs: the pipeline read, then the mechanism and data it names (or given).

Three steps, each usable alone (:func:`mechcal.pipeline.run.prepare` composes them):

1. :func:`load_spec`: the pipeline file (or mapping) through mechcal's YAML
   front end and the pipeline model built from the registered stages;
2. :func:`load_inputs`: the mechanism (a registered name or a mechanism file,
   with a design and options) and the data sets, each read and checked --
   or, for data already in memory (a study's simulated machines), taken as
   given: they are recorded as ``<memory: ROLE>`` with the SHA-256 of the CSV
   bytes they would be written as, so that results name what they were fitted to;
3. :func:`mechcal.pipeline.run.build_run`: the run and its stages, checked.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass, replace
from pathlib import Path

from .._version import __version__
from ..core.data import Measurements, combine, marker_groups, missing_outputs
from ..errors import UserError, checkpoint
from ..io import yamlfile
from ..io.measurements import measurements_csv, read_file_bytes, read_measurements
from ..plugins import load_mechanism, registry
from .schema import parse_pipeline

#: Data sets a pipeline may name, besides the calibration data.
DATA_SETS = ("calibration", "selection", "validation")


@dataclass(frozen=True)
class Spec:
    """A pipeline read and validated; nothing it names is read yet.

    Attributes
    ----------
    pipeline : model
        The validated pipeline (its blocks as settings models).
    source : str
        The pipeline file, or ``"<pipeline>"`` for a mapping (for messages).
    base : Path
        The folder its relative paths are relative to.
    sha256 : str
        The SHA-256 of the pipeline file's bytes ("" for a mapping).
    document : Document or None
        The YAML document (the line of every key), for messages.
    stage_classes : tuple
        The registered stages the model was built from.
    """

    pipeline: object
    source: str
    base: Path
    sha256: str
    document: object
    stage_classes: tuple


@dataclass(frozen=True)
class Inputs:
    """The mechanism, the data sets by role and the provenance of both."""

    mechanism: object
    data: dict
    provenance: dict


def load_spec(path_or_dict, base: Path | None = None) -> Spec:
    """Read and validate a pipeline file (or its content as a mapping; paths then relative to ``base``,
    default the working directory)."""
    if isinstance(path_or_dict, dict):
        raw, where, folder, digest, doc = path_or_dict, "<pipeline>", base or Path.cwd(), "", None
    else:
        path = Path(path_or_dict)
        doc = yamlfile.load_file(path, "pipeline file")
        raw, where, folder, digest = doc.data, str(path), path.parent, doc.sha256
    stage_classes = tuple(registry().stages())
    return Spec(parse_pipeline(raw, where, stage_classes, doc), where, folder, digest, doc, stage_classes)


def _read_named(path: Path, where: str, key: str) -> tuple[bytes, str]:
    """The bytes and SHA-256 of a file the pipeline names (``where``, ``key``: where it names it)."""
    try:
        return read_file_bytes(path, str(path))
    except UserError as exc:         # (missing, a directory, a pipe, too large: said at the key)
        raise UserError(f"{exc.bare_message}: {path}", where, key=key) from None


def _mechanism(spec: Spec, design=None):
    """``(mechanism, provenance)`` of the spec's ``mechanism:`` block (``design``: a Design or mapping
    to use instead of the block's design file)."""
    m, where, base = spec.pipeline.mechanism, spec.source, spec.base
    prov = {}
    if (m.name is None) == (m.symbolic is None):
        raise UserError("give either 'name' (a registered mechanism) or 'symbolic' (a mechanism "
                        "file), " + ("not both" if m.name is not None else "none is given"),
                        where, key="mechanism")
    symbolic = None
    if m.symbolic is not None:
        symbolic = base / m.symbolic
        # The digest and the text from one read: results that rebuild their mechanism without the
        # file (mechcal.load_results) check the text against the digest.
        raw_mech, prov["mechanism_file_sha256"] = _read_named(symbolic, where, "mechanism.symbolic")
        prov["mechanism_file_text"] = raw_mech.decode("utf-8", "replace")
    if design is not None:
        if isinstance(design, dict):
            import yaml

            text = yaml.safe_dump(design, sort_keys=False).encode()
            prov["design_sha256"] = hashlib.sha256(text).hexdigest()
    elif m.design is not None:
        design = base / m.design
        prov["design_sha256"] = _read_named(design, where, "mechanism.design")[1]
    try:
        return load_mechanism(m.name, design, symbolic=symbolic, **m.options), prov
    except UserError as exc:
        raise exc.under("mechanism").located(where) from None


def in_memory(mechanism, role: str, data) -> Measurements:
    """Data given in memory as the run records them: ``<memory: ROLE>`` and the SHA-256 of their CSV."""
    parts = list(data) if isinstance(data, (list, tuple)) else [data]
    if not parts or not all(isinstance(p, Measurements) for p in parts):
        raise UserError("expected Measurements or a list of them (see mechcal.read_measurements)",
                        key=f"data.{role}")
    out = []
    for k, p in enumerate(parts):
        digest = hashlib.sha256(measurements_csv(mechanism, p)).hexdigest()
        label = f"<memory: {role}>" if len(parts) == 1 else f"<memory: {role}[{k}]>"
        out.append(replace(p, source=label, sha256=digest))
    return combine(out)


def _read_sets(spec: Spec, mech, given: dict) -> dict:
    """The data sets by role: those given in memory, the others read from the files the spec names."""
    pipe, where = spec.pipeline, spec.source
    data = {}
    unknown = [k for k in given if k not in DATA_SETS]
    if unknown:
        raise UserError(f"unknown data set {unknown[0]!r} (known: {', '.join(DATA_SETS)})", key="data")
    default_units = pipe.data.units if pipe.data is not None else None
    for key in DATA_SETS:
        if key in given:
            data[key] = in_memory(mech, key, given[key])
            continue
        entries = None if pipe.data is None else getattr(pipe.data, key)
        if entries is None:
            continue
        parts = []
        for i, entry in enumerate(entries):
            at = f"data.{key}" if len(entries) == 1 else f"data.{key}[{i}]"
            units = entry.units or default_units
            udict = None if units is None else {k: v for k, v in units.model_dump().items() if v}
            path = spec.base / entry.file
            if not os.path.lexists(path):
                raise UserError(f"data file not found: {path}", where, key=at)
            checkpoint("reading")
            try:
                parts.append(read_measurements(path, mech, udict, unmeasured=entry.unmeasured))
            except UserError as exc:      # a keyword's error (unmeasured) is the pipeline's key
                raise exc.under(at).located(where) from None
        try:
            data[key] = combine(parts)
        except UserError as exc:
            raise exc.located(where) from None
    if "calibration" not in data:
        line = spec.document.line(["data"]) if spec.document is not None else None
        raise UserError("required key 'calibration' missing (the calibration data: a file, or given in "
                        "memory)", where, key="data.calibration", line=line)
    return data


def load_inputs(spec: Spec, data: dict | None = None, design=None) -> Inputs:
    """The spec's mechanism and data sets; ``data``: sets already in memory by role (``calibration``,
    ``selection``, ``validation``: Measurements or lists of them), read from no file; ``design``: a
    Design or mapping instead of the design file the spec names."""
    mech, prov = _mechanism(spec, design)
    sets = _read_sets(spec, mech, dict(data or {}))
    provenance = {"mechcal_version": __version__, "pipeline_source": spec.source,
                  "pipeline_sha256": spec.sha256, **prov}
    for key in ("selection", "validation"):
        if key in sets:
            provenance[f"{key}_source"], provenance[f"{key}_sha256"] = sets[key].source, sets[key].sha256
    provenance.update(data_form(mech, sets.get("calibration")))
    return Inputs(mech, sets, provenance)


def data_form(mech, data) -> dict:
    """The calibration data's orientation form and lost marker readings (results.nc attributes)."""
    if data is None:
        return {}
    out = {"orientation_form": data.orientation} if data.orientation else {}
    miss = missing_outputs(mech, data)
    if miss is not None:
        out["lost_marker_readings"] = sum(int(miss[:, list(g)].any(axis=1).sum())
                                          for g in marker_groups(mech))
    return out


__all__ = ["Spec", "Inputs", "load_spec", "load_inputs", "in_memory", "DATA_SETS"]
