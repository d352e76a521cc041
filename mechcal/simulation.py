"""Synthetic measurements from a simulated machine with a known truth.

A true machine is the design plus seeded manufacturing errors (|error| uniform
in the design's ranges, random sign).  It is commanded to target outputs
through its own inverse kinematics; the measured outputs are the targets plus
Gaussian noise, the measured inputs the true inputs plus encoder noise.

Optionally the true machine also has *unmodelled* errors, systematic errors
that the calibration model does not contain (:class:`UnmodelledErrors`: guide
straightness, a periodic drive error, joint play).  Their geometry belongs to
the mechanism plugin (see :func:`simulate`); this module stays generic.

Self-calibration data leave outputs unmeasured (``simulate(..., unmeasured=)``).
Outputs a mechanism lists in ``derived_outputs`` (the reading of an encoder on
a passive joint) are not commanded: targets give them as NaN, and the target
generators here (:func:`pin_plate`, :func:`grid`, ...) work on the others.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, fields
from types import SimpleNamespace

import numpy as np

from ._version import __version__
from .core import targets as _targets
from .core import units as _units
from .core.data import Measurements
from .core.kinematics import solve_true_inputs
from .errors import DomainError, UserError, describe_rows
from .io.quantities import MAX_LEVEL, channel_levels, parse_level, parse_quantity  # noqa: F401

__all__ = ["simulate", "Simulation", "UnmodelledErrors", "manufacturing_errors", "parse_quantity",
           "parse_level", "unmodelled_errors", "check_unmodelled", "solve_true_inputs", "grid", "lines",
           "pin_plate", "random_targets", "MAX_POSES"]

#: The most poses one simulated data set may have (``mechcal simulate``, a study's data sets): 10⁶
#: poses are about 0.4 GB of work for the simulator and the calibration.
MAX_POSES = 1_000_000
#: The shortest pitch of a periodic unmodelled error: 1 um (a finer one is rounding noise over a travel).
MIN_PITCH_UM = 1.0

def unmodelled_errors(texts: dict, length_unit: str, prefix: str = "") -> "UnmodelledErrors":
    """:class:`UnmodelledErrors` from quantities with units (``{"guide_bow": "8um", ...}``).

    Amplitudes by :func:`parse_level`; pitches must be at least :data:`MIN_PITCH_UM` um.
    ``prefix`` names where the keys are (``--`` for flags, ``unmodelled.`` in a study).
    """
    values = {}
    for name, text in texts.items():
        where = f"{prefix}{name.replace('_', '-') if prefix == '--' else name}"
        if name.endswith("_pitch"):
            value = parse_quantity(text, "length", length_unit, where)
            least = MIN_PITCH_UM * _units.factor("um", length_unit)
            if not (math.isfinite(value) and value >= least):
                raise UserError(f"must be at least {MIN_PITCH_UM:g} um (a finer period is rounding noise "
                                f"over the travel), got {text!r}", where)
        else:
            value = parse_level(text, "length", length_unit, where)
        values[name] = value
    return UnmodelledErrors(**values)


def check_unmodelled(mechanism, unmodelled) -> None:
    """The mechanism models every active unmodelled error (its ``unmodelled_supported``)."""
    active = unmodelled.active if unmodelled is not None else ()
    supported = tuple(mechanism.unmodelled_supported)
    missing = [a for a in active if a not in supported]
    if missing:
        raise UserError(f"mechanism {mechanism.name} does not support the unmodelled error "
                        f"{missing[0]!r} (it supports: {', '.join(supported) or 'none'})")


def _commanded(fn):
    """``fn`` of :mod:`mechcal.core.targets` over the commanded outputs, the derived ones NaN."""
    def targets(mechanism, *args):
        derived = tuple(mechanism.derived_outputs)
        cols = [j for j, n in enumerate(mechanism.output_names) if n not in derived]
        view = SimpleNamespace(name=mechanism.name, design=mechanism.design,
                               output_names=tuple(mechanism.output_names[j] for j in cols))
        out = fn(view, *args)
        xy, labels = out if isinstance(out, tuple) else (out, None)
        full = np.full((len(xy), len(mechanism.output_names)), np.nan)
        full[:, cols] = xy
        return full if labels is None else (full, labels)

    return functools.update_wrapper(targets, fn)


pin_plate, grid, lines, random_targets = (_commanded(f) for f in (
    _targets.pin_plate, _targets.grid, _targets.lines, _targets.random_targets))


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


@dataclass(frozen=True)
class UnmodelledErrors:
    """Systematic errors of the true machine that the calibration model lacks.

    All values are in the mechanism's length unit; the amplitudes default to
    zero (no unmodelled error).  What each one means geometrically is up to
    the mechanism plugin (``docs/data.md`` describes the Trijoint 900H's):

    guide_bow : float
        Amplitude of the bow of each linear guide (half a sine over the travel).
    guide_wave, guide_wave_pitch : float
        Amplitude and wavelength of the waviness of each guide.
    drive_error, drive_pitch : float
        Amplitude and pitch of the periodic error between the true carriage
        position and its encoder reading.
    joint_play : float
        Radius of the disc in which a random per-pose displacement lies.
    """

    guide_bow: float = 0.0
    guide_wave: float = 0.0
    guide_wave_pitch: float = 200.0
    drive_error: float = 0.0
    drive_pitch: float = 25.0
    joint_play: float = 0.0

    #: The amplitudes (the other fields are pitches).
    AMPLITUDES = ("guide_bow", "guide_wave", "drive_error", "joint_play")

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
                raise UserError(f"{f.name}: expected a number, got {value!r}")
            value = float(value)
            if f.name in self.AMPLITUDES:
                if not (np.isfinite(value) and value >= 0):
                    raise UserError(f"{f.name}: must be >= 0, got {value!r}")
            elif not (np.isfinite(value) and value > 0):
                raise UserError(f"{f.name}: must be > 0, got {value!r}")
            object.__setattr__(self, f.name, value)

    @property
    def active(self) -> tuple[str, ...]:
        """Names of the non-zero amplitudes."""
        return tuple(a for a in self.AMPLITUDES if getattr(self, a) != 0)

    def as_dict(self) -> dict:
        return {f.name: float(getattr(self, f.name)) for f in fields(self)}

    @classmethod
    def suggested(cls, length_unit: str = "mm") -> "UnmodelledErrors":
        """The levels suggested in ``docs/data.md`` (in ``length_unit``).

        Guide bow 8 um, waviness 1.5 um at 200 mm, drive error 1 um at 25 mm,
        no joint play: on the Trijoint 900H with 2 um probing noise, plain
        Gauss-Newton on the 99-pin plate then leaves about 8-9 um max error on
        held-out poses (see ``docs/data.md``).
        """
        f = _units.factor("um", length_unit)
        return cls(guide_bow=8 * f, guide_wave=1.5 * f, guide_wave_pitch=200e3 * f,
                   drive_error=1 * f, drive_pitch=25e3 * f)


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
    unmodelled : dict or None
        The drawn unmodelled errors of the machine (as the mechanism's
        ``draw_unmodelled`` returns them; also in ``truth['unmodelled']``), or
        None without unmodelled errors.
    play : ndarray (n, q) or None
        The per-pose joint-play displacements, or None.
    """

    data: Measurements
    d_true: np.ndarray
    targets: np.ndarray
    S_true: np.ndarray
    truth: dict
    unmodelled: dict | None = None
    play: np.ndarray | None = None


def simulate(mechanism, targets, *, noise=0.0, encoder_noise=0.0, machine_seed=0, seed=0,
             d_true=None, unmodelled=None, line=None, unmeasured=None, inputs=None) -> Simulation:
    """Simulate measurements of a true machine.

    Parameters
    ----------
    mechanism : Mechanism
    targets : ndarray (n, q)
        Target outputs, mechanism units.  The mechanism's ``derived_outputs``
        (readings the machine is not commanded to) may be NaN: they are
        whatever the true machine reads there (``Simulation.targets`` has them).
    noise, encoder_noise : float, sequence or mapping
        Standard deviation of the output and input measurement noise
        (mechanism units): one for every channel, one per channel, or
        ``{name: sigma}`` (absent channels noise-free).
    machine_seed : int
        Seed of the manufacturing errors (the same seed gives the same machine).
    seed : int
        Seed of the measurement noise.
    d_true : array_like, optional
        Use these true parameters instead of drawing manufacturing errors.
    unmodelled : UnmodelledErrors, optional
        Systematic errors the model lacks.  Their signs and phases are drawn
        from ``machine_seed`` (stream ``[machine_seed, 2]``, so the
        manufacturing errors stay those of the same seed without them), the
        joint play per pose from ``seed`` (stream ``[seed, 2]``, so the noise
        stays the same).  The true inputs that bring the machine with these
        errors to the targets are found by Newton's method; the measured
        inputs are the encoder readings (true positions minus the drive
        error) plus encoder noise.  All zero (or None): exactly the plain
        simulation.
    line : array_like of str (n,), optional
        Line labels of the targets (see :func:`lines`), kept in ``data.line``.
    unmeasured : None, "outputs" or sequence of str
        Outputs the data do not measure (self-calibration; ``"outputs"``:
        all): their columns of ``data.V`` are NaN and ``data.unmeasured``
        names them.  The noise is drawn as without, so the other channels
        are those of the fully measured simulation.
    inputs : array_like (n, r), optional
        Drive the true machine to these inputs instead of sending it to
        targets (``targets`` must then be None): the true outputs are its
        forward kinematics there (with the unmodelled errors, if any: the
        inputs are then the true joint positions, and the measured ones their
        encoder readings plus noise).

    The mechanism provides the geometry of the unmodelled errors: a class
    attribute ``unmodelled_supported`` (names of the amplitudes it models) and
    the methods ``draw_unmodelled(errors, rng) -> dict``,
    ``forward_unmodelled(d, S, machine, play=None) -> V``,
    ``encoder_readings(S, machine) -> S`` and, for joint play,
    ``draw_joint_play(errors, n, rng) -> (n, q)``.

    Raises
    ------
    UserError
        Bad noise levels, an unmodelled error the mechanism does not support,
        line labels of the wrong length.
    DomainError
        A target the true machine cannot reach.
    """
    if unmodelled is not None and not isinstance(unmodelled, UnmodelledErrors):
        raise UserError(f"unmodelled: expected UnmodelledErrors, got {type(unmodelled).__name__}")
    S_given = None
    if inputs is not None:
        S_given = _given_inputs(mechanism, inputs, targets)
        targets = np.full((len(S_given), len(mechanism.output_names)), np.nan)   # all reached
    targets = np.array(targets, float)
    noise = channel_levels(noise, mechanism.output_names, "noise")
    encoder_noise = channel_levels(encoder_noise, mechanism.input_names, "encoder_noise")
    absent = _unmeasured(mechanism, unmeasured)
    derived = tuple(mechanism.derived_outputs)
    if S_given is None and targets.ndim == 2 and targets.shape[1] == len(mechanism.output_names):
        bad = ~np.isfinite(targets) & ~np.isin(mechanism.output_names, derived)
        if bad.any():
            rows, cols = np.nonzero(bad)
            raise UserError(f"target {mechanism.output_names[cols[0]]!r} is not finite in rows "
                            f"{describe_rows(np.unique(rows))} (only {', '.join(derived) or 'none'} "
                            f"may be NaN)")
    active = unmodelled.active if unmodelled is not None else ()
    check_unmodelled(mechanism, unmodelled)
    if line is not None:
        line = np.asarray(line).astype(str)
        if line.shape != (len(targets),):
            raise UserError(f"line: expected {len(targets)} labels, got shape {line.shape}")
    if d_true is None:
        d_true = mechanism.nominal + manufacturing_errors(mechanism, np.random.default_rng(machine_seed))
    d_true = np.asarray(d_true, float)
    machine = play = None
    if active:
        machine = mechanism.draw_unmodelled(unmodelled, np.random.default_rng([int(machine_seed), 2]))
        if unmodelled.joint_play:
            play = mechanism.draw_joint_play(unmodelled, len(targets),
                                             np.random.default_rng([int(seed), 2]))
        S_true = (S_given if S_given is not None
                  else solve_true_inputs(mechanism, d_true, targets, machine, play))
        S_read = mechanism.encoder_readings(S_true, machine)
    else:
        S_true = S_given if S_given is not None else mechanism.inverse(d_true, targets)
        S_read = S_true
    free = ~np.isfinite(targets)
    if free.any():                     # the readings the true machine gives at the targets
        with np.errstate(all="ignore"):
            reached = (mechanism.forward_unmodelled(d_true, S_true, machine, play) if active
                       else mechanism.forward(d_true, S_true))
        targets[free] = reached[free]
        lost = np.flatnonzero(~np.isfinite(targets).all(axis=1))
        if lost.size:
            raise DomainError(f"the true machine has no forward solution at {lost.size} of the given "
                              f"poses (rows {describe_rows(lost)})", lost)
    rng = np.random.default_rng(seed)
    with np.errstate(all="ignore"):
        V_meas = targets + rng.normal(0.0, noise, targets.shape) if np.any(noise) else targets.copy()
        S_meas = (S_read + rng.normal(0.0, encoder_noise, S_true.shape) if np.any(encoder_noise)
                  else S_read.copy())
    for label, values in (("outputs", V_meas), ("inputs", S_meas)):
        if not np.isfinite(values).all():
            raise UserError(f"the simulated {label} are not all finite numbers (a noise level too large "
                            f"for floating point?)")
    V_meas[:, [mechanism.output_names.index(n) for n in absent]] = np.nan
    data = Measurements(S_meas, V_meas, np.arange(len(targets)), mechanism.length_unit,
                        mechanism.angle_unit, "<simulated>", "", line, unmeasured=absent)
    channels = {"outputs": (noise, mechanism.output_names), "inputs": (encoder_noise, mechanism.input_names)}
    truth = {
        "mechanism": mechanism.name,
        "mechcal_version": __version__,
        "units": {"length": mechanism.length_unit, "angle": mechanism.angle_unit},
        "machine_seed": int(machine_seed),
        "noise_seed": int(seed),
        "noise": {key: float(v) if np.ndim(v) == 0 else dict(zip(names, map(float, v)))
                  for key, (v, names) in channels.items()},
        "d_true": {n: float(v) for n, v in zip(mechanism.parameter_names, d_true)},
        "d_nominal": {n: float(v) for n, v in zip(mechanism.parameter_names, mechanism.nominal)},
        "n_poses": int(len(targets)),
    }
    if absent:
        truth["unmeasured"] = list(absent)
    if active:
        truth["unmodelled"] = {
            "units": mechanism.length_unit,
            **unmodelled.as_dict(),
            **machine,
            "machine_stream": "numpy default_rng([machine_seed, 2])",
            "joint_play_stream": "numpy default_rng([noise_seed, 2])" if play is not None else None,
        }
    return Simulation(data, d_true, targets, S_true, truth, machine, play)


def _given_inputs(mechanism, inputs, targets) -> np.ndarray:
    """``inputs`` checked: ``(n, r)``, finite, and no targets beside them."""
    if targets is not None:
        raise UserError("give targets or inputs, not both", key="inputs")
    S = np.array(inputs, float, ndmin=2)
    r = len(mechanism.input_names)
    if S.ndim != 2 or S.shape[1] != r:
        raise UserError(f"expected shape (n, {r}) ({', '.join(mechanism.input_names)}), got "
                        f"{np.shape(inputs)}", key="inputs")
    bad = ~np.isfinite(S)
    if bad.any():
        rows, cols = np.nonzero(bad)
        raise UserError(f"input {mechanism.input_names[cols[0]]!r} is not finite in rows "
                        f"{describe_rows(np.unique(rows))}", key="inputs")
    return S


def _unmeasured(mechanism, unmeasured) -> tuple:
    """The unmeasured outputs in the mechanism's order (``"outputs"``: all of them)."""
    if unmeasured is None:
        return ()
    names = mechanism.output_names
    if isinstance(unmeasured, str):
        if unmeasured != "outputs":
            raise UserError(f"unmeasured: expected 'outputs' or a list of output names, got {unmeasured!r}")
        return tuple(names)
    unknown = [n for n in unmeasured if n not in names]
    if unknown:
        raise UserError(f"unmeasured: unknown output {unknown[0]!r} (outputs: {', '.join(names)})")
    return tuple(n for n in names if n in set(unmeasured))
