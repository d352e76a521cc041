"""Designs: the nominal dimensions of a mechanism and the settings that go with them.

A :class:`Design` is plain data.  Reading one from a file or a mapping (and
checking it against the mechanism's model of its options) is the job of
:mod:`mechcal.io.designs`; the engine only reads values out of it.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from ..errors import UserError
from . import units as _units


@dataclass(frozen=True)
class Design:
    """Nominal dimensions of a mechanism and the settings that go with them.

    Attributes
    ----------
    nominal : dict of str to float
        Nominal value of each parameter, in the design's own units.
    units : dict
        ``{"length": unit, "angle": unit}`` of the values in ``nominal``.
    options : dict
        Mechanism-specific settings (e.g. ``assembly_mode``), checked and with
        their defaults filled in by the mechanism's options model.
    extras : dict
        Other sections, kept as read: ``pin_plate``, ``manufacturing_errors``, ...
    input_ranges : dict of str to (float, float)
        Travel limits of inputs ``name -> (low, high)`` in the design's units
        (by the input's kind; :attr:`input_range_units` where given); inputs
        not listed are unlimited.
    input_range_units : dict or None
        The units of ``input_ranges`` where they are not ``units`` (kept by
        :meth:`with_nominal` when it gives the nominal values other units).
    source : str
        Where the design came from (a path or ``"<design>"``), for messages.
    """

    nominal: Mapping[str, float]
    units: Mapping[str, str] = field(default_factory=lambda: {"length": "mm", "angle": "rad"})
    options: Mapping[str, Any] = field(default_factory=dict)
    extras: Mapping[str, Any] = field(default_factory=dict)
    input_ranges: Mapping[str, tuple] = field(default_factory=dict)
    source: str = "<design>"
    input_range_units: Mapping[str, str] | None = None

    def values(self, names, kinds, target_units) -> np.ndarray:
        """Nominal values of ``names`` converted to ``target_units``.

        Parameters
        ----------
        names : sequence of str
            Parameter names, in the order wanted.
        kinds : sequence of str
            ``'length'`` or ``'angle'`` for each name.
        target_units : sequence of str
            The unit each value is wanted in.
        """
        missing = [n for n in names if n not in self.nominal]
        if missing:
            raise UserError(f"nominal value missing for {', '.join(missing)}", self.source)
        unknown = [n for n in self.nominal if n not in names]
        if unknown:
            close = difflib.get_close_matches(unknown[0], list(names), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise UserError(f"unknown parameter {unknown[0]!r}{hint}", f"{self.source}: nominal")
        out = np.empty(len(names))
        for i, (n, k, u) in enumerate(zip(names, kinds, target_units)):
            out[i] = self.nominal[n] * _units.factor(self.units[k], u)
        return out

    def with_nominal(self, values: Mapping[str, float], units: Mapping[str, str] | None = None,
                     source: str | None = None) -> "Design":
        """The same design with other nominal values (e.g. the calibrated ones)."""
        from dataclasses import replace

        # The travel limits keep their own units (the kind of each input is the mechanism's to say).
        range_units = self.input_range_units or (dict(self.units) if self.input_ranges else None)
        return replace(self, nominal=dict(values), units=dict(units or self.units),
                       source=source or self.source, input_range_units=range_units)
