"""Designs: the nominal dimensions of a mechanism and its options, read from YAML."""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import yaml

from ..errors import UserError
from . import units as _units

#: Keys every design file may have; a mechanism adds its own options.
COMMON_KEYS = (
    "units", "parameters", "nominal", "inputs", "outputs",
    "pin_plate", "manufacturing_errors", "description",
)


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
        Mechanism-specific settings (e.g. ``assembly_mode``).
    extras : dict
        Other sections, kept as read: ``pin_plate``, ``manufacturing_errors``, ...
    source : str
        Where the design came from (a path or ``"<dict>"``), for messages.
    """

    nominal: Mapping[str, float]
    units: Mapping[str, str] = field(default_factory=lambda: {"length": "mm", "angle": "rad"})
    options: Mapping[str, Any] = field(default_factory=dict)
    extras: Mapping[str, Any] = field(default_factory=dict)
    source: str = "<dict>"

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
            raise UserError(
                f"unknown parameter {unknown[0]!r}{_suggest(unknown[0], names)}",
                f"{self.source}: nominal",
            )
        out = np.empty(len(names))
        for i, (n, k, u) in enumerate(zip(names, kinds, target_units)):
            out[i] = self.nominal[n] * _units.factor(self.units[k], u)
        return out


def _suggest(word: str, choices) -> str:
    close = difflib.get_close_matches(word, list(choices), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def load_design(source, option_names=()) -> Design:
    """Read a design from a YAML file or a mapping.

    Parameters
    ----------
    source : str, Path or mapping
        The design file, or its content already parsed.
    option_names : sequence of str
        The mechanism-specific keys the design may have besides the common ones.

    Raises
    ------
    UserError
        The file is missing or not valid YAML, a key is unknown, a value is not
        a finite number, or a unit is unknown.
    """
    if isinstance(source, Mapping):
        raw, where = dict(source), "<design>"
    else:
        path = Path(source)
        where = str(path)
        if not path.is_file():
            raise UserError("design file not found", where)
        try:
            raw = yaml.safe_load(path.read_text())
        except yaml.YAMLError as exc:
            mark = getattr(exc, "problem_mark", None)
            pos = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
            raise UserError(f"not valid YAML{pos}", where) from None
    if not isinstance(raw, Mapping):
        raise UserError("a design file must be a mapping of keys to values", where)
    allowed = set(COMMON_KEYS) | set(option_names)
    for key in raw:
        if key not in allowed:
            raise UserError(f"unknown key {key!r}{_suggest(str(key), allowed)}", where)
    nominal = raw.get("nominal")
    if not isinstance(nominal, Mapping) or not nominal:
        raise UserError("'nominal' must map each parameter name to its value", where)
    values = {}
    for name, value in nominal.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise UserError(f"nominal value must be a finite number, got {value!r}",
                            f"{where}: nominal.{name}")
        values[str(name)] = float(value)
    declared = raw.get("parameters")
    if declared is not None and list(declared) != list(values):
        raise UserError("'parameters' and the keys of 'nominal' differ", where)
    units = {"length": "mm", "angle": "rad"}
    given_units = raw.get("units") or {}
    if not isinstance(given_units, Mapping):
        raise UserError("'units' must be a mapping like {length: mm, angle: rad}", where)
    for kind, unit in given_units.items():
        if kind not in _units.KINDS:
            raise UserError(f"unknown unit kind {kind!r} (use length, angle)", f"{where}: units")
        units[kind] = _units.check_unit(str(unit), kind, f"{where}: units.{kind}")
    options = {k: raw[k] for k in option_names if k in raw}
    extras = {k: raw[k] for k in raw if k not in option_names and k not in ("nominal", "units")}
    return Design(nominal=values, units=units, options=options, extras=extras, source=where)


def packaged_design(package: str, resource: str, option_names=()) -> Design:
    """A design file shipped inside a Python package (a plugin's default design).

    Parameters
    ----------
    package : str
        The package, e.g. ``"mechcal.mechanisms"``.
    resource : str
        Path of the file inside it, e.g. ``"designs/trijoint_900h.yaml"``.
    option_names : sequence of str
        The mechanism's options (see :func:`load_design`).
    """
    from importlib import resources

    ref = resources.files(package).joinpath(*resource.split("/"))
    with resources.as_file(ref) as path:
        return load_design(path, option_names)
