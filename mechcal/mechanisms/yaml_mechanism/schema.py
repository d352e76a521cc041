"""Mechanism files: their structure as models, their names and expressions checked.

:func:`read_mechanism_file` reads a file through mechcal's YAML front end,
checks its sections against :class:`MechanismFileModel` (errors name the
file, the key and the line), checks every declared name with the one name
validator of :mod:`mechcal.core.names`, and every expression with the
whitelist of :mod:`.expressions`.  No sympy is involved: a warm start (the
generated code in the cache) reads and checks the file without it.
"""

from __future__ import annotations

import ast
import difflib
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Union

from pydantic import BeforeValidator, Field, model_validator

from ...core import units as _units
from ...core.names import QUANTITY_KINDS, name_problem
from ...errors import UserError
from ...io import yamlfile
from ...io.designs import ErrorRanges, FiniteFloat, PinPlate
from ...io.models import Model, show, validate
from .expressions import parse_expression

#: Bump when the meaning of a file changes (hashed into the code-cache key).
FORMAT_VERSION = "1"
REQUIRED = ("name", "parameters", "inputs", "outputs", "constraints")


def _kind(value):
    if value not in QUANTITY_KINDS:
        close = difflib.get_close_matches(str(value), QUANTITY_KINDS, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ValueError(f"unknown kind {show(value)}{hint}; use length or angle")
    return value


def _identifier(value):
    if not isinstance(value, str) or not value.isidentifier():
        raise ValueError(f"expected an identifier (letters, digits, _), got {show(value)}")
    return value


def _unit_of(kind):
    def check(value):
        if value not in _units.KINDS[kind]:
            raise ValueError(f"{show(value)} is not a {kind} unit (use one of: "
                             f"{', '.join(_units.KINDS[kind])})")
        return value
    return check


Kind = Annotated[str, BeforeValidator(_kind)]
#: An expression: text, or a number (a bool is refused by the expression check).
Text = Union[str, int, float, bool, None]


class FileUnits(Model):
    length: Annotated[str, BeforeValidator(_unit_of("length"))] = "mm"
    angle: Annotated[str, BeforeValidator(_unit_of("angle"))] = "rad"


class ParameterSpec(Model):
    value: FiniteFloat
    kind: Kind
    description: str | None = None


#: An option's value: an integer stays an integer (it may be an exponent).
OptionValue = Union[int, FiniteFloat]


class OptionSpec(Model):
    default: OptionValue
    choices: list[OptionValue] | None = Field(None, min_length=1)
    description: str | None = None

    @model_validator(mode="after")
    def _default_is_a_choice(self):
        if self.choices is not None and self.default not in self.choices:
            raise ValueError(f"default {self.default!r} is not one of the choices {self.choices}")
        return self


class ConstraintSpec(Model):
    expr: Text
    kind: Kind | None = None


class Bound(Model):
    expr: Text
    low: float = -math.inf
    high: float = math.inf

    @model_validator(mode="after")
    def _ordered(self):
        if not ("low" in self.model_fields_set or "high" in self.model_fields_set):
            raise ValueError("give low, high or both")
        if math.isnan(self.low) or math.isnan(self.high) or not self.low <= self.high:
            raise ValueError(f"low {self.low!r} is above high {self.high!r}")
        return self


class MechanismFileModel(Model):
    """The sections of a mechanism file (docs/mechanisms.md, "Mechanisms written in YAML")."""

    name: Annotated[str, BeforeValidator(_identifier)]
    description: str = ""
    units: FileUnits = Field(default_factory=FileUnits)
    parameters: dict[str, ParameterSpec] = Field(min_length=1)
    inputs: dict[str, Kind] = Field(min_length=1)
    outputs: dict[str, Kind] | None = None
    options: dict[str, Union[OptionSpec, OptionValue]] | None = None
    intermediates: dict[str, Text] | None = None
    constraints: dict[str, Union[ConstraintSpec, Text]] = Field(min_length=1)
    forward: dict[str, Text] | None = None
    domain: list[Bound] | None = None
    initial_inputs: dict[str, FiniteFloat] | None = None
    initial_outputs: dict[str, FiniteFloat] | None = None
    pin_plate: PinPlate | None = None
    manufacturing_errors: ErrorRanges | None = None


SECTIONS = tuple(MechanismFileModel.model_fields)


@dataclass(frozen=True)
class MechanismFile:
    """A checked mechanism file (no sympy involved).

    Attributes
    ----------
    source : str
        The path, for messages.
    parameters : dict of str to (float, str)
        Nominal value (in the file's units) and kind of each parameter, in order.
    inputs, outputs : dict of str to str
        Kind of each input and output, in order.
    options : dict of str to (number, tuple or None)
        Default value and allowed values of each option.
    intermediates : tuple of (str, Expr)
    constraints : tuple of (str, str, Expr)
        Name, kind and expression of each constraint.
    forward : tuple of Expr or None
        One per output, in order.
    domain : tuple of (Expr, float, float)
    initial_inputs, initial_outputs : tuple of float or None
    extras : dict
        ``pin_plate``, ``manufacturing_errors`` and ``description``, as read.
    canonical : str
        The meaning of the expressions as text (hashed into the code-cache key).
    """

    source: str
    name: str
    description: str
    length_unit: str
    angle_unit: str
    parameters: dict
    inputs: dict
    outputs: dict
    options: dict
    intermediates: tuple
    constraints: tuple
    forward: tuple | None
    domain: tuple
    initial_inputs: tuple | None
    initial_outputs: tuple | None
    extras: dict
    canonical: str


def read_mechanism_file(path) -> MechanismFile:
    """Read and check a mechanism file; raise a one-line :class:`UserError` on the first problem."""
    doc = yamlfile.load_file(Path(path), "mechanism file")
    return _Reader(doc).read()


class _Reader:
    """The checks that need more than one section: names, scopes, expressions."""

    def __init__(self, doc):
        self.doc = doc
        self.where = doc.source

    def fail(self, message, path=()):
        line = self.doc.line(path) if path else None
        raise UserError(message, self.where, key=".".join(str(p) for p in path) or None, line=line)

    def _sections(self):
        raw = self.doc.data
        if not isinstance(raw, dict):
            self.fail("a mechanism file must be a mapping of sections (name, parameters, inputs, "
                      "outputs, constraints, ...)")
        for key in raw:
            if key not in SECTIONS:
                close = difflib.get_close_matches(str(key), SECTIONS, n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                raise UserError(f"unknown section {key!r}{hint}; known: {', '.join(SECTIONS)}",
                                self.where, line=self.doc.line([key]))
        for key in REQUIRED:
            if key not in raw:
                self.fail(f"required section {key!r} missing (required: {', '.join(REQUIRED)})")
        return validate(MechanismFileModel, raw, self.where, document=self.doc)

    def declare(self, name, group, section, taken):
        path = [section, name]
        problem = name_problem(name, group, expressions=True)
        if problem:
            self.fail(problem, path)
        if name in taken:
            self.fail(f"duplicate name {name!r}: already declared in {taken[name]}", path)
        taken[name] = section

    def expression(self, value, path, scope, later=frozenset(), sizes=None):
        key = ".".join(str(p) for p in path)
        return parse_expression(self.doc, value, key, path, scope, later, sizes)

    def read(self) -> MechanismFile:
        m = self._sections()
        taken: dict[str, str] = {}
        for section, group, names in (("parameters", "parameter", m.parameters),
                                      ("inputs", "input", m.inputs),
                                      ("outputs", "output", m.outputs or {}),
                                      ("options", "option", m.options or {})):
            for name in names:
                self.declare(name, group, section, taken)
        outputs = dict(m.outputs or {})
        options = {}
        for name, spec in (m.options or {}).items():
            if isinstance(spec, OptionSpec):
                options[name] = (spec.default, None if spec.choices is None else tuple(spec.choices))
            else:
                options[name] = (spec, None)

        scope = {n: frozenset([n]) for n in (*m.parameters, *m.inputs, *outputs, *options)}
        sizes: dict[str, int] = {}
        inter_raw = m.intermediates or {}
        later = set(inter_raw)
        intermediates = []
        for name, text in inter_raw.items():
            self.declare(name, "intermediate", "intermediates", taken)
            later.discard(name)
            expr = self.expression(text, ["intermediates", name], scope, later | {name}, sizes)
            scope[name], sizes[name] = expr.deps, expr.size
            intermediates.append((name, expr))

        constraints = []
        for name, spec in m.constraints.items():
            problem = name_problem(name, "constraint")
            if problem:
                self.fail(problem, ["constraints", name])
            kind, path, text = outputs.get(name, "length"), ["constraints", name], spec
            if isinstance(spec, ConstraintSpec):
                kind, path, text = spec.kind or kind, ["constraints", name, "expr"], spec.expr
            constraints.append((name, kind, self.expression(text, path, scope, sizes=sizes)))

        forward = None
        if m.forward is not None:
            if list(m.forward) != list(outputs):
                missing = [n for n in outputs if n not in m.forward]
                extra = [n for n in m.forward if n not in outputs]
                detail = (f"missing {', '.join(missing)}" if missing else
                          f"not an output: {', '.join(extra)}" if extra else "in another order")
                self.fail(f"must give each output, in the order of 'outputs' ({', '.join(outputs)}): "
                          f"{detail}", ["forward"])
            forward = []
            for name in outputs:
                expr = self.expression(m.forward[name], ["forward", name], scope, sizes=sizes)
                used = sorted(expr.deps & set(outputs))
                if used:
                    self.fail(f"uses the output {used[0]!r} (directly or through an intermediate); "
                              f"forward kinematics may use parameters, inputs and options only",
                              ["forward", name])
                forward.append(expr)
            forward = tuple(forward)

        domain = tuple((self.expression(b.expr, ["domain", j, "expr"], scope, sizes=sizes), b.low, b.high)
                       for j, b in enumerate(m.domain or ()))
        initial = {}
        for section, names in (("initial_inputs", m.inputs), ("initial_outputs", outputs)):
            given = getattr(m, section)
            if given is not None and set(given) != set(names):
                self.fail(f"must give a number for each of {', '.join(names)}", [section])
            initial[section] = None if given is None else tuple(float(given[n]) for n in names)

        dumped = m.model_dump()
        extras = {k: dumped[k] for k in ("pin_plate", "manufacturing_errors") if dumped.get(k) is not None}
        if m.description:
            extras["description"] = m.description
        canonical = json.dumps({
            "format": FORMAT_VERSION,
            "parameters": [[n, p.kind] for n, p in m.parameters.items()],
            "inputs": list(m.inputs.items()), "outputs": list(outputs.items()),
            "options": list(options),
            "intermediates": [[n, ast.dump(e.tree)] for n, e in intermediates],
            "constraints": [[n, k, ast.dump(e.tree)] for n, k, e in constraints],
            "forward": None if forward is None else [ast.dump(e.tree) for e in forward],
            "domain": [[ast.dump(e.tree), repr(lo), repr(hi)] for e, lo, hi in domain],
        }, sort_keys=True)
        return MechanismFile(
            source=self.where, name=m.name, description=m.description, length_unit=m.units.length,
            angle_unit=m.units.angle,
            parameters={n: (float(p.value), p.kind) for n, p in m.parameters.items()},
            inputs=dict(m.inputs), outputs=outputs, options=options,
            intermediates=tuple(intermediates), constraints=tuple(constraints), forward=forward,
            domain=domain, initial_inputs=initial["initial_inputs"],
            initial_outputs=initial["initial_outputs"], extras=extras, canonical=canonical)
