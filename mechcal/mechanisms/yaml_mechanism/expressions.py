"""The expression language of mechanism files: a whitelist of Python's grammar, never evaluated.

An expression is parsed with :func:`ast.parse` and its tree checked against a
whitelist (numbers, declared names, ``+ - * / **``, a few elementary
functions, ``pi`` and ``e``).  The sympy expression is then built from the
checked tree, node by node; no text reaches ``eval``, ``exec``, ``compile``
or ``sympify``.  Problems are reported with the line and column in the file.

What an expression can make us compute is bounded: its length, its nesting
depth, the size of the numbers in it, and the size of the sympy expression
built from it.
"""

from __future__ import annotations

import ast
import difflib
import math
from dataclasses import dataclass
from typing import Any

from ...core.names import EXPRESSION_CONSTANTS as CONSTANTS
from ...core.names import EXPRESSION_FUNCTIONS as FUNCTIONS
from ...errors import UserError

__all__ = ["Expr", "parse_expression", "to_sympy", "finite_real", "FUNCTIONS", "CONSTANTS"]

MAX_EXPRESSION_CHARS = 20_000
MAX_DEPTH = 200
#: Longest integer literal (digits) and largest integer power of an exact number.
MAX_DIGITS = 30
MAX_POWER = 64
#: Largest exact number a power may make (bits: about 10^300, the floating-point range).
MAX_EXACT_BITS = 1024
#: Largest sympy expression (operations) an expression, or the model built from it, may grow to.
MAX_OPERATIONS = 200_000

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



@dataclass(frozen=True)
class Expr:
    """One checked expression: its text, its tree and the declared names it depends on."""

    key: str
    text: str
    tree: ast.Expression
    deps: frozenset
    size: int = 1


def parse_expression(document, value, key, pos, scope, later=frozenset(), sizes=None) -> Expr:
    """Parse and check one expression; ``scope`` maps usable names to their dependencies.

    ``document`` is the mechanism file (:class:`mechcal.io.yamlfile.Document`),
    ``pos`` the path of the expression's node in it (for line and column);
    ``sizes`` maps the intermediates to their size with every intermediate
    they use written out (so a chain that doubles at every step is refused
    here, before sympy would build it).
    """
    node = document.node(pos)
    where = _Where(document, key, node, str(value), str(value).strip(), (0, 0))
    if isinstance(value, bool) or not isinstance(value, (str, int, float)):
        where.fail(f"expected an expression, got {_show(value)} (quote it if it is text)")
    text = value if isinstance(value, str) else repr(value)
    body = text.strip()
    if not body:
        where.fail("empty expression")
    if len(body) > MAX_EXPRESSION_CHARS:
        where.fail(f"expression longer than {MAX_EXPRESSION_CHARS} characters")
    lead = text[:len(text) - len(text.lstrip())]
    shift = (lead.count("\n"), len(lead) - (lead.rfind("\n") + 1))
    where = _Where(document, key, node, text, body, shift)
    try:
        tree = ast.parse(body, mode="eval")
    except SyntaxError as exc:
        msg = exc.msg or "invalid syntax"
        if exc.lineno is None:
            where.fail(f"syntax error in expression: {msg}")
        where.fail(f"syntax error in expression: {msg}", exc.lineno, (exc.offset or 1) - 1, chars=True)
    except (ValueError, MemoryError, RecursionError) as exc:
        where.fail(f"expression cannot be parsed: {exc}")
    if _depth(tree) > MAX_DEPTH:
        where.fail(f"expression nested more than {MAX_DEPTH} levels deep (split it into intermediates)")
    deps: set = set()
    size = _check(tree.body, where, scope, later, deps, sizes or {}, 0)
    if size > MAX_OPERATIONS:
        where.fail(f"the expression grows to {size} operations with its intermediates written out "
                   f"(at most {MAX_OPERATIONS}): intermediates that use earlier ones several times "
                   f"double at every step")
    return Expr(key, body, tree, frozenset(deps), size)


@dataclass
class _Where:
    """Where an expression is: reports problems with the line and column in the file."""

    document: Any
    key: str
    node: Any
    text: str
    body: str
    shift: tuple

    def fail(self, message, lineno=None, col=None, *, chars=False):
        raise UserError(f"{message}{self.position(lineno, col, chars)}: {_one_line(self.body)}",
                        self.document.source, key=self.key)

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
        file_lines = self.document.lines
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


#: Deepest nesting of powers whose exponent is not a number (a "power tower").
MAX_POWER_NESTING = 8


def _check(node, where: _Where, scope, later, deps: set, sizes, towers) -> int:
    """Check ``node`` against the whitelist; collect the names it depends on; return its size."""
    line, col = getattr(node, "lineno", None), getattr(node, "col_offset", None)

    def fail(message, at=node):
        where.fail(message, getattr(at, "lineno", line), getattr(at, "col_offset", col))

    def sub(child, towers=towers):
        return _check(child, where, scope, later, deps, sizes, towers)

    if isinstance(node, ast.BinOp):
        op = type(node.op)
        if op not in _BINOPS:
            sym = _BAD_BINOPS.get(op, op.__name__)
            hint = " (use ** for powers)" if op is ast.BitXor else ""
            fail(f"operator {sym} is not allowed{hint}; allowed: + - * / **")
        if op is ast.Pow and not isinstance(node.right, ast.Constant):
            if towers + 1 > MAX_POWER_NESTING:
                fail(f"powers nested more than {MAX_POWER_NESTING} deep in their exponents")
            return 1 + sub(node.left, towers + 1) + sub(node.right, towers + 1)
        return 1 + sub(node.left) + sub(node.right)
    if isinstance(node, ast.UnaryOp):
        if not isinstance(node.op, (ast.USub, ast.UAdd)):
            sym = {ast.Not: "not", ast.Invert: "~"}.get(type(node.op), type(node.op).__name__)
            fail(f"operator {sym!r} is not allowed; allowed: + - * / **")
        return 1 + sub(node.operand)
    if isinstance(node, ast.Constant):
        value = node.value
        if type(value) not in (int, float):       # exact types: bool is an int subclass
            what = {str: "string constant", bytes: "bytes constant", complex: "complex number",
                    bool: "boolean constant"}.get(type(value), "constant")
            fail(f"{what} {_show(value)} is not allowed; only numbers")
        if type(value) is int and value.bit_length() > MAX_DIGITS * 3.33:
            fail(f"an integer of more than {MAX_DIGITS} digits is not allowed (write it as a "
                 f"floating-point number, e.g. 1.5e40)")
        if not math.isfinite(value):
            fail(f"the number {where.body[node.col_offset:node.end_col_offset]} is not finite")
        return 1
    if isinstance(node, ast.Name):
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
        return sizes.get(name, 1)
    if isinstance(node, ast.Call):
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
        return 1 + sum(sub(arg) for arg in node.args)
    if isinstance(node, ast.Attribute):
        fail(f"attribute access '.{node.attr}' is not allowed; {_ALLOWED}")
    fail(f"{_construct(node)} is not allowed; {_ALLOWED}")


def _construct(node) -> str:
    for klass, label in _CONSTRUCTS.items():
        if isinstance(node, klass):
            return label
    return f"{type(node).__name__} expression"


def to_sympy(tree: ast.Expression, env: dict):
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
                # An exact number to an integer power is computed exactly: bounded by the power
                # (MAX_POWER) and by the size of the result (MAX_EXACT_BITS; a tower of powers
                # ((2**64)**64)**64... grows doubly exponentially), else in floating point, where
                # a result beyond the floating-point range is refused by finite_real.
                if isinstance(a, sp.Rational) and isinstance(b, sp.Integer) and \
                        (abs(int(b)) > MAX_POWER or _exact_bits(a) * abs(int(b)) > MAX_EXACT_BITS):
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


def _exact_bits(x) -> int:
    """Bits of the numerator and denominator of an exact rational number."""
    return max(int(x.p).bit_length(), int(x.q).bit_length(), 1)


def finite_real(expr, key, where):
    """``expr`` if it is finite and real; a UserError naming the file and key otherwise."""
    import sympy as sp

    if expr.has(sp.zoo, sp.nan, sp.oo, -sp.oo):
        raise UserError("the expression is infinite or undefined (a division by zero, log(0)?)",
                        where, key=key)
    if any(not math.isfinite(float(x)) for x in expr.atoms(sp.Float)):
        raise UserError("a number in the expression is beyond the floating-point range", where, key=key)
    if expr.has(sp.I):
        raise UserError("the expression is not real (the square root or log of a negative number?)",
                        where, key=key)
    # A constant part the numbers cannot hold (exp(1000)) would only show as every pose outside
    # the domain later: say so here.
    for sub in sp.preorder_traversal(expr):
        if not sub.free_symbols and not sub.is_Atom:
            try:
                value = complex(sub.evalf(17))
            except (TypeError, ValueError, OverflowError):
                value = complex("nan")
            if not (math.isfinite(value.real) and math.isfinite(value.imag)):
                raise UserError(f"the constant {sp.sstr(sub)[:40]} is beyond the floating-point range",
                                where, key=key)
    return expr


