"""Quantities with units in settings and flags (``2um``, ``5urad``): parsed, checked, bounded.

What ``mechcal simulate``'s flags and a study's ``simulate:`` block share: a
number with a unit of the expected kind (:func:`parse_quantity`), and for a
noise level or an error amplitude :func:`parse_level`: at least 0 and at most
:data:`MAX_LEVEL`, every level checked, also one the machine has no channel for.
"""

from __future__ import annotations

import math

import numpy as np

from ..core import units as _units
from ..errors import UserError

__all__ = ["parse_quantity", "parse_level", "channel_levels", "MAX_LEVEL"]

#: The largest noise level or unmodelled amplitude (1 sigma): 1 m, 1 rad.  Larger is no measurement.
MAX_LEVEL = {"length": ("m", 1.0), "angle": ("rad", 1.0)}

def parse_quantity(text, kind: str, to_unit: str, where: str) -> float:
    """``'2um'`` -> value in ``to_unit``; a unit is required (zero needs none)."""
    return _units.quantity(text, kind, to_unit, where)


def parse_level(text, kind: str, to_unit: str, where: str) -> float:
    """A noise level or an error amplitude: :func:`parse_quantity`, >= 0 and at most :data:`MAX_LEVEL`."""
    value = parse_quantity(text, kind, to_unit, where)
    unit, most = MAX_LEVEL[kind]
    if not (math.isfinite(value) and 0 <= value <= most * _units.factor(unit, to_unit)):
        raise UserError(f"must be >= 0 and at most {most:g} {unit}, got {text!r}", where)
    return value


def channel_levels(value, names, label):
    """A noise level: a float as given (the streams stay those of before), else one per channel."""
    if isinstance(value, dict):
        unknown = [k for k in value if k not in names]
        if unknown:
            raise UserError(f"{label}: unknown channel {unknown[0]!r} (channels: {', '.join(names)})")
        value = [value.get(n, 0.0) for n in names]
    try:
        arr = np.array(np.nan if isinstance(value, bool) else value, float)
    except (TypeError, ValueError):
        arr = np.array(np.nan)
    if arr.shape not in ((), (len(names),)) or not (np.isfinite(arr).all() and (arr >= 0).all()):
        raise UserError(f"{label}: must be >= 0 (one level, or one per channel: {', '.join(names)}), "
                        f"got {value!r}")
    return float(arr) if arr.ndim == 0 else arr
