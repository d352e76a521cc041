"""Names of parameters, channels and constraints: one validator and one reserved set.

Every route that declares a mechanism (a Python class, a mechanism file, a
plugin) checks its names here, so the same name is accepted or refused with the
same words everywhere.
"""

from __future__ import annotations

import keyword
import re
import unicodedata

#: The kinds of quantity a parameter, channel or constraint may have.
QUANTITY_KINDS = ("length", "angle")

#: The functions and constants of the expression language (mechanism files).
EXPRESSION_FUNCTIONS = {
    "sin": 1, "cos": 1, "tan": 1, "asin": 1, "acos": 1, "atan": 1, "atan2": 2,
    "sinh": 1, "cosh": 1, "tanh": 1, "exp": 1, "log": 1, "sqrt": 1, "abs": 1,
}
EXPRESSION_CONSTANTS = ("pi", "e")

#: Names no mechanism may declare, whichever way it is written: the generated
#: code's own variables (its loops' counters ``_n``, ``_i``, ``_k`` among them) and the
#: optional columns of measurement files (``pose``, ``line``); also ``_c<digits>``
#: (common subexpressions of the generated code).
RESERVED = frozenset({"d", "S", "V", "numpy", "np", "shape", "f", "J", "Jd", "Jv", "Js", "dom",
                      "values", "pose", "line", "_n", "_i", "_k"})
#: Names that the expression language of mechanism files takes for itself: in a
#: mechanism file they are reserved too (``e`` is Euler's number there).
RESERVED_IN_EXPRESSIONS = frozenset(EXPRESSION_FUNCTIONS) | frozenset(EXPRESSION_CONSTANTS)
_GENERATED = re.compile(r"^_c\d+$")

#: The four groups of a mechanism's declarations, in order.
GROUPS = ("parameter", "input", "output", "constraint")


def normal_form_problem(name: str) -> str | None:
    """Where the identifier ``name`` is not written in Unicode's normal form NFKC, what to write.

    Python reads ``ｌ3`` (fullwidth) as ``l3`` and ``ﬁ`` as ``fi``: two names that
    differ only there would be one variable of the generated code, and ``Ｓ``
    would be its data.
    """
    normal = unicodedata.normalize("NFKC", name)
    if normal != name:
        return (f"{name!r} is not in Unicode's normal form: Python reads it as {normal!r} (write that, or "
                f"another name)")
    return None


def name_problem(name, group: str, expressions: bool = False) -> str | None:
    """What is wrong with ``name`` as a ``group`` name (``parameter``, ``input`` ...), or None.

    ``expressions``: the name is declared in a mechanism file, whose
    expressions also use the words of :data:`RESERVED_IN_EXPRESSIONS`.
    Constraint names become neither variables nor data columns, so only the
    identifier rule applies to them.
    """
    if not isinstance(name, str) or not name.isidentifier() or keyword.iskeyword(name):
        return f"{group} name {name!r} is not a valid identifier"
    unnormal = normal_form_problem(name)
    if unnormal:
        return f"{group} name {unnormal}"
    if group == "constraint":
        return None
    taken = RESERVED | (RESERVED_IN_EXPRESSIONS if expressions else frozenset())
    if name in taken or _GENERATED.match(name):
        return (f"{group} name {name!r} is reserved by the symbolic helper's generated code"
                + (", the expression language" if expressions else "")
                + f" or the data files (reserved: {', '.join(sorted(taken))}, _c<digits>)")
    return None


def kind_problem(kind, group: str) -> str | None:
    """What is wrong with ``kind`` as the kind of a ``group`` entry, or None."""
    if kind not in QUANTITY_KINDS:
        return f"{group} kind {kind!r} is not one of {', '.join(QUANTITY_KINDS)}"
    return None


def declaration_problems(declared: dict) -> list[str]:
    """Everything wrong with a mechanism's declarations, in a fixed order.

    Parameters
    ----------
    declared : dict
        ``group -> {name: kind}`` for the groups of :data:`GROUPS` (a missing
        group is skipped: a class may leave it to its ``__init__``).
    """
    out, seen = [], {}
    for group in GROUPS:
        mapping = declared.get(group)
        if mapping is None:
            continue
        for name, kind in mapping.items():
            problem = name_problem(name, group) or kind_problem(kind, group)
            if problem:
                out.append(problem)
            elif group != "constraint":
                if name in seen:
                    out.append(f"{group} name {name!r} is also a {seen[name]} name")
                seen[name] = group
    return out
