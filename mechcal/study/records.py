"""A case's record: its fields checked, sealed with its SHA-256, kept in the work folder.

A record (JSON) is what a case returns and what ``<output>.work/<key>.json``
keeps so that a study run again skips the case.  What goes into the dataset
must be what the case computed: every record read back, or returned by a
worker, is checked by :class:`Record` (each field there and of its type; the
metrics those of the study; one value per parameter), and its seal (the
SHA-256 of its content, written with it) must match, so that an edited,
truncated or foreign file is not taken for a result.  A record read back that
fails is run again, with a warning naming the file; a worker's record that
fails is an error.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from pathlib import Path
from typing import Union

from pydantic import Field, StrictFloat, StrictInt, StrictStr, ValidationError

from ..errors import UserError, warn
from ..io.models import Model
from ..io.userfiles import read_text
from .metrics import METRICS

#: The field holding the seal.
SEAL = "record_sha256"
#: The largest record read back (a record holds a few numbers per metric and parameter).
MAX_RECORD_BYTES = 16 * 2**20

Number = Union[StrictInt, StrictFloat, None]


class Record(Model):
    """The fields of a case's record (see :func:`mechcal.study.case.run_case`)."""

    key: StrictStr
    mechcal_version: StrictStr
    metrics: dict[StrictStr, Number]
    vectors: dict[StrictStr, list[Number]]
    parameters: list[StrictStr] = Field(default_factory=list)
    verdict: StrictStr
    error: StrictStr
    run_time: Union[StrictInt, StrictFloat] = Field(ge=0)


def _digest(record: dict) -> str:
    body = {k: v for k, v in record.items() if k != SEAL}
    return hashlib.sha256(json.dumps(body, sort_keys=True, allow_nan=True).encode()).hexdigest()


def seal(record: dict) -> str:
    """The record as JSON text, with its seal."""
    return json.dumps({**record, SEAL: _digest(record)}, sort_keys=True, allow_nan=True)


def problem(rec, key: str | None, metrics) -> str | None:
    """Why ``rec`` is not the record of case ``key`` (None: any) of a study of ``metrics``; None if it is."""
    if not isinstance(rec, dict):
        return "not a JSON object"
    if rec.get(SEAL) != _digest(rec):
        return "its content does not match its seal (edited or damaged)"
    try:
        r = Record.model_validate({k: v for k, v in rec.items() if k != SEAL})
    except (ValidationError, UserError) as exc:
        first = exc.errors()[0] if isinstance(exc, ValidationError) else None
        where = ".".join(map(str, first["loc"])) if first else ""
        return f"field {where or '?'}: {first['msg'] if first else exc}"
    if key is not None and r.key != key:
        return f"the record of case {r.key[:12]}..., not of {key[:12]}..."
    wanted = set(metrics)
    scalars = {m for m in wanted if not METRICS[m].per_parameter}
    vectors = wanted - scalars
    if not set(r.metrics) <= scalars or not set(r.vectors) <= vectors:
        return "metrics that the study does not record"
    if any(len(v) != len(r.parameters) for v in r.vectors.values()):
        return "a per-parameter metric without one value per parameter"
    if r.error and (r.metrics or r.vectors or r.verdict != "error"):
        return "an error with metrics"
    return None


def parse(text: str, key: str | None, metrics, where: str) -> dict:
    """A worker's record checked (:func:`problem`): the record, or a UserError naming ``where``."""
    try:
        rec = json.loads(text)
    except ValueError:
        rec = None
    why = "not JSON" if rec is None else problem(rec, key, metrics)
    if why is not None:
        raise UserError(f"a case's record is refused: {why}", where)
    return _floats(rec)


def _floats(rec: dict) -> dict:
    """Numbers as floats (None, from a worker's JSON, as NaN)."""
    def f(v):
        return math.nan if v is None else float(v)

    return {**rec, "metrics": {k: f(v) for k, v in rec["metrics"].items()},
            "vectors": {k: [f(x) for x in v] for k, v in rec["vectors"].items()},
            "run_time": float(rec["run_time"])}


def recorded(work: Path, key: str, metrics, version: str):
    """The case's record in the work folder, or None (none there, or not a good one: run it again)."""
    path = work / f"{key}.json"
    if not os.path.lexists(path):
        return None
    try:
        rec = json.loads(read_text(path, what="case record", limit=MAX_RECORD_BYTES, note=False))
    except (UserError, ValueError):
        rec = None
    if isinstance(rec, dict) and rec.get("mechcal_version") != version:
        return None                     # another version's: run again, as a new case
    why = "unreadable or not JSON" if rec is None else problem(rec, key, metrics)
    if why is not None:
        warn(f"{path}: not this case's record ({why}): the case is run again", UserWarning)
        return None
    return _floats(rec)


def write(work: Path, key: str, text: str) -> None:
    """The case's record, renamed into place whole (no fsync: a record lost in a crash is run again)."""
    try:
        work.mkdir(parents=True, exist_ok=True)
        tmp = work / f".{key}.{os.getpid()}.tmp"
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, work / f"{key}.json")
    except OSError as exc:
        raise UserError(f"cannot write the case's record: {exc.strerror or exc}", str(work)) from None
