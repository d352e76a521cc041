"""The study file, key by key (docs/design.md, "Studies", documents the same keys).

A study names a base pipeline, how each case's machine and data are simulated
(``simulate:``), optional overrides of the mechanism's design (``design:``),
the axes of its grid and the metrics to record.  Every key is checked by the
models here (unknown keys refused, the closest known one suggested, the line
named); the axes are checked by :mod:`mechcal.study.grid`.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal, Union

from pydantic import AfterValidator, Field, model_validator

from ..errors import UserError
from ..io.models import Model, show
from ..simulation import MAX_POSES, parse_level, parse_quantity

#: The most cases one study may have (a bound on what a study file can make mechcal compute).
MAX_CASES = 100_000
#: The built-in kinds of target set; anything else is a CSV file of targets.
TARGET_KINDS = ("pin_plate", "grid", "random", "lines")


def _checked_quantity(value, kind, parse=parse_quantity):
    """``value`` if it is a number with a unit of ``kind`` (the simulator's words otherwise)."""
    try:
        parse(value, kind, "mm" if kind == "length" else "rad", "value")
    except UserError as exc:
        raise ValueError(exc.bare_message) from None
    return value


#: A length with its unit (``2um``; ``0`` needs none).
Length = Annotated[Union[str, int, float], AfterValidator(lambda v: _checked_quantity(v, "length"))]
#: A noise level or an amplitude: a length >= 0, bounded (:func:`mechcal.simulation.parse_level`).
Level = Annotated[Union[str, int, float],
                  AfterValidator(lambda v: _checked_quantity(v, "length", parse_level))]
#: An angle noise level with its unit (``5urad``), >= 0, bounded.
AngleLevel = Annotated[Union[str, int, float],
                       AfterValidator(lambda v: _checked_quantity(v, "angle", parse_level))]


def _pair(value):
    if len(value) != 2 or not value[0] < value[1]:
        raise ValueError(f"expected [low, high] with low < high, got {show(value)}")
    return value


Interval = Annotated[list[float], AfterValidator(_pair)]


class TargetSet(Model):
    """Where the machine is sent for one data set, and how it is measured.

    ``targets``: ``pin_plate`` (the design's plate), ``grid`` (``nx`` x ``ny``
    over ``x`` x ``y``), ``random`` (``count`` targets, from the stream
    ``[seed, 1]``; a mechanism with its own workspace sampler draws from it),
    ``lines`` (``lines_h`` + ``lines_v`` straight lines of ``line_points``), or
    the path of a CSV file of targets (output columns, a units comment;
    relative to the study file).  ``x``, ``y`` default to the pin plate's.
    ``noise``, ``angle_noise``: 1 sigma of the length and angle outputs
    (default: the calibration data's); ``seed``: the noise seed.
    """

    targets: str = "pin_plate"
    nx: int = Field(50, ge=1, le=10_000)
    ny: int = Field(50, ge=1, le=10_000)
    x: Interval | None = None
    y: Interval | None = None
    count: int = Field(100, ge=1, le=MAX_POSES)
    lines_h: int = Field(3, ge=0, le=10_000)
    lines_v: int = Field(3, ge=0, le=10_000)
    line_points: int = Field(40, ge=2, le=MAX_POSES)
    seed: int = Field(0, ge=0)
    noise: Level | None = None
    angle_noise: AngleLevel | None = None

    def n_poses(self) -> int | None:
        """Poses this set asks for (None: the pin plate's or a file's, known once loaded)."""
        return {"grid": self.nx * self.ny, "random": self.count,
                "lines": (self.lines_h + self.lines_v) * self.line_points}.get(self.targets)

    @model_validator(mode="after")
    def _bounded(self):
        n = self.n_poses()
        if n is not None and n > MAX_POSES:
            raise ValueError(f"{self.targets}: {n} poses; at most {MAX_POSES} per data set")
        return self


class Unmodelled(Model):
    """Errors of the true machine the model lacks (:class:`mechcal.simulation.UnmodelledErrors`)."""

    guide_bow: Level = 0
    guide_wave: Level = 0
    guide_wave_pitch: Length = "200mm"
    drive_error: Level = 0
    drive_pitch: Length = "25mm"
    joint_play: Level = 0


class Simulate(TargetSet):
    """The true machine of a case and its calibration data (the keys of :class:`TargetSet`).

    ``machine_seed`` draws the manufacturing errors (and the unmodelled ones);
    ``selection`` is a second data set for a stage that chooses among
    variants; ``validation`` the held-out targets where the calibrated model's
    positioning error is measured on the true machine (noise-free).
    """

    machine_seed: int = Field(0, ge=0)
    noise: Level = "2um"
    angle_noise: AngleLevel = "5urad"
    encoder_noise: Union[str, int, float] = 0
    unmodelled: Union[Unmodelled, Literal["suggested"], None] = None
    selection: TargetSet | None = None
    validation: TargetSet | None = None


class DesignOverride(Model):
    """Changes to the mechanism's design: nominal values, the pin plate, the error ranges.

    The design is the pipeline's (``mechanism.design``) or the mechanism's
    own; ``nominal`` replaces the values it names, ``pin_plate`` and
    ``manufacturing_errors`` replace those sections whole.
    """

    nominal: dict[str, float] = Field(default_factory=dict)
    pin_plate: dict[str, Any] | None = None
    manufacturing_errors: dict[str, Any] | None = None


class Study(Model):
    """A study: a grid of cases over a base pipeline (see the module docstring)."""

    description: str | None = None
    pipeline: Union[str, dict[str, Any]]
    simulate: Simulate = Field(default_factory=Simulate)
    design: DesignOverride | None = None
    axes: dict[str, Any] = Field(default_factory=dict)
    metrics: list[str] = Field(min_length=1, max_length=200)
    output: str | None = None
