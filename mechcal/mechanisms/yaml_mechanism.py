"""Mechanisms written in YAML: parameters, channels and constraint expressions as text.

A mechanism file declares the parameters (nominal value and kind), inputs,
outputs, optional named intermediate results, the constraints ``f(d, s, v)``
and, optionally, closed-form forward kinematics and domain bounds
(``docs/mechanisms.md``, "Mechanisms written in YAML", documents the format).
:func:`load_symbolic_mechanism` turns it into a :class:`SymbolicMechanism`, so
its Jacobians are derived by sympy and its numpy code is generated and cached
exactly as for the built-in mechanisms.

User text is never evaluated.  The file is read with PyYAML's safe loader;
every expression is parsed with :func:`ast.parse` and its tree checked against
a whitelist (numbers, declared names, ``+ - * / **``, a few elementary
functions).  The sympy expressions are then built from the checked tree, node
by node; no text reaches ``eval``, ``exec``, ``compile`` or ``sympify``.  The
checks need neither sympy nor the generated code, so a warm start (the code in
the cache) neither imports sympy nor derives anything.
"""

from __future__ import annotations

import ast
import difflib
import hashlib
import inspect
import json
import keyword
import math
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, Mapping

import numpy as np
import yaml

from ..core import units as _units
from ..core.design import Design
from ..errors import UserError
from .symbolic import SymbolicMechanism

__all__ = ["load_symbolic_mechanism", "symbolic_mechanism_class", "read_mechanism_file",
           "MechanismFile", "YamlMechanism", "FUNCTIONS", "CONSTANTS"]

#: Bump when the meaning of a file changes (hashed into the code-cache key).
FORMAT_VERSION = "1"

KINDS = ("length", "angle")

#: The functions an expression may call, and how many arguments each takes.
FUNCTIONS = {
    "sin": 1, "cos": 1, "tan": 1, "asin": 1, "acos": 1, "atan": 1, "atan2": 2,
    "sinh": 1, "cosh": 1, "tanh": 1, "exp": 1, "log": 1, "sqrt": 1, "abs": 1,
}
#: Named constants an expression may use.
CONSTANTS = ("pi", "e")
#: Names that cannot be declared: functions, constants and the names the
#: generated code uses itself.
RESERVED = frozenset(FUNCTIONS) | frozenset(CONSTANTS) | {"d", "S", "V", "numpy", "shape"}

TOP_KEYS = ("name", "description", "units", "parameters", "inputs", "outputs", "options",
            "intermediates", "constraints", "forward", "domain", "initial_inputs",
            "initial_outputs", "pin_plate", "manufacturing_errors")
REQUIRED_KEYS = ("name", "parameters", "inputs", "outputs", "constraints")
#: Sections passed through to the design (read by :mod:`mechcal.simulation`).
EXTRA_KEYS = ("pin_plate", "manufacturing_errors")

MAX_EXPRESSION_CHARS = 20_000
MAX_DEPTH = 200

_IDENT = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")
_FLOAT_TEXT = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")

_BINOPS = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.Pow: "**"}
_BAD_BINOPS = {ast.FloorDiv: "//", ast.Mod: "%", ast.MatMult: "@", ast.BitXor: "^",
               ast.BitAnd: "&", ast.BitOr: "|", ast.LShift: "<<", ast.RShift: ">>"}
_ALLOWED = ("allowed: numbers, declared names, + - * / **, pi, e and the functions "
            + ", ".join(FUNCTIONS))
_CONSTRUCTS = {
    ast.Attribute: "attribute access", ast.Subscript: "subscript", ast.Slice: "slice",
    ast.Lambda: "lambda", ast.Compare: "comparison", ast.BoolOp: "boolean operator (and/or)",
    ast.IfExp: "conditional expression (if/else)", ast.ListComp: "list comprehension",
    ast.SetComp: "set comprehension", ast.DictComp: "dict comprehension",
    ast.GeneratorExp: "generator expression", ast.JoinedStr: "f-string",
    ast.FormattedValue: "f-string", ast.Starred: "starred expression (*)",
    ast.NamedExpr: "assignment expression (:=)", ast.Await: "await", ast.Yield: "yield",
    ast.YieldFrom: "yield", ast.List: "list", ast.Tuple: "tuple", ast.Set: "set",
    ast.Dict: "dict",
}


# --------------------------------------------------------------------------- the parsed file
@dataclass(frozen=True)
class Expr:
    """One checked expression: its text, its tree and the declared names it depends on."""

    key: str
    text: str
    tree: ast.Expression
    deps: frozenset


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
    path = Path(path)
    where = str(path)
    if not path.is_file():
        raise UserError("mechanism file not found", where)
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise UserError(f"not UTF-8 text (byte {exc.start})", where) from None
    return _Reader(text, where).read()


class _Reader:
    """Checks one file section by section; knows the YAML nodes for positions."""

    def __init__(self, text: str, where: str):
        self.where = where
        self.lines = text.splitlines()
        self.raw, self.root = _load_yaml(text, where)

    # ------------------------------------------------------------- helpers
    def fail(self, message, key=None, node=None):
        if node is not None:
            mark = node.start_mark
            message = f"{message} (line {mark.line + 1}, column {mark.column + 1})"
        raise UserError(message, f"{self.where}: {key}" if key else self.where)

    def node(self, *keys):
        """The YAML node at ``keys`` (for its position), or None."""
        node = self.root
        for k in keys:
            if isinstance(node, yaml.MappingNode):
                node = next((v for kn, v in node.value
                             if isinstance(kn, yaml.ScalarNode) and kn.value == str(k)), None)
            elif isinstance(node, yaml.SequenceNode) and str(k).isdigit() and int(k) < len(node.value):
                node = node.value[int(k)]
            else:
                return None
            if node is None:
                return None
        return node

    def mapping(self, value, key, *, empty_ok=False):
        if not isinstance(value, Mapping):
            self.fail(f"expected a mapping, got {_show(value)}", key, self.node(*key.split(".")))
        if not value and not empty_ok:
            self.fail("must not be empty", key, self.node(*key.split(".")))
        for name in value:
            if not isinstance(name, str):
                self.fail(f"keys must be names, got {name!r}", key, self.node(*key.split(".")))
        return value

    def name(self, name, key, taken):
        """Check a declared name; ``taken`` maps the names declared so far to their section."""
        node = self._key_node(key, name)
        if not _IDENT.match(name) or keyword.iskeyword(name):
            self.fail(f"{name!r} is not a valid name (a letter, then letters, digits or _)",
                      f"{key}.{name}", node)
        if name in RESERVED:
            self.fail(f"{name!r} is reserved: the function names, pi, e, d, S, V, numpy and shape "
                      f"cannot be declared", f"{key}.{name}", node)
        if name in taken:
            self.fail(f"duplicate name {name!r}: already declared in {taken[name]}", f"{key}.{name}",
                      node)
        taken[name] = key

    def _key_node(self, key, name):
        parent = self.node(*key.split("."))
        if isinstance(parent, yaml.MappingNode):
            for kn, _ in parent.value:
                if isinstance(kn, yaml.ScalarNode) and kn.value == name:
                    return kn
        return None

    def kind(self, value, key):
        if value not in KINDS:
            close = difflib.get_close_matches(str(value), KINDS, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            self.fail(f"unknown kind {_show(value)}{hint}; use length or angle", key,
                      self.node(*key.split(".")))
        return value

    def number(self, value, key, *, allow_inf=False):
        if isinstance(value, str) and _FLOAT_TEXT.match(value.strip()):
            value = float(value)      # YAML 1.1 reads 1e-3 (no dot) as text
        if isinstance(value, bool) or not isinstance(value, (int, float)) or (
                not allow_inf and not math.isfinite(value)) or math.isnan(value):
            what = "a number" if allow_inf else "a finite number"
            self.fail(f"expected {what}, got {_show(value)}", key, self.node(*key.split(".")))
        return value

    # ------------------------------------------------------------- sections
    def read(self) -> MechanismFile:
        raw = self.raw
        if not isinstance(raw, Mapping):
            self.fail("a mechanism file must be a mapping of sections (name, parameters, inputs, "
                      "outputs, constraints, ...)")
        for key in raw:
            if key not in TOP_KEYS:
                close = difflib.get_close_matches(str(key), TOP_KEYS, n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                self.fail(f"unknown section {key!r}{hint}; known: {', '.join(TOP_KEYS)}",
                          None, self._top_key(key))
        for key in REQUIRED_KEYS:
            if key not in raw:
                self.fail(f"required section {key!r} missing (required: {', '.join(REQUIRED_KEYS)})")

        name = raw["name"]
        if not isinstance(name, str) or not _IDENT.match(name):
            self.fail(f"expected an identifier (letters, digits, _), got {_show(name)}", "name",
                      self.node("name"))
        description = raw.get("description", "")
        if not isinstance(description, str):
            self.fail(f"expected text, got {_show(description)}", "description", self.node("description"))
        length_unit, angle_unit = self.units(raw.get("units"))

        taken: dict[str, str] = {}
        parameters = {}
        for pname, spec in self.mapping(raw["parameters"], "parameters").items():
            self.name(pname, "parameters", taken)
            key = f"parameters.{pname}"
            spec = self.mapping(spec, key)
            for k in spec:
                if k not in ("value", "kind", "description"):
                    self.fail(f"unknown key {k!r}; a parameter has value, kind (and description)",
                              key, self.node("parameters", pname))
            for k in ("value", "kind"):
                if k not in spec:
                    self.fail(f"{k!r} missing: give {{value: <number>, kind: length|angle}}", key,
                              self.node("parameters", pname))
            parameters[pname] = (float(self.number(spec["value"], f"{key}.value")),
                                 self.kind(spec["kind"], f"{key}.kind"))
        channels = {}
        for section in ("inputs", "outputs"):
            out = {}
            for cname, kind in self.mapping(raw[section], section, empty_ok=section == "outputs").items():
                self.name(cname, section, taken)
                out[cname] = self.kind(kind, f"{section}.{cname}")
            channels[section] = out
        inputs, outputs = channels["inputs"], channels["outputs"]

        options = {}
        for oname, spec in self.mapping(_or_empty(raw, "options"), "options", empty_ok=True).items():
            self.name(oname, "options", taken)
            key = f"options.{oname}"
            choices = None
            if isinstance(spec, Mapping):
                for k in spec:
                    if k not in ("default", "choices", "description"):
                        self.fail(f"unknown key {k!r}; an option has default (and choices, description)",
                                  key, self.node("options", oname))
                if "default" not in spec:
                    self.fail("'default' missing", key, self.node("options", oname))
                if "choices" in spec:
                    if not isinstance(spec["choices"], list) or not spec["choices"]:
                        self.fail("expected a list of numbers", f"{key}.choices",
                                  self.node("options", oname, "choices"))
                    choices = tuple(self.number(c, f"{key}.choices") for c in spec["choices"])
                default = self.number(spec["default"], f"{key}.default")
            else:
                default = self.number(spec, key)
            if choices is not None and default not in choices:
                self.fail(f"default {default!r} is not one of the choices {list(choices)}", key,
                          self.node("options", oname))
            options[oname] = (default, choices)

        base = {n: frozenset([n]) for n in (*parameters, *inputs, *outputs, *options)}
        scope = dict(base)
        later = set()
        inter_raw = self.mapping(_or_empty(raw, "intermediates"), "intermediates", empty_ok=True)
        for iname in inter_raw:
            later.add(iname)
        intermediates = []
        for iname, text in inter_raw.items():
            self.name(iname, "intermediates", taken)
            later.discard(iname)
            expr = self.expression(text, f"intermediates.{iname}", ("intermediates", iname), scope,
                                   later | {iname})
            scope[iname] = expr.deps
            intermediates.append((iname, expr))

        constraints = []
        for cname, spec in self.mapping(raw["constraints"], "constraints").items():
            key = f"constraints.{cname}"
            if not _IDENT.match(cname) or keyword.iskeyword(cname):
                self.fail(f"{cname!r} is not a valid name (a letter, then letters, digits or _)",
                          "constraints", self._key_node("constraints", cname))
            kind = outputs.get(cname, "length")
            pos = ("constraints", cname)
            if isinstance(spec, Mapping):
                for k in spec:
                    if k not in ("expr", "kind"):
                        self.fail(f"unknown key {k!r}; a constraint is an expression or "
                                  f"{{expr: ..., kind: length|angle}}", key, self.node(*pos))
                if "expr" not in spec:
                    self.fail("'expr' missing", key, self.node(*pos))
                if "kind" in spec:
                    kind = self.kind(spec["kind"], f"{key}.kind")
                text, pos, key = spec["expr"], (*pos, "expr"), f"{key}.expr"
            else:
                text = spec
            constraints.append((cname, kind, self.expression(text, key, pos, scope)))

        forward = None
        if raw.get("forward") is not None:
            fwd = self.mapping(raw["forward"], "forward")
            if list(fwd) != list(outputs):
                missing = [n for n in outputs if n not in fwd]
                extra = [n for n in fwd if n not in outputs]
                detail = (f"missing {', '.join(missing)}" if missing else
                          f"not an output: {', '.join(extra)}" if extra else "in another order")
                self.fail(f"must give each output, in the order of 'outputs' "
                          f"({', '.join(outputs)}): {detail}", "forward", self.node("forward"))
            forward = []
            for oname in outputs:
                expr = self.expression(fwd[oname], f"forward.{oname}", ("forward", oname), scope)
                used = sorted(expr.deps & set(outputs))
                if used:
                    self.fail(f"uses the output {used[0]!r} (directly or through an intermediate); "
                              f"forward kinematics may use parameters, inputs and options only",
                              f"forward.{oname}", self.node("forward", oname))
                forward.append(expr)
            forward = tuple(forward)

        domain = []
        dom_raw = [] if raw.get("domain") is None else raw["domain"]
        if not isinstance(dom_raw, list):
            self.fail(f"expected a list of {{expr, low, high}}, got {_show(dom_raw)}", "domain",
                      self.node("domain"))
        for j, item in enumerate(dom_raw):
            key = f"domain.{j}"
            if not isinstance(item, Mapping) or "expr" not in item:
                self.fail("expected {expr: <expression>, low: <number>, high: <number>}", key,
                          self.node("domain", j))
            for k in item:
                if k not in ("expr", "low", "high"):
                    self.fail(f"unknown key {k!r}; a bound has expr, low, high", key, self.node("domain", j))
            if "low" not in item and "high" not in item:
                self.fail("give low, high or both", key, self.node("domain", j))
            low = float(self.number(item.get("low", -math.inf), f"{key}.low", allow_inf=True))
            high = float(self.number(item.get("high", math.inf), f"{key}.high", allow_inf=True))
            if not low <= high:
                self.fail(f"low {low!r} is above high {high!r}", key, self.node("domain", j))
            domain.append((self.expression(item["expr"], f"{key}.expr", ("domain", j, "expr"), scope),
                           low, high))

        initial = {}
        for section, names in (("initial_inputs", inputs), ("initial_outputs", outputs)):
            if raw.get(section) is None:
                initial[section] = None
                continue
            given = self.mapping(raw[section], section)
            if set(given) != set(names):
                self.fail(f"must give a number for each of {', '.join(names)}", section,
                          self.node(section))
            initial[section] = tuple(float(self.number(given[n], f"{section}.{n}")) for n in names)

        extras = {k: raw[k] for k in EXTRA_KEYS if k in raw}
        if description:
            extras["description"] = description
        canonical = json.dumps({
            "format": FORMAT_VERSION,
            "parameters": [[n, k] for n, (_, k) in parameters.items()],
            "inputs": list(inputs.items()), "outputs": list(outputs.items()),
            "options": list(options),
            "intermediates": [[n, ast.dump(e.tree)] for n, e in intermediates],
            "constraints": [[n, k, ast.dump(e.tree)] for n, k, e in constraints],
            "forward": None if forward is None else [ast.dump(e.tree) for e in forward],
            "domain": [[ast.dump(e.tree), repr(lo), repr(hi)] for e, lo, hi in domain],
        }, sort_keys=True)
        return MechanismFile(
            source=self.where, name=name, description=description, length_unit=length_unit,
            angle_unit=angle_unit, parameters=parameters, inputs=inputs, outputs=outputs,
            options=options, intermediates=tuple(intermediates), constraints=tuple(constraints),
            forward=forward, domain=tuple(domain), initial_inputs=initial["initial_inputs"],
            initial_outputs=initial["initial_outputs"], extras=extras, canonical=canonical)

    def _top_key(self, key):
        if isinstance(self.root, yaml.MappingNode):
            for kn, _ in self.root.value:
                if isinstance(kn, yaml.ScalarNode) and kn.value == str(key):
                    return kn
        return None

    def units(self, given):
        units = {"length": "mm", "angle": "rad"}
        if given is None:
            return units["length"], units["angle"]
        if not isinstance(given, Mapping):
            self.fail("expected a mapping like {length: mm, angle: rad}", "units", self.node("units"))
        for kind, unit in given.items():
            if kind not in KINDS:
                self.fail(f"unknown unit kind {kind!r} (use length, angle)", "units", self.node("units"))
            units[kind] = _units.check_unit(str(unit), kind, f"{self.where}: units.{kind}")
        return units["length"], units["angle"]

    # ------------------------------------------------------------- expressions
    def expression(self, value, key, pos, scope, later=frozenset()) -> Expr:
        """Parse and check one expression; ``scope`` maps usable names to their dependencies."""
        node = self.node(*pos)
        if isinstance(value, bool) or not isinstance(value, (str, int, float)):
            self.fail(f"expected an expression, got {_show(value)} (quote it if it is text)", key, node)
        text = value if isinstance(value, str) else repr(value)
        body = text.strip()
        if not body:
            self.fail("empty expression", key, node)
        if len(body) > MAX_EXPRESSION_CHARS:
            self.fail(f"expression longer than {MAX_EXPRESSION_CHARS} characters", key, node)
        lead = text[:len(text) - len(text.lstrip())]
        shift = (lead.count("\n"), len(lead) - (lead.rfind("\n") + 1))
        where = _Where(self, key, node, text, body, shift)
        try:
            tree = ast.parse(body, mode="eval")
        except SyntaxError as exc:
            msg = exc.msg or "invalid syntax"
            if exc.lineno is None:
                where.fail(f"syntax error in expression: {msg}")
            where.fail(f"syntax error in expression: {msg}", exc.lineno, (exc.offset or 1) - 1,
                       chars=True)
        except (ValueError, MemoryError, RecursionError) as exc:
            where.fail(f"expression cannot be parsed: {exc}")
        if _depth(tree) > MAX_DEPTH:
            where.fail(f"expression nested more than {MAX_DEPTH} levels deep (split it into "
                       f"intermediates)")
        deps: set = set()
        _check(tree.body, where, scope, later, deps)
        return Expr(key, body, tree, frozenset(deps))


@dataclass
class _Where:
    """Where an expression is: reports problems with the line and column in the file."""

    reader: _Reader
    key: str
    node: Any
    text: str
    body: str
    shift: tuple

    def fail(self, message, lineno=None, col=None, *, chars=False):
        raise UserError(f"{message}{self.position(lineno, col, chars)}: {_one_line(self.body)}",
                        f"{self.reader.where}: {self.key}")

    def position(self, lineno, col, chars=False) -> str:
        """`` (line L, column C)`` in the file where that can be told exactly, else the
        line where the expression starts and the line and column within the expression."""
        node = self.node
        if lineno is None:
            return "" if node is None else f" (line {node.start_mark.line + 1})"
        body_lines = self.body.splitlines() or [""]
        line_text = body_lines[min(lineno, len(body_lines)) - 1]
        if not chars:          # ast counts UTF-8 bytes
            col = len(line_text.encode()[:col].decode("utf-8", "ignore"))
        if node is None:
            return f" (line {lineno}, column {col + 1} of the expression)"
        start, end = node.start_mark, node.end_mark
        style = getattr(node, "style", None)
        file_lines = self.reader.lines
        if start.line == end.line and style in (None, "'", '"') and start.line < len(file_lines):
            raw = file_lines[start.line][start.column:end.column]
            if (raw[1:-1] if style else raw) == self.text:      # no escapes: columns map 1:1
                column = start.column + (1 if style else 0) + self.shift[1] + col
                return f" (line {start.line + 1}, column {column + 1}; column {col + 1} of the expression)"
        if style == "|":       # literal block: each line of the text is a line of the file
            idx = start.line + lineno + self.shift[0]
            if idx < len(file_lines) and line_text:
                at = file_lines[idx].find(line_text)
                if at >= 0 and not file_lines[idx][:at].strip():
                    return f" (line {idx + 1}, column {at + col + 1})"
        return (f" (expression starting on line {start.line + 1}: line {lineno}, column {col + 1} "
                f"of the expression)")


def _or_empty(raw, key):
    """An optional section: absent or empty (``key:`` alone) is ``{}``."""
    return {} if raw.get(key) is None else raw[key]


def _one_line(text: str, limit: int = 80) -> str:
    flat = " ".join(text.split())
    return flat if len(flat) <= limit else flat[:limit - 3] + "..."


def _show(value) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _depth(tree) -> int:
    """Depth of an AST, computed without recursion."""
    deepest, stack = 0, [(tree, 1)]
    while stack:
        node, depth = stack.pop()
        deepest = max(deepest, depth)
        if depth <= MAX_DEPTH:
            stack.extend((child, depth + 1) for child in ast.iter_child_nodes(node))
    return deepest


def _check(node, where: _Where, scope, later, deps: set) -> None:
    """Check ``node`` against the whitelist; collect the declared names it depends on."""
    line, col = getattr(node, "lineno", None), getattr(node, "col_offset", None)

    def fail(message, at=node):
        where.fail(message, getattr(at, "lineno", line), getattr(at, "col_offset", col))

    if isinstance(node, ast.BinOp):
        op = type(node.op)
        if op not in _BINOPS:
            sym = _BAD_BINOPS.get(op, op.__name__)
            hint = " (use ** for powers)" if op is ast.BitXor else ""
            fail(f"operator {sym} is not allowed{hint}; allowed: + - * / **")
        _check(node.left, where, scope, later, deps)
        _check(node.right, where, scope, later, deps)
    elif isinstance(node, ast.UnaryOp):
        if not isinstance(node.op, (ast.USub, ast.UAdd)):
            sym = {ast.Not: "not", ast.Invert: "~"}.get(type(node.op), type(node.op).__name__)
            fail(f"operator {sym!r} is not allowed; allowed: + - * / **")
        _check(node.operand, where, scope, later, deps)
    elif isinstance(node, ast.Constant):
        value = node.value
        if type(value) not in (int, float):       # exact types: bool is an int subclass
            what = {str: "string constant", bytes: "bytes constant", complex: "complex number",
                    bool: "boolean constant"}.get(type(value), "constant")
            fail(f"{what} {_show(value)} is not allowed; only numbers")
        if not math.isfinite(value):
            fail(f"the number {where.body[node.col_offset:node.end_col_offset]} is not finite")
    elif isinstance(node, ast.Name):
        name = node.id
        if name in scope:
            deps.update(scope[name])
        elif name in CONSTANTS:
            pass
        elif name in FUNCTIONS:
            fail(f"function {name!r} used as a value; call it, e.g. {name}(x)")
        elif name in later:
            fail(f"name {name!r} is an intermediate defined at or after this one; an intermediate "
                 f"may use only the intermediates before it")
        else:
            close = difflib.get_close_matches(name, list(scope) + list(CONSTANTS), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            fail(f"name {name!r} is not declared{hint}; use parameters, inputs, outputs, options, "
                 f"earlier intermediates, pi, e")
    elif isinstance(node, ast.Call):
        func = node.func
        if not isinstance(func, ast.Name):
            if isinstance(func, ast.Attribute):
                fail(f"attribute access '.{func.attr}' is not allowed; {_ALLOWED}", func)
            fail(f"calling a {_construct(func)} is not allowed; {_ALLOWED}", func)
        if func.id not in FUNCTIONS:
            fail(f"call of {func.id!r} is not allowed; functions: {', '.join(FUNCTIONS)}", func)
        for kw in node.keywords:
            if kw.arg is None:
                fail("keyword unpacking (**) is not allowed; arguments are positional", kw)
            fail(f"keyword argument '{kw.arg}=' is not allowed; arguments are positional, "
                 f"e.g. atan2(y, x)", kw)
        for arg in node.args:
            if isinstance(arg, ast.Starred):
                fail("starred argument (*) is not allowed", arg)
        want = FUNCTIONS[func.id]
        if len(node.args) != want:
            fail(f"{func.id} takes {want} argument{'s' if want != 1 else ''}, got {len(node.args)}")
        for arg in node.args:
            _check(arg, where, scope, later, deps)
    elif isinstance(node, ast.Attribute):
        fail(f"attribute access '.{node.attr}' is not allowed; {_ALLOWED}")
    else:
        fail(f"{_construct(node)} is not allowed; {_ALLOWED}")


def _construct(node) -> str:
    for klass, label in _CONSTRUCTS.items():
        if isinstance(node, klass):
            return label
    return f"{type(node).__name__} expression"


# --------------------------------------------------------------------------- YAML with positions
def _load_yaml(text: str, where: str):
    """``(data, node)`` of a YAML document, with the safe loader only; duplicate keys are errors."""
    loader = yaml.SafeLoader(text)
    try:
        node = loader.get_single_node()
        if node is not None:
            _no_duplicate_keys(node, where)
        data = loader.construct_document(node) if node is not None else None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
        pos = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise UserError(f"not valid YAML{pos}: {problem}", where) from None
    finally:
        loader.dispose()
    return data, node


def _no_duplicate_keys(root, where):
    seen_nodes, stack = set(), [(root, "")]
    while stack:
        node, path = stack.pop()
        if id(node) in seen_nodes:
            continue
        seen_nodes.add(id(node))
        if isinstance(node, yaml.MappingNode):
            keys = {}
            for kn, vn in node.value:
                label = kn.value if isinstance(kn, yaml.ScalarNode) else None
                if label is not None:
                    if label in keys:
                        raise UserError(
                            f"duplicate key {label!r} (line {kn.start_mark.line + 1}; first at line "
                            f"{keys[label] + 1})", f"{where}: {path + '.' if path else ''}{label}")
                    keys[label] = kn.start_mark.line
                stack.append((vn, f"{path}.{label}" if path else str(label)))
        elif isinstance(node, yaml.SequenceNode):
            stack.extend((vn, f"{path}.{j}") for j, vn in enumerate(node.value))


# --------------------------------------------------------------------------- sympy from trees
def _to_sympy(tree: ast.Expression, env: dict):
    """The sympy expression of a checked tree; ``env`` maps names to sympy expressions."""
    import sympy as sp

    funcs = {"sin": sp.sin, "cos": sp.cos, "tan": sp.tan, "asin": sp.asin, "acos": sp.acos,
             "atan": sp.atan, "atan2": sp.atan2, "sinh": sp.sinh, "cosh": sp.cosh, "tanh": sp.tanh,
             "exp": sp.exp, "log": sp.log, "sqrt": sp.sqrt, "abs": sp.Abs}
    constants = {"pi": sp.pi, "e": sp.E}

    def build(node):
        if isinstance(node, ast.BinOp):
            a, b = build(node.left), build(node.right)
            op = type(node.op)
            if op is ast.Add:
                return a + b
            if op is ast.Sub:
                return a - b
            if op is ast.Mult:
                return a * b
            if op is ast.Div:
                return a / b
            if op is ast.Pow:
                # An exact number to a large integer power would be computed exactly (slowly).
                if isinstance(a, sp.Rational) and isinstance(b, sp.Integer) and abs(int(b)) > 64:
                    a = sp.Float(a)
                return a**b
        elif isinstance(node, ast.UnaryOp):
            x = build(node.operand)
            return -x if isinstance(node.op, ast.USub) else x
        elif isinstance(node, ast.Constant):
            v = node.value
            return sp.Integer(v) if type(v) is int else sp.Float(repr(v))
        elif isinstance(node, ast.Name):
            return env[node.id] if node.id in env else constants[node.id]
        elif isinstance(node, ast.Call):
            return funcs[node.func.id](*(build(a) for a in node.args))
        raise AssertionError(f"unchecked node {type(node).__name__}")   # _check rejects it first

    return build(tree.body)


def _finite_real(expr, key, where):
    import sympy as sp

    if expr.has(sp.zoo, sp.nan, sp.oo, -sp.oo):
        raise UserError("the expression is infinite or undefined (a division by zero, log(0)?)",
                        f"{where}: {key}")
    if any(not math.isfinite(float(x)) for x in expr.atoms(sp.Float)):
        raise UserError("a number in the expression is beyond the floating-point range",
                        f"{where}: {key}")
    if expr.has(sp.I):
        raise UserError("the expression is not real (the square root or log of a negative number?)",
                        f"{where}: {key}")
    return expr


# --------------------------------------------------------------------------- the mechanism
class YamlMechanism(SymbolicMechanism):
    """A :class:`SymbolicMechanism` whose expressions come from a mechanism file.

    :func:`symbolic_mechanism_class` makes one subclass per file (with the
    file's names, kinds, units and options as class attributes);
    :func:`load_symbolic_mechanism` builds it with the file's nominal design.
    """

    spec: ClassVar[MechanismFile]

    def __init__(self, design: Design):
        values = {}
        for name, (default, choices) in self.spec.options.items():
            value = design.options.get(name, default)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise UserError(f"must be a finite number, got {value!r}", f"{design.source}: {name}")
            if choices is not None and value not in choices:
                raise UserError(f"must be one of {', '.join(repr(c) for c in choices)}, got {value!r}",
                                f"{design.source}: {name}")
            values[name] = value
        self.option_values = values
        super().__init__(design)

    @classmethod
    def default_design(cls) -> Design:
        spec = cls.spec
        return Design(nominal={n: v for n, (v, _) in spec.parameters.items()},
                      units={"length": spec.length_unit, "angle": spec.angle_unit},
                      options={n: default for n, (default, _) in spec.options.items()},
                      extras=dict(spec.extras), source=spec.source)

    # ------------------------------------------------------------- cache key
    def source_text(self) -> str:
        # The meaning of the file (not its comments or nominal values) and this builder.
        try:
            builder = inspect.getsource(sys.modules[__name__])
        except (OSError, TypeError):
            builder = FORMAT_VERSION
        return self.spec.canonical + "\n" + builder

    def cache_token(self) -> str:
        return repr(sorted((k, repr(v)) for k, v in self.option_values.items()))

    # ------------------------------------------------------------- expressions
    def _env(self, d, s, v):
        import sympy as sp

        env = {**d, **s, **(v or {})}
        for name, value in self.option_values.items():
            env[name] = sp.Integer(value) if type(value) is int else sp.Float(repr(float(value)))
        if v is None:       # forward kinematics: the outputs do not enter (checked on reading)
            env.update({n: sp.Symbol(n, real=True) for n in self.output_names})
        for name, expr in self.spec.intermediates:
            env[name] = _finite_real(_to_sympy(expr.tree, env), expr.key, self.spec.source)
        return env

    def _build(self, expr: Expr, env):
        return _finite_real(_to_sympy(expr.tree, env), expr.key, self.spec.source)

    def constraints(self, d, s, v):
        env = self._env(d, s, v)
        return [self._build(e, env) for _, _, e in self.spec.constraints]

    def outputs(self, d, s):
        import sympy as sp

        if self.spec.forward is not None:
            env = self._env(d, s, None)
            return [self._build(e, env) for e in self.spec.forward]
        # Constraints "output - g(d, s)", one per output in order: the forward kinematics is g.
        q = len(self.output_names)
        if not q or len(self.constraint_names) != q:
            return None
        v = {n: sp.Symbol(n, real=True) for n in self.output_names}
        f = sp.Matrix(self.constraints(d, s, v))
        if f.jacobian(list(v.values())) != sp.eye(q):
            return None
        return list(-f.subs({sym: 0 for sym in v.values()}))

    def domain(self, d, s, v):
        env = self._env(d, s, v)
        return [(self._build(e, env), lo, hi) for e, lo, hi in self.spec.domain]

    # ------------------------------------------------------------- Newton's start values
    def _initial_inputs(self, d, V):
        guess = self.spec.initial_inputs
        return None if guess is None else np.tile(np.array(guess, float), (len(V), 1))

    def _initial_outputs(self, d, S):
        guess = self.spec.initial_outputs
        return None if guess is None else np.tile(np.array(guess, float), (len(S), 1))


_classes: dict[tuple, type] = {}


def symbolic_mechanism_class(path) -> type[YamlMechanism]:
    """The mechanism class of a mechanism file (one per file content, reused)."""
    path = Path(path)
    try:
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError:
        digest = None
    key = (str(path.resolve()) if digest else str(path), digest)
    if digest is not None and key in _classes:
        return _classes[key]
    spec = read_mechanism_file(path)
    attrs = {
        "__module__": __name__,
        "__qualname__": "YamlMechanism",
        "__doc__": spec.description or f"Mechanism {spec.name} from {spec.source}",
        "spec": spec,
        "name": spec.name,
        "description": spec.description or f"mechanism from {spec.source}",
        "option_names": tuple(spec.options),
        "length_unit": spec.length_unit,
        "angle_unit": spec.angle_unit,
        "parameter_names": tuple(spec.parameters),
        "parameter_kinds": tuple(k for _, k in spec.parameters.values()),
        "input_names": tuple(spec.inputs),
        "input_kinds": tuple(spec.inputs.values()),
        "output_names": tuple(spec.outputs),
        "output_kinds": tuple(spec.outputs.values()),
        "constraint_names": tuple(n for n, _, _ in spec.constraints),
        "constraint_kinds": tuple(k for _, k, _ in spec.constraints),
    }
    cls = type("YamlMechanism", (YamlMechanism,), attrs)
    _classes[key] = cls
    return cls


def load_symbolic_mechanism(path, options=None, *, design=None) -> YamlMechanism:
    """A mechanism from a mechanism file, ready to calibrate and simulate.

    Parameters
    ----------
    path : str or Path
        The mechanism file (``docs/mechanisms.md``, "Mechanisms written in YAML").
    options : dict, optional
        Values of the options the file declares (overriding their defaults).
    design : str, Path, dict or Design, optional
        Another design (a design file with ``nominal:`` values for the file's
        parameters); default the file's own nominal values, pin plate and
        manufacturing errors.

    Raises
    ------
    UserError
        The file is missing, not valid YAML, or a section, name or expression
        is wrong (the message names the file, the key and, for an expression,
        the line and column); an unknown option.
    """
    from dataclasses import replace

    from ..plugins import check_shapes

    cls = symbolic_mechanism_class(path)
    base = cls.default_design() if design is None else None
    if design is not None:
        from ..core.design import load_design

        base = design if isinstance(design, Design) else load_design(design, cls.option_names)
    if options:
        unknown = [k for k in options if k not in cls.option_names]
        if unknown:
            raise UserError(f"unknown option {unknown[0]!r} for {cls.name} "
                            f"(options: {', '.join(cls.option_names) or 'none'})", str(path))
        base = replace(base, options={**base.options, **options})
    mech = cls(base)
    check_shapes(mech)
    return mech
