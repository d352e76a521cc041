"""The compensation stage's settings: the pipeline's ``compensation:`` block and the API's keywords."""

from __future__ import annotations

import math
from typing import Annotated, Literal, Union

from pydantic import BeforeValidator, Field

from ...core.compensation.residual_map import SPACES
from ...io.models import Model, show

METHODS = ("auto", "none", "residual_map", "extended")
#: The highest straightness degree a file may ask for (a bound on the parameters added per axis).
MAX_ORDER = 12
#: Neighbours of a local spline: a bound on the work per evaluated point.
MAX_NEIGHBORS = 1000


def _auto_or(kind: str, check, words: str):
    def parse(value):
        if value == "auto":
            return value
        ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
        if kind == "int":
            ok = ok and float(value).is_integer()
        if not (ok and check(value)):
            raise ValueError(f"must be 'auto' or {words}, got {show(value)}")
        return int(value) if kind == "int" else float(value)
    return parse


class ResidualMapSettings(Model):
    """The residual map: the space it lives in, its smoothing and the size of its local splines."""

    space: Literal[SPACES] = "outputs"
    smoothing: Annotated[Union[Literal["auto"], float], BeforeValidator(
        _auto_or("float", lambda v: v >= 0, "a number >= 0"))] = "auto"
    neighbors: int | None = Field(None, ge=4, le=MAX_NEIGHBORS)


class ExtendedSettings(Model):
    """The extended model: the straightness order, its bound, the drive pitch and the order criterion."""

    order: Annotated[Union[Literal["auto"], int], BeforeValidator(
        _auto_or("int", lambda v: 1 <= v <= MAX_ORDER, f"an integer in 1 ... {MAX_ORDER}"))] = "auto"
    max_order: int = Field(8, ge=1, le=MAX_ORDER)
    drive_pitch: float | None = Field(None, gt=0, allow_inf_nan=False)
    criterion: Literal["cv", "bic"] = "bic"


class CompensationSettings(Model):
    """The compensation stage (docs/compensation.md)."""

    method: Literal[METHODS] = "auto"
    folds: int = Field(5, ge=2, le=20)
    seed: int = Field(0, ge=0)
    margin: float = Field(2.0, ge=0, allow_inf_nan=False)
    residual_map: ResidualMapSettings = Field(default_factory=ResidualMapSettings)
    extended: ExtendedSettings = Field(default_factory=ExtendedSettings)

    def orders(self) -> tuple:
        """The straightness orders to try (``order`` given: that one).  Order 1 has no straightness
        terms (degrees 0 and 1 are the guides' positions and directions): only the drive terms, so
        without a ``drive_pitch`` it is the plain model and is left out."""
        e = self.extended
        if e.order != "auto":
            return (e.order,) if e.order >= 2 or e.drive_pitch is not None else ()
        return tuple(range(1 if e.drive_pitch is not None else 2, e.max_order + 1))
