"""The targets of a case's data set, from its ``simulate:`` settings (docs/design.md, "Studies")."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import simulation as sim
from ..errors import UserError
from ..io.targets import read_columns
from .schema import MAX_POSES, TARGET_KINDS


def target_set(mechanism, spec, base: Path, key: str):
    """``(targets (n, q), line labels or None)`` of the data set ``spec`` (a TargetSet), mechanism units.

    ``base``: the folder a targets file is relative to; ``key``: the study
    key of the set, for messages.
    """
    kind = spec.targets
    labels = None
    plate = mechanism.design.extras.get("pin_plate") or {}
    if kind not in TARGET_KINDS:
        path = Path(kind) if Path(kind).is_absolute() else base / kind
        cols = read_columns(path, mechanism, "outputs")
        targets, labels = cols.values, cols.line
    elif kind == "pin_plate":
        if not plate:
            raise UserError("the design has no 'pin_plate' section", key=f"{key}.targets")
        targets = sim.pin_plate(mechanism)
    elif kind == "random" and mechanism.supports("random_poses"):
        # The mechanism's own sampler over its design's workspace (as `mechcal simulate` draws).
        if spec.x is not None or spec.y is not None:
            raise UserError(f"{mechanism.name} draws random targets from its design's workspace; x and y "
                            f"are for planar ranges", key=key)
        targets = np.asarray(mechanism.random_poses(spec.count, np.random.default_rng([spec.seed, 1])),
                             float)
    else:
        xr, yr = spec.x or plate.get("x"), spec.y or plate.get("y")
        if xr is None or yr is None:
            raise UserError("give x and y: the design has no pin plate to take the ranges from",
                            key=key)
        if kind == "grid":
            targets = sim.grid(mechanism, (spec.nx, spec.ny), xr, yr)
        elif kind == "lines":
            if spec.lines_h + spec.lines_v < 1:
                raise UserError("give at least one line (lines_h + lines_v >= 1)", key=key)
            targets, labels = sim.lines(mechanism, spec.lines_h, spec.lines_v, spec.line_points, xr, yr)
        else:
            targets = sim.random_targets(mechanism, spec.count, xr, yr,
                                         np.random.default_rng([spec.seed, 1]))
    if len(targets) > MAX_POSES:
        raise UserError(f"{len(targets)} targets; at most {MAX_POSES} per data set", key=key)
    return np.asarray(targets, float), labels
