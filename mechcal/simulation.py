"""Synthetic measurements from a simulated machine with a known truth.

A true machine is the design plus seeded manufacturing errors (|error| uniform
in the design's ranges, random sign).  It is commanded to target outputs
through its own inverse kinematics; the measured outputs are the targets plus
Gaussian noise, the measured inputs the true inputs plus encoder noise.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from .core import units as _units
from .core.data import Measurements
from .errors import UserError

_QUANTITY = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*([A-Za-z]+)\s*$")


def parse_quantity(text, kind: str, to_unit: str, where: str) -> float:
    """``'2um'`` -> value in ``to_unit``; a unit is required."""
    if isinstance(text, (int, float)) and not isinstance(text, bool) and text == 0:
        return 0.0
    m = _QUANTITY.match(str(text))
    if not m:
        raise UserError(f"expected a number with a {kind} unit (e.g. '2um'), got {text!r}", where)
    unit = _units.check_unit(m.group(2), kind, where)
    return float(m.group(1)) * _units.factor(unit, to_unit)


def manufacturing_errors(mechanism, rng) -> np.ndarray:
    """Seeded errors from the design's ``manufacturing_errors`` ranges (mechanism units).

    The ranges are keyed ``<kind>_<unit>`` (``length_mm: [0.2, 1.0]``, ``angle_rad: [...]``).
    """
    spec = mechanism.design.extras.get("manufacturing_errors")
    where = f"{mechanism.design.source}: manufacturing_errors"
    if not isinstance(spec, dict):
        raise UserError("missing: the design needs ranges to simulate a machine", where)
    ranges = {}
    for key, value in spec.items():
        kind, _, unit = str(key).partition("_")
        if kind not in _units.KINDS:
            raise UserError(f"key {key!r} must be <kind>_<unit>, e.g. length_mm", where)
        _units.check_unit(unit, kind, f"{where}.{key}")
        if not (isinstance(value, (list, tuple)) and len(value) == 2 and 0 <= value[0] <= value[1]):
            raise UserError(f"{key}: expected [low, high] with 0 <= low <= high", where)
        to = mechanism.length_unit if kind == "length" else mechanism.angle_unit
        ranges[kind] = np.array(value, float) * _units.factor(unit, to)
    err = np.zeros(len(mechanism.parameter_names))
    for j, kind in enumerate(mechanism.parameter_kinds):
        lo, hi = ranges.get(kind, (0.0, 0.0))
        err[j] = rng.uniform(lo, hi) * rng.choice((-1.0, 1.0))
    return err


def pin_plate(mechanism) -> np.ndarray:
    """Targets of the design's pin plate (``pin_plate: {nx, ny, x, y}``), row by row."""
    plate = mechanism.design.extras.get("pin_plate")
    if not isinstance(plate, dict):
        raise UserError("the design has no 'pin_plate' section", mechanism.design.source)
    return grid(mechanism, (plate["nx"], plate["ny"]), plate["x"], plate["y"])


def grid(mechanism, n, x_range, y_range) -> np.ndarray:
    """A rectangular ``nx x ny`` grid over the first two outputs, numbered row by row."""
    if len(mechanism.output_names) != 2:
        raise UserError(f"grid targets need a planar mechanism; {mechanism.name} has "
                        f"{len(mechanism.output_names)} outputs")
    nx, ny = (int(v) for v in n)
    xs = np.linspace(*map(float, x_range), nx)
    ys = np.linspace(*map(float, y_range), ny)
    X, Y = np.meshgrid(xs, ys)
    return np.column_stack([X.ravel(), Y.ravel()])


def random_targets(mechanism, n, x_range, y_range, rng) -> np.ndarray:
    """``n`` targets uniform in a rectangle over the first two outputs."""
    if len(mechanism.output_names) != 2:
        raise UserError("random targets need a planar mechanism")
    return np.column_stack([rng.uniform(*x_range, int(n)), rng.uniform(*y_range, int(n))])


@dataclass(frozen=True)
class Simulation:
    """A simulated measurement campaign.

    Attributes
    ----------
    data : Measurements
        Measured inputs and outputs (mechanism units).
    d_true : ndarray (p,)
        The true machine's parameters.
    targets : ndarray (n, q)
        Where the true machine was sent (exactly).
    S_true : ndarray (n, r)
        The true inputs that reach the targets.
    truth : dict
        Everything needed to score a calibration (written beside the data).
    """

    data: Measurements
    d_true: np.ndarray
    targets: np.ndarray
    S_true: np.ndarray
    truth: dict


def simulate(mechanism, targets, *, noise=0.0, encoder_noise=0.0, machine_seed=0, seed=0,
             d_true=None) -> Simulation:
    """Simulate measurements of a true machine.

    Parameters
    ----------
    mechanism : Mechanism
    targets : ndarray (n, q)
        Target outputs, mechanism units.
    noise, encoder_noise : float
        Standard deviation of the output and input measurement noise (mechanism units).
    machine_seed : int
        Seed of the manufacturing errors (the same seed gives the same machine).
    seed : int
        Seed of the measurement noise.
    d_true : array_like, optional
        Use these true parameters instead of drawing manufacturing errors.
    """
    targets = np.asarray(targets, float)
    for label, v in (("noise", noise), ("encoder_noise", encoder_noise)):
        if not (np.isfinite(v) and v >= 0):
            raise UserError(f"{label}: must be >= 0, got {v!r}")
    if d_true is None:
        d_true = mechanism.nominal + manufacturing_errors(mechanism, np.random.default_rng(machine_seed))
    d_true = np.asarray(d_true, float)
    S_true = mechanism.inverse(d_true, targets)
    rng = np.random.default_rng(seed)
    V_meas = targets + rng.normal(0.0, noise, targets.shape) if noise else targets.copy()
    S_meas = S_true + rng.normal(0.0, encoder_noise, S_true.shape) if encoder_noise else S_true.copy()
    data = Measurements(S_meas, V_meas, np.arange(len(targets)), mechanism.length_unit,
                        mechanism.angle_unit, "<simulated>", "")
    from . import __version__

    truth = {
        "mechanism": mechanism.name,
        "mechcal_version": __version__,
        "units": {"length": mechanism.length_unit, "angle": mechanism.angle_unit},
        "machine_seed": int(machine_seed),
        "noise_seed": int(seed),
        "noise": {"outputs": float(noise), "inputs": float(encoder_noise)},
        "d_true": {n: float(v) for n, v in zip(mechanism.parameter_names, d_true)},
        "d_nominal": {n: float(v) for n, v in zip(mechanism.parameter_names, mechanism.nominal)},
        "n_poses": int(len(targets)),
    }
    return Simulation(data, d_true, targets, S_true, truth)
