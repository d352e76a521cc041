"""The subspace stage's settings: the pipeline's ``subspace:`` block and the API's keywords."""

from __future__ import annotations

import math
from typing import Any, Literal

from pydantic import Field, ValidationInfo, field_validator

from ...io.models import Model
from .optimizer import DEFAULT_EVALUATIONS, DEFAULT_POPULATION, DEFAULT_SEED, Optimizer
from .parametrisation import SubspaceSpec

_D = SubspaceSpec()
#: The objectives of the paper: the mean and the largest absolute error, weighted alike.
DEFAULT_OBJECTIVES = (("mean_abs", 1.0), ("max_abs", 1.0))
DEFAULT_OPTIMIZER = "weighted_sum_ga"
#: At most this many Newton iterations are freed (a bound on the work per evaluation).
MAX_ITERATIONS = 50


class ObjectiveSpec(Model):
    """An error norm (``mechcal plugins`` lists them), its weight and its options."""

    name: str
    weight: float = 1.0
    options: dict[str, Any] = Field(default_factory=dict)

    @field_validator("weight")
    @classmethod
    def _weight(cls, value, info: ValidationInfo):
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(f"weight of {info.data.get('name')!r} must be a number >= 0, got {value!r}")
        return value


class OptimizerSpec(Model):
    """The optimizer (``weighted_sum_ga`` or ``nsga2``, or a plugin's), its budget and options."""

    name: str = DEFAULT_OPTIMIZER
    population: int = Field(DEFAULT_POPULATION, ge=2, le=100_000)
    evaluations: int = Field(DEFAULT_EVALUATIONS, ge=1, le=Optimizer.MAX_EVALUATIONS)
    seed: int = Field(DEFAULT_SEED, ge=0)
    options: dict[str, Any] = Field(default_factory=dict)


def _default_objectives():
    return [ObjectiveSpec(name=n, weight=w) for n, w in DEFAULT_OBJECTIVES]


class SubspaceSettings(Model):
    """The weak-subspace stage (docs/subspace.md)."""

    iterations: int = Field(_D.iterations, ge=1, le=MAX_ITERATIONS)
    free_directions: int = Field(_D.free_directions, ge=1)
    freed: Literal["all", "last"] = _D.freed
    bound_factor: float = Field(_D.bound_factor, gt=0)
    bounds: float | None = Field(_D.bounds, gt=0)
    objectives: list[ObjectiveSpec] = Field(default_factory=_default_objectives, min_length=1)
    optimizer: OptimizerSpec = Field(default_factory=OptimizerSpec)
    select: str = "weights"

    def spec(self) -> SubspaceSpec:
        return SubspaceSpec(self.iterations, self.free_directions, self.freed, self.bound_factor,
                            self.bounds)
