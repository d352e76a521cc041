"""The pipeline file, key by key (docs/pipeline.md documents the same keys).

Validation is pydantic's; its errors become one-line :class:`UserError`s that
name the file and the key, and suggest the closest known key for a typo.
"""

from __future__ import annotations

import difflib
import re
from typing import Annotated, Any, Literal, Union

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, ValidationError

from ..errors import UserError

_FLOAT_TEXT = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")


def _yaml_float(value):
    # YAML 1.1 reads 1e-10 (no dot) as text; accept it as the number it looks like.
    if isinstance(value, str) and _FLOAT_TEXT.match(value.strip()):
        return float(value)
    return value


Number = Annotated[float, BeforeValidator(_yaml_float)]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


class Units(_Model):
    """Units of a data file: ``length`` (m, mm, um) and ``angle`` (rad, deg, mrad, urad)."""

    length: Literal["m", "mm", "um"] | None = None
    angle: Literal["rad", "deg", "mrad", "urad"] | None = None


class DataFile(_Model):
    """One data file and its units (where the file does not declare them)."""

    path: str
    units: Units | None = None


def _file(value):
    return {"path": value} if isinstance(value, str) else value


FileSpec = Annotated[DataFile, BeforeValidator(_file)]


class Data(_Model):
    calibration: FileSpec
    selection: FileSpec | None = None
    validation: FileSpec | None = None
    units: Units | None = None


class MechanismSpec(_Model):
    """The mechanism: a registered ``name`` or a ``symbolic`` mechanism file (exactly one)."""

    name: str | None = None
    symbolic: str | None = None
    design: str | None = None
    options: dict[str, Any] = Field(default_factory=dict)


class Parameters(_Model):
    free: Union[Literal["all", "identifiable"], list[str]] = "all"
    fixed: list[str] = Field(default_factory=list)


class Weights(_Model):
    sigma: dict[str, Number] = Field(default_factory=dict)


class Solver(_Model):
    max_iterations: int = Field(20, ge=1)
    ftol: Number = Field(1e-10, ge=0, lt=1)
    xtol: Number = Field(1e-10, ge=0, lt=1)
    rcond: Number = Field(1e-10, ge=0, lt=1)
    scaling: Literal["columns", "none"] = "columns"
    chunk_size: int = Field(50_000, ge=1)
    outlier_factor: Number = Field(100.0, ge=0)


class ObjectiveSpec(_Model):
    name: str
    weight: Number = Field(1.0, ge=0)
    options: dict[str, Any] = Field(default_factory=dict)


class OptimizerSpec(_Model):
    name: str = "weighted_sum_ga"
    population: int = Field(40, ge=2)
    evaluations: int = Field(2000, ge=1)
    seed: int = 0


def _default_objectives():
    return [ObjectiveSpec(name="mean_abs"), ObjectiveSpec(name="max_abs")]


class Subspace(_Model):
    """The weak-subspace stage (docs/subspace.md)."""

    iterations: int = Field(3, ge=1)
    free_directions: int = Field(2, ge=1)
    freed: Literal["all", "last"] = "all"
    bound_factor: Number = Field(3.0, gt=0)
    bounds: Number | None = Field(None, gt=0)
    objectives: list[ObjectiveSpec] = Field(default_factory=_default_objectives, min_length=1)
    optimizer: OptimizerSpec = Field(default_factory=OptimizerSpec)
    select: str = "weights"


class Output(_Model):
    directory: str = "results"


class Report(_Model):
    correlation_threshold: Number = Field(0.9, ge=0, le=1)


class Pipeline(_Model):
    """A calibration pipeline."""

    mechanism: MechanismSpec
    data: Data
    parameters: Parameters = Field(default_factory=Parameters)
    weights: Weights | None = None
    solver: Solver = Field(default_factory=Solver)
    subspace: Subspace | None = None
    output: Output = Field(default_factory=Output)
    report: Report = Field(default_factory=Report)


_TYPE_WORDS = {
    "int_type": "an integer", "float_type": "a number", "string_type": "a string",
    "bool_type": "true or false", "dict_type": "a mapping", "list_type": "a list",
    "model_type": "a mapping", "literal_error": None,
}


def parse_pipeline(raw, where: str) -> Pipeline:
    """Validate the parsed YAML of a pipeline; raise a one-line UserError on the first problem."""
    if not isinstance(raw, dict):
        raise UserError("a pipeline must be a mapping of keys to values", where)
    try:
        return Pipeline.model_validate(raw)
    except ValidationError as exc:
        raise _one_line(exc, raw, where) from None


def _one_line(exc: ValidationError, raw, where) -> UserError:
    errors = exc.errors()
    # Prefer the most telling error: unknown keys, then missing, then the rest.
    order = {"extra_forbidden": 0, "missing": 1}
    err = sorted(errors, key=lambda e: order.get(e["type"], 2))[0]
    loc = [str(p) for p in err["loc"] if not str(p).startswith(("function-", "literal["))]
    loc = [p for p in loc if p not in ("str", "list[str]", "DataFile", "Units", "dict[str,any]",
                                       "float", "int")]
    key = ".".join(loc)
    etype = err["type"]
    value = err.get("input")
    if etype == "extra_forbidden":
        parent = _model_at(loc[:-1])
        known = list(parent.model_fields) if parent else []
        close = difflib.get_close_matches(loc[-1], known, n=1, cutoff=0.5)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        return UserError(f"unknown key{hint}; allowed here: {', '.join(known)}", f"{where}: {key}")
    if etype == "missing":
        return UserError("required key missing", f"{where}: {key}")
    if etype in _TYPE_WORDS and _TYPE_WORDS[etype]:
        return UserError(f"expected {_TYPE_WORDS[etype]}, got {value!r}", f"{where}: {key}")
    return UserError(f"{err['msg']}, got {value!r}", f"{where}: {key}")


def _model_at(path):
    model = Pipeline
    for part in path:
        if part.isdigit():      # an item of a list: the model stays the list's item type
            continue
        field = model.model_fields.get(part)
        if field is None:
            return None
        ann = field.annotation
        sub = _model_in(ann)
        if sub is None:
            return None
        model = sub
    return model


def _model_in(ann):
    if isinstance(ann, type) and issubclass(ann, BaseModel):
        return ann
    for arg in getattr(ann, "__args__", ()) or ():
        found = _model_in(arg)
        if found is not None:
            return found
    meta = getattr(ann, "__origin__", None)
    if isinstance(meta, type) and issubclass(meta, BaseModel):
        return meta
    return None
