"""The calibration's settings: one model each for ``parameters:``, ``weights:`` and ``solver:``.

The same models check the keyword arguments of :func:`mechcal.calibrate`, so
a value is refused with the same words whichever way it comes.  Defaults come
from :class:`mechcal.core.solver.SolverOptions` (written there once).
"""

from __future__ import annotations

import math
from typing import Annotated, Literal, Union

from pydantic import BeforeValidator, Field, model_validator

from ...core.model_selection import MAX_FOLDS, MIN_FOLDS
from ...core.robust import LOSSES
from ...core.solver import STEP_CONTROLS, SolverOptions
from ...core.start import INITIALS
from ...io.models import Model, show

_D = SolverOptions()

#: Bounds on what a settings file can make the solver compute.
MAX_ITERATIONS = 10_000
MAX_CHUNK = 10_000_000


#: The smallest loss scale (multiples of the stated sigma): below it the loss takes the stated noise
#: itself for outliers, down-weights every pose, and the fit has nothing left to be judged on.
MIN_LOSS_SCALE = 0.1


def _loss_scale(value):
    if value == "auto":
        return value
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if not (ok and value >= MIN_LOSS_SCALE):
        raise ValueError(f"must be 'auto' or a positive number >= {MIN_LOSS_SCALE} (in multiples of the "
                         f"stated sigma; a smaller scale takes the noise itself for outliers), got "
                         f"{show(value)}")
    return float(value)


def _prior_value(value):
    if isinstance(value, bool) or not isinstance(value, (int, float, str)):
        raise ValueError(f"expected a number (the mechanism's units) or a quantity like '1mm', "
                         f"got {show(value)}")
    return value


class Prior(Model):
    """Gaussian priors on the corrections from the design: ``sigma: {NAME or glob: VALUE}``."""

    sigma: dict[str, Annotated[Union[float, str], BeforeValidator(_prior_value)]] = Field(
        default_factory=dict)


class Parameters(Model):
    """Which parameters are calibrated (names are checked against the mechanism later).

    ``select: cross_validation`` (with ``free: identifiable``) keeps as many of
    the identifiable parameters as ``folds``-fold cross-validation (seeded by
    ``seed``) supports; ``prior`` adds Gaussian priors on the corrections
    (docs/overfitting.md says when to use which).
    """

    free: Union[Literal["all", "identifiable"], list[str]] = "all"
    fixed: list[str] = Field(default_factory=list)
    select: Literal["none", "cross_validation"] = "none"
    folds: int = Field(5, ge=MIN_FOLDS, le=MAX_FOLDS)
    seed: int = Field(0, ge=0)
    prior: Prior | None = None

    @model_validator(mode="after")
    def _select_needs_identifiable(self):
        if self.select != "none" and self.free != "identifiable":
            raise ValueError("select: cross_validation needs free: identifiable (its candidates are "
                             "the identifiable parameters, best determined first)")
        if self.select != "none" and self.prior is not None and self.prior.sigma:
            raise ValueError("select and prior are two answers to small data: give one of them")
        return self


class Gauge(Model):
    """How the gauge of a self-calibration is fixed: by default the minimum-norm change from the design.

    ``hold``: parameters held at their start values instead (one per gauge
    motion, e.g. three coordinates of one joint, two of a second, one of a third).
    """

    hold: list[str] = Field(default_factory=list)


class Weights(Model):
    """Standard deviation of each measured channel, in the data's units."""

    sigma: dict[str, float] = Field(default_factory=dict)


class Solver(Model):
    """Gauss-Newton settings (see :class:`mechcal.core.solver.SolverOptions`)."""

    max_iterations: int = Field(_D.max_iterations, ge=1, le=MAX_ITERATIONS)
    ftol: float = Field(_D.ftol, ge=0, lt=1)
    xtol: float = Field(_D.xtol, ge=0, lt=1)
    rcond: float = Field(_D.rcond, ge=0, lt=1)
    scaling: Literal["columns", "none"] = _D.scaling
    chunk_size: int = Field(_D.chunk_size, ge=1, le=MAX_CHUNK)
    outlier_factor: float = Field(_D.outlier_factor, ge=0)
    loss: Literal[LOSSES] = _D.loss
    loss_scale: Annotated[Union[Literal["auto"], float], BeforeValidator(_loss_scale)] = _D.loss_scale
    step_control: Literal[STEP_CONTROLS] = _D.step_control
    initial: Literal[INITIALS] = _D.initial

    def options(self) -> SolverOptions:
        """The values as the engine takes them."""
        return SolverOptions(**self.model_dump())
