"""Which parameters are free, and the measurement weights, checked against a mechanism.

The rules for names and values that need the mechanism (so no settings model
can check them alone) live here once; the Python API and the pipeline locate
the messages in their own terms (a keyword, a file and key).
"""

from __future__ import annotations

import difflib

import numpy as np

from ..errors import UserError
from . import units as _units

#: The smallest standard deviation accepted, relative to the unit (1e-300 would overflow 1/sigma^2).
SIGMA_FLOOR = 1e-12


def resolve_free(mechanism, free=None, fixed=None) -> np.ndarray:
    """Boolean mask ``(p,)`` of the free parameters.

    Parameters
    ----------
    free : None, 'all', list of names, or bool mask (p,)
        The candidates (default: all parameters).
    fixed : list of str, optional
        Names to keep at their start values.
    """
    names = list(mechanism.parameter_names)
    if isinstance(free, str):
        if free != "all":
            raise UserError(f"expected 'all', 'identifiable' or a list of parameter names, got {free!r}",
                            key="free")
        free = None
    if free is not None and np.asarray(free).dtype == bool:
        mask = np.asarray(free, bool).copy()
        if mask.shape != (len(names),):
            raise UserError(f"expected {len(names)} booleans, got shape {mask.shape}", key="free")
        free = None
    else:
        mask = np.ones(len(names), bool) if free is None else np.zeros(len(names), bool)
    for label, group, value in (("free", free, True), ("fixed", fixed, False)):
        seen = set()
        for n in group or ():
            if n in seen:
                raise UserError(f"{n!r} is listed twice", key=label)
            seen.add(n)
            if n not in names:
                close = difflib.get_close_matches(str(n), names, n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                raise UserError(f"unknown parameter {n!r}{hint}; {mechanism.name} has "
                                f"{', '.join(names)}", key=label)
            mask[names.index(n)] = value
    if not mask.any():
        raise UserError("no parameter is free to calibrate", key="free")
    return mask


def resolve_holds(mechanism, hold, free) -> np.ndarray:
    """The mask of the parameters ``hold`` names (a gauge's), checked against the ``free`` mask: each
    one free, and not all of them (raises :class:`~mechcal.errors.UserError` keyed ``gauge.hold``)."""
    try:
        held = resolve_free(mechanism, list(hold), None)
    except UserError as exc:            # the names are the gauge block's, not parameters.free's
        raise exc._copy(key="gauge.hold") from None
    if (held & ~free).any():
        name = mechanism.parameter_names[int(np.flatnonzero(held & ~free)[0])]
        raise UserError(f"{name!r} is fixed already", key="gauge.hold")
    if not (free & ~held).any():
        raise UserError("holds every free parameter: none is left to calibrate", key="gauge.hold")
    return held


def channel_kinds(mechanism) -> dict:
    """Kind of every input and output channel, by name."""
    return dict(zip(mechanism.input_names + mechanism.output_names,
                    mechanism.input_kinds + mechanism.output_kinds))


def check_sigma(mechanism, sigma) -> dict:
    """``sigma`` as ``{channel: float}``, every name a channel and every value usable.

    A standard deviation is a finite number >= 0: zero says the channel is
    known exactly (the default of inputs); a positive value must be at least
    ``SIGMA_FLOOR`` (smaller ones overflow the weights).  Whether the weights
    of a problem are regular (an explicit mechanism needs every output
    weighted) is checked with the problem.
    """
    if sigma is None:
        return None
    if not isinstance(sigma, dict):
        raise UserError("expected a mapping of channel name to standard deviation", key="sigma")
    kinds = channel_kinds(mechanism)
    out = {}
    for name, value in sigma.items():
        if name not in kinds:
            raise UserError(f"unknown channel {name!r} (channels: {', '.join(kinds)})", key=f"sigma.{name}")
        ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
        if not (ok and np.isfinite(value) and (value == 0 or value >= SIGMA_FLOOR)):
            raise UserError(f"must be 0 (known exactly) or a finite number >= {SIGMA_FLOOR:g} (a "
                            f"standard deviation), got {value!r}", key=f"sigma.{name}")
        out[name] = float(value)
    sigma_vectors(mechanism, out)
    return out


def sigma_vectors(mechanism, sigma, unmeasured=()) -> tuple[np.ndarray, np.ndarray]:
    """Standard deviations of the outputs and inputs (defaults 1 and 0), if they weight every pose.

    The one rule of regular weights: an explicit mechanism's residual is its
    outputs (``f = V - g(d, S)``), so with exact inputs every measured output
    needs a positive standard deviation; an implicit one needs at least as
    many uncertain measured channels as constraints not absorbed by the
    ``unmeasured`` outputs, or ``cov(f)`` is singular at every pose.
    """
    sv = np.array([sigma.get(n, 1.0) for n in mechanism.output_names], dtype=float)
    ss = np.array([sigma.get(n, 0.0) for n in mechanism.input_names], dtype=float)
    measured = np.array([n not in unmeasured for n in mechanism.output_names])
    if mechanism.explicit and not ss.any():
        zero = [n for n, v, m in zip(mechanism.output_names, sv, measured) if v <= 0 and m]
        if zero:
            raise UserError(f"0 leaves the residuals of {zero[0]!r} without a weight (with exact "
                            f"inputs every output needs a positive standard deviation)",
                            key=f"sigma.{zero[0]}")
        return sv, ss
    positive = int((sv[measured] > 0).sum() + (ss > 0).sum())
    needed = len(mechanism.constraint_names) - int((~measured).sum())
    if positive < needed:
        raise UserError(f"{positive} measured channel(s) with a positive standard deviation for "
                        f"{needed} constraints: the residuals' covariance would be singular at every "
                        f"pose", key="sigma")
    return sv, ss


def sigma_in_mechanism_units(mechanism, sigma, data):
    """``sigma`` per channel in the data's units -> the mechanism's units (checked)."""
    sigma = check_sigma(mechanism, sigma)
    if sigma is None:
        return None
    kinds = channel_kinds(mechanism)
    out = {}
    for name, value in sigma.items():
        unit_from = data.length_unit if kinds[name] == "length" else data.angle_unit
        unit_to = mechanism.length_unit if kinds[name] == "length" else mechanism.angle_unit
        out[name] = value * _units.factor(unit_from, unit_to)
    return out
