"""Design files: read, checked against a model of the common keys plus the mechanism's options.

A design file (or mapping) has the keys of :class:`DesignFile` and, at the
top level too, the mechanism's own options, described by the mechanism's
``options_model`` (e.g. the Trijoint's ``assembly_mode``, the hexapod's
``legs``, ``home``, ``workspace``).  Errors name the file, the key and the line.
"""

from __future__ import annotations

import functools
import math
from pathlib import Path
from typing import Annotated, Any, Literal, Mapping

from pydantic import AfterValidator, BeforeValidator, Field, ValidationInfo, create_model, field_validator

from ..core.design import Design
from ..errors import UserError
from . import yamlfile
from .models import Model, show, validate

__all__ = ["load_design", "packaged_design", "option_names", "options_of", "check_options", "FiniteFloat",
           "Range", "ErrorRanges", "InputRanges", "DesignFile", "design_model", "read_input_ranges",
           "check_input_ranges"]


def _finite(value):
    if not math.isfinite(value):
        raise ValueError(f"expected a finite number, got {show(value)}")
    return value


#: A finite number (integers accepted).
FiniteFloat = Annotated[float, AfterValidator(_finite)]


def _pair(value):
    if not (isinstance(value, (list, tuple)) and len(value) == 2):
        raise ValueError(f"expected [low, high], got {show(value)}")
    return list(value)


def _ordered(value):
    if value[0] > value[1]:
        raise ValueError(f"low {value[0]!r} exceeds high {value[1]!r}")
    return value


#: ``[low, high]`` with ``low <= high``.
Range = Annotated[list[FiniteFloat], BeforeValidator(_pair), AfterValidator(_ordered)]


class Units(Model):
    """Units of the values of a design: ``length`` (m, mm, um) and ``angle`` (rad, deg, mrad, urad)."""

    length: Literal["m", "mm", "um"] = "mm"
    angle: Literal["rad", "deg", "mrad", "urad"] = "rad"


class PinPlate(Model):
    """A calibration plate: ``nx`` x ``ny`` pins over ``x`` x ``y`` (row by row)."""

    nx: int = Field(ge=1, le=10_000)
    ny: int = Field(ge=1, le=10_000)
    x: Range
    y: Range


def _error_ranges(value):
    from ..core import units as _units

    if not isinstance(value, Mapping):
        return value
    for key in value:
        kind, _, unit = str(key).partition("_")
        if kind not in _units.KINDS or unit not in _units.KINDS[kind]:
            raise ValueError(f"key {key!r} must be <kind>_<unit>, e.g. length_mm or angle_rad")
    return value


def _non_negative(value):
    if value[0] < 0:
        raise ValueError(f"ranges of |error| must be >= 0, got {value!r}")
    return value


#: ``{<kind>_<unit>: [low, high]}``: ranges of |manufacturing error| for the simulator.
ErrorRanges = Annotated[dict[str, Annotated[Range, AfterValidator(_non_negative)]],
                        BeforeValidator(_error_ranges)]


def _travel(value):
    if not value[0] < value[1]:
        raise ValueError(f"expected [low, high] with low < high, got {show(value)}")
    return value


#: ``{input: [low, high]}``: travel limits of inputs, in the design's unit of each input's kind.
InputRanges = dict[str, Annotated[list[FiniteFloat], BeforeValidator(_pair), AfterValidator(_travel)]]


class DesignFile(Model):
    """The keys every design file may have (a mechanism adds its options)."""

    description: str | None = None
    units: Units = Field(default_factory=Units)
    parameters: list[str] | None = None
    nominal: dict[str, FiniteFloat] = Field(min_length=1)
    inputs: list[str] | None = None
    outputs: list[str] | None = None
    pin_plate: PinPlate | None = None
    manufacturing_errors: ErrorRanges | None = None
    input_ranges: InputRanges | None = None

    @field_validator("nominal")
    @classmethod
    def _declared_parameters(cls, nominal, info: ValidationInfo):
        declared = info.data.get("parameters")
        if declared is None or list(declared) == list(nominal):
            return nominal
        lacking = [n for n in declared if n not in nominal]
        extra = [n for n in nominal if n not in declared]
        if lacking:
            raise ValueError(f"the value of {lacking[0]!r} is missing ('parameters' lists it)")
        if extra:
            raise ValueError(f"unknown parameter {extra[0]!r}: not in the list 'parameters'")
        first = next(i for i, (a, b) in enumerate(zip(declared, nominal)) if a != b)
        raise ValueError(f"the keys are not in the order of 'parameters' (position {first + 1}: "
                         f"{list(nominal)[first]!r}, 'parameters' has {declared[first]!r})")


COMMON_KEYS = tuple(DesignFile.model_fields)


def option_names(cls) -> tuple[str, ...]:
    """The design options a mechanism class declares (the fields of its ``options_model``)."""
    model = cls.options_model
    return tuple(model.model_fields) if model is not None else ()


@functools.cache
def design_model(cls):
    """The model of a design file for mechanism class ``cls``: common keys plus its options."""
    model = cls.options_model
    if model is None:
        return DesignFile
    clash = set(model.model_fields) & set(COMMON_KEYS)
    if clash:
        raise TypeError(f"{cls.__name__}.options_model: option {sorted(clash)[0]!r} is a "
                        f"common design key")
    fields = {k: (f.annotation, f) for k, f in model.model_fields.items()}
    return create_model(f"{cls.__name__}Design", __base__=DesignFile, **fields)


def load_design(source, cls=None, options=None) -> Design:
    """A :class:`Design` from a YAML file, a mapping or a Design, checked for mechanism ``cls``.

    A mechanism with its own design format (``cls.read_design``, e.g. a URDF)
    reads a file itself.

    Parameters
    ----------
    source : str, Path, mapping or Design
        The design file, or its content already parsed.
    cls : Mechanism class, optional
        Whose options the design may (and, with defaults, does) carry.
    options : mapping, optional
        The options given beside the file (what ``cls.read_design`` may need
        to read it); merged and checked afterwards by :func:`check_options`.

    Raises
    ------
    UserError
        The file is missing or not valid YAML, a key is unknown or given
        twice, a value is not a finite number, a unit or option is bad.
    """
    if isinstance(source, Design):
        return source
    model = design_model(cls) if cls is not None else DesignFile
    if isinstance(source, Mapping):
        raw, where, doc = dict(source), "<design>", None
    else:
        own = cls.read_design(Path(source), dict(options or {})) if cls is not None else None
        if own is not None:
            return own
        doc = yamlfile.load_file(Path(source), "design file")
        raw, where = doc.data, str(source)
    if not isinstance(raw, Mapping):
        raise UserError("a design file must be a mapping of keys to values", where)
    if "nominal" not in raw and cls is not None:
        raw = _over_packaged(raw, cls, where, doc)
    checked = validate(model, raw, where, document=doc)
    dumped = checked.model_dump()
    options = {k: dumped[k] for k in option_names(cls)} if cls is not None else {}
    extras = {k: dumped[k] for k in ("pin_plate", "manufacturing_errors", "description", "parameters",
                                     "inputs", "outputs") if dumped.get(k) is not None}
    ranges = {k: (float(lo), float(hi)) for k, (lo, hi) in (checked.input_ranges or {}).items()}
    return Design(nominal=dict(checked.nominal), units=dict(dumped["units"]), options=options,
                  extras=extras, input_ranges=ranges, source=where)


def _over_packaged(raw, cls, where, doc) -> dict:
    """A design without ``nominal``: its keys over the mechanism's packaged design (options only, say).

    The packaged design's nominal values (in its units), sections and options
    apply where the file gives none; ``units``, which would change what the
    packaged values mean, must then be the packaged design's.
    """
    from ..core.mechanism import Mechanism

    own = getattr(cls.default_design, "__func__", None)
    if own is None or own is Mechanism.default_design.__func__:
        return raw                     # no packaged design: 'nominal' stays required
    base = cls.default_design()
    units = raw.get("units")
    if isinstance(units, Mapping) and {**dict(base.units), **dict(units)} != dict(base.units):
        raise UserError(f"a design without 'nominal' takes the values of {cls.name}'s packaged design "
                        f"(units {base.units['length']}, {base.units['angle']}): other units need the "
                        f"nominal values in them", where, key="units",
                        line=doc.line(["units"]) if doc is not None else None)
    merged = {"units": dict(base.units), "nominal": dict(base.nominal), **dict(base.options)}
    merged.update({k: v for k, v in base.extras.items() if k != "description"})
    if base.input_ranges:
        merged["input_ranges"] = {k: list(v) for k, v in base.input_ranges.items()}
    merged.update(raw)
    return merged


class _RangesRecord(Model):
    input_ranges: InputRanges = Field(default_factory=dict)
    input_range_units: Units | None = None


def read_input_ranges(record, where: str) -> tuple[dict, dict | None]:
    """``({input: (low, high)}, units or None)`` of a design record (results.nc's ``design``), checked
    as a design file's ``input_ranges`` is (the record's other keys are not looked at)."""
    raw = {k: record[k] for k in ("input_ranges", "input_range_units") if record.get(k) is not None}
    checked = validate(_RangesRecord, raw, where, prefix=("design",))
    ranges = {k: (float(lo), float(hi)) for k, (lo, hi) in checked.input_ranges.items()}
    units = None if checked.input_range_units is None else checked.input_range_units.model_dump()
    return ranges, units


def check_input_ranges(mechanism) -> None:
    """The design's ``input_ranges`` name inputs of the mechanism as built (UserError naming key, line).

    Checked on the built mechanism: its inputs may depend on the design's
    options (a hexapod's seventh leg, an arm's joints).
    """
    design = mechanism.design
    ranges = design.input_ranges or {}
    names = list(mechanism.input_names)
    for name in ranges:
        if name not in names:
            import difflib

            close = difflib.get_close_matches(str(name), names, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise UserError(f"unknown input {name!r}{hint}; the inputs of {mechanism.name}: "
                            f"{', '.join(names)}", design.source, key=f"input_ranges.{name}",
                            line=_line_in(design.source, ["input_ranges", name]))


def _line_in(source, path):
    """The line of ``path`` in the design file ``source`` (None where it is not a readable file)."""
    try:
        if not Path(source).is_file():
            return None
        return yamlfile.load_file(Path(source), "design file").line(path)
    except (OSError, ValueError, UserError):
        return None


def check_options(cls, design: Design, options: Mapping[str, Any]) -> Design:
    """``design`` with the keyword ``options`` merged in, checked by the mechanism's model."""
    if not options:
        return design
    names = option_names(cls)
    unknown = [k for k in options if k not in names]
    if unknown:
        raise UserError(f"unknown option {unknown[0]!r} for {cls.name} "
                        f"(options: {', '.join(names) or 'none'})")
    merged = {**design.options, **options}
    try:
        checked = validate(cls.options_model, merged, design.source)
    except UserError as exc:
        if str(exc.key or "").split(".")[0] in options:      # a keyword option, not the design file's
            raise exc._copy(where=None, line=None, key=f"options.{exc.key}") from None
        raise
    from dataclasses import replace

    return replace(design, options=checked.model_dump())


def options_of(cls, design: Design):
    """The design's options as an instance of the mechanism's ``options_model`` (defaults filled).

    What a mechanism's ``__init__`` reads its options from: a design built by
    hand in Python is checked here like one read from a file.
    """
    model = cls.options_model
    if model is None:
        return None
    return validate(model, dict(design.options), design.source)


@functools.cache
def _packaged(package: str, resource: str, cls) -> Design:
    from importlib import resources

    ref = resources.files(package).joinpath(*resource.split("/"))
    with resources.as_file(ref) as path:
        return load_design(path, cls)


def packaged_design(package: str, resource: str, cls=None) -> Design:
    """A design file shipped inside a Python package (a plugin's default design), read once.

    Parameters
    ----------
    package : str
        The package, e.g. ``"mechcal.mechanisms"``.
    resource : str
        Path of the file inside it, e.g. ``"designs/trijoint_900h.yaml"``.
    cls : Mechanism class, optional
        The mechanism whose options the design carries.
    """
    return _packaged(package, resource, cls)
