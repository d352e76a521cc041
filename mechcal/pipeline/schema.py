"""The pipeline file, key by key (docs/pipeline.md documents the same keys).

The top-level keys of the calibration are models of :mod:`mechcal.stages.calibration`;
every other stage adds the key of its own block (its ``settings_model``), so
the schema is built from the registered stages.  Validation is pydantic's;
its errors become one-line :class:`UserError`s that name the file, the key
and the line, and suggest the closest known key for a typo.
"""

from __future__ import annotations

import functools
from typing import Annotated, Any, Literal, Union

from pydantic import BeforeValidator, Field, create_model

from ..errors import UserError
from ..io.models import Model, validate
from ..stages.calibration.settings import Gauge, Parameters, Solver, Weights


class Units(Model):
    """Units of a data file: ``length`` (m, mm, um) and ``angle`` (rad, deg, mrad, urad)."""

    length: Literal["m", "mm", "um"] | None = None
    angle: Literal["rad", "deg", "mrad", "urad"] | None = None


class DataFile(Model):
    """One data file, its units (where the file does not declare them) and what it leaves unmeasured.

    ``unmeasured``: ``outputs`` (every output the file has no column for) or a
    list of output names: self-calibration poses, whose outputs are estimated
    with the parameters.  Without it a missing column is an error.
    """

    file: str
    units: Units | None = None
    unmeasured: Union[Literal["outputs"], list[str], None] = None


def _file(value):
    if isinstance(value, str):
        return {"file": value}
    if isinstance(value, dict) and "path" in value and "file" not in value:
        return {("file" if k == "path" else k): v for k, v in value.items()}   # the older spelling
    return value


FileSpec = Annotated[DataFile, BeforeValidator(_file)]
#: At most this many files per data set (a bound on what a pipeline can make mechcal read).
MAX_FILES = 1000


def _files(value):
    return value if isinstance(value, list) else [value]


FileList = Annotated[list[FileSpec], BeforeValidator(_files), Field(min_length=1, max_length=MAX_FILES)]


class Data(Model):
    """The data sets: each one file or a list of files (combined; a pose is its file and its label)."""

    calibration: FileList
    selection: FileList | None = None
    validation: FileList | None = None
    units: Units | None = None


class MechanismSpec(Model):
    """The mechanism: a registered ``name`` or a ``symbolic`` mechanism file (exactly one)."""

    name: str | None = None
    symbolic: str | None = None
    design: str | None = None
    options: dict[str, Any] = Field(default_factory=dict)


class Output(Model):
    directory: str = Field("results", min_length=1, pattern=r"\S")


class Report(Model):
    correlation_threshold: float = Field(0.9, ge=0, le=1)


class PipelineBase(Model):
    """A calibration pipeline: the keys every pipeline has (the stages add theirs)."""

    mechanism: MechanismSpec
    #: Required unless the data are given in memory (``run_pipeline(..., data=...)``).
    data: Data | None = None
    parameters: Parameters = Field(default_factory=Parameters)
    weights: Weights | None = None
    solver: Solver = Field(default_factory=Solver)
    gauge: Gauge | None = None
    output: Output = Field(default_factory=Output)
    report: Report = Field(default_factory=Report)


@functools.cache
def pipeline_model(stages: tuple) -> type:
    """The pipeline model with a block for each stage class in ``stages`` that has settings."""
    fields = {cls.name: (cls.settings_model | None, None) for cls in stages
              if cls.settings_model is not None}
    clash = set(fields) & set(PipelineBase.model_fields)
    if clash:
        raise TypeError(f"stage name {sorted(clash)[0]!r} is a key of every pipeline")
    return create_model("Pipeline", __base__=PipelineBase, **fields)


def parse_pipeline(raw, where: str, stages: tuple, document=None):
    """Validate the parsed YAML of a pipeline; raise a one-line UserError on the first problem."""
    if not isinstance(raw, dict):
        raise UserError("a pipeline must be a mapping of keys to values", where)
    return validate(pipeline_model(stages), raw, where, document=document)
