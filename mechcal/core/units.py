"""Units of lengths and angles, and conversion between them.

Every quantity in mechcal has a unit of one of two kinds, ``length`` or
``angle``.  Mechanisms state the unit of each parameter and channel; data and
reports state theirs; conversion goes through these tables.
"""

from __future__ import annotations

import math
import re

from ..errors import UserError

#: Size of each unit in the SI unit of its kind (m, rad).
LENGTH_UNITS = {"m": 1.0, "mm": 1e-3, "um": 1e-6}
ANGLE_UNITS = {"rad": 1.0, "deg": math.pi / 180.0, "mrad": 1e-3, "urad": 1e-6}
KINDS = {"length": LENGTH_UNITS, "angle": ANGLE_UNITS}
SI = {"length": "m", "angle": "rad"}


def kind_of(unit: str) -> str:
    """Return ``'length'`` or ``'angle'`` for a unit name."""
    for kind, table in KINDS.items():
        if unit in table:
            return kind
    known = ", ".join(sorted(LENGTH_UNITS) + sorted(ANGLE_UNITS))
    raise UserError(f"unknown unit {unit!r} (known: {known})")


_SIZE = {u: (k, size) for k, table in KINDS.items() for u, size in table.items()}


def factor(from_unit: str, to_unit: str) -> float:
    """Multiply a value in ``from_unit`` by this to get it in ``to_unit``."""
    a, b = _SIZE.get(from_unit), _SIZE.get(to_unit)
    if a is not None and b is not None and a[0] == b[0]:
        return a[1] / b[1]
    k_from, k_to = kind_of(from_unit), kind_of(to_unit)
    if k_from != k_to:
        raise UserError(f"cannot convert {from_unit!r} ({k_from}) to {to_unit!r} ({k_to})")
    table = KINDS[k_from]
    return table[from_unit] / table[to_unit]


def check_unit(unit: str, kind: str, where: str | None = None) -> str:
    """Check that ``unit`` names a unit of ``kind``; return it."""
    table = KINDS[kind]
    if unit not in table:
        article = "an" if kind[0] in "aeiou" else "a"
        raise UserError(f"{unit!r} is not {article} {kind} unit (use one of: {', '.join(table)})", where)
    return unit


_QUANTITY = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*([A-Za-z]+)\s*$")


def quantity(value, kind: str, to_unit: str, where: str | None = None, unit_required: bool = True) -> float:
    """``'2um'`` (or ``0``; a plain number where ``unit_required`` is false) as a value in ``to_unit``."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        if value == 0 or not unit_required:
            return float(value)
    elif str(value).strip() in ("0", "0.0"):
        return 0.0          # zero needs no unit
    m = _QUANTITY.match(str(value))
    if not m:
        example = "'2um'" if kind == "length" else "'0.5deg'"
        raise UserError(f"expected a number with a {kind} unit (e.g. {example}), got {value!r}", where)
    unit = check_unit(m.group(2), kind, where)
    return float(m.group(1)) * factor(unit, to_unit)


def small_length(value: float, unit: str) -> str:
    """A length for people: µm below a millimetre, else mm (``'1.29 µm'``, ``'1.25 mm'``)."""
    um = value * factor(unit, "um")
    return f"{um:.3g} µm" if abs(um) < 1000 else f"{um / 1000:.4g} mm"


#: One second of arc in radians.
ARCSEC = math.pi / (180.0 * 3600.0)


def small_angle(value: float, unit: str, style: str = "urad") -> str:
    """An angle for people: ``'3.56 µrad'`` (below a milliradian, else mrad, else deg),
    or with ``style="arcsec"`` ``'0.735″'`` (below a degree, else deg)."""
    rad = value * factor(unit, "rad")
    if style == "arcsec":
        sec = rad / ARCSEC
        return f"{sec:.3g}″" if abs(sec) < 3600 else f"{math.degrees(rad):.4g}°"
    if style != "urad":
        raise ValueError(f"style must be 'urad' or 'arcsec', not {style!r}")
    urad = rad * 1e6
    if abs(urad) < 1000:
        return f"{urad:.3g} µrad"
    return f"{urad / 1000:.4g} mrad" if abs(urad) < 1e6 else f"{math.degrees(rad):.4g}°"


def small_error(value: float, unit: str) -> str:
    """:func:`small_length` or :func:`small_angle`, by the kind of ``unit``."""
    return small_length(value, unit) if kind_of(unit) == "length" else small_angle(value, unit)
