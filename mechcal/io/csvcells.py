"""The cells of a CSV line: column kinds, splitting a line, what is wrong with one cell (:mod:`.csvfile`)."""

from __future__ import annotations

import math
import re

__all__ = ["FLOAT", "LABEL", "TEXT", "MAYBE", "show", "one_line", "split_cells", "cell_problem"]

#: Column kinds: finite float64; unique int64 label; text (stripped of spaces); a finite float64 or an
#: empty cell (NaN: a marker's reading that motion capture lost).
FLOAT, LABEL, TEXT, MAYBE = "float", "label", "text", "float or empty"

_FLOAT = re.compile(r"[+-]?(?:(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:e[+-]?[0-9]+)?|inf(?:inity)?"
                    r"|nan(?:\([0-9a-z_]*\))?)", re.IGNORECASE)   # pyarrow's grammar, after trimming
_INT = re.compile(r"-?[0-9]+")
_CELL = re.compile(r'"((?:[^"]|"")*)"([^,]*)|([^,"][^,]*)?')
_INT64 = 2 ** 63


def show(value: str, limit: int = 40) -> str:
    """``repr`` of a cell for a one-line message, shortened."""
    return repr(value if len(value) <= limit else value[:limit - 3] + "...")


def one_line(text, limit: int = 200) -> str:
    """``text`` on one line, shortened."""
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[:limit - 3] + "..."


def split_cells(text: str) -> list[str]:
    """The cells of one CSV line (quotes, doubled quotes); raise ValueError for an open quote."""
    if '"' not in text:
        return text.split(",")
    cells, i = [], 0
    while True:
        m = _CELL.match(text, i)
        if m.end() < len(text) and text[m.end()] != ",":
            raise ValueError("a quoted cell is not closed on its line")
        quoted, rest, plain = m.groups()
        cells.append(plain or "" if quoted is None else quoted.replace('""', '"') + rest)
        if m.end() >= len(text):
            return cells
        i = m.end() + 1


def cell_problem(name: str, kind: str, cell: str) -> str | None:
    """What is wrong with one cell of column ``name`` (None: nothing)."""
    if kind == TEXT:
        return None
    s = cell.strip(" \t")
    if kind == MAYBE and not s:
        return None
    what = "a number" if kind in (FLOAT, MAYBE) else "an integer label"
    if not s:
        return f"empty cell in column {name!r}: '' is not {what}"
    if kind in (FLOAT, MAYBE):
        if not _FLOAT.fullmatch(s):
            return f"column {name!r}: {show(s)} is not a number"
        if s.lstrip("+-")[:1] in "nNiI" or not math.isfinite(float(s)):
            return f"column {name!r}: {show(s)} is not a finite number"
        return None
    if not _INT.fullmatch(s):
        return f"column {name!r}: {show(s)} is not an integer label"
    if len(s.lstrip("-").lstrip("0")) > 19 or not -_INT64 <= int(s) < _INT64:
        return f"column {name!r}: {show(s)} is out of range (labels are 64-bit integers)"
    return None
