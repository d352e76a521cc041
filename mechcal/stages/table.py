"""One formatter for every table of the reports: the same :class:`Table` renders to text and to HTML.

A table is columns (a header, an optional declared unit, alignment, and the
spanning headers above it) and rows of cells, each cell already a string:
numbers formatted by :func:`quantity` (small lengths in µm, angles in µrad or
mrad, through :mod:`mechcal.core.units`), :func:`number` or
:func:`value_at`.  Rows may be grouped under labels (e.g. parameters by joint).

Text: widths from the content, numbers right-aligned, two spaces between
columns, a rule of dashes under the column headers, every row as many cells
as the header (an empty cell prints ``-``); rows are indented by two spaces,
a group label is a row of its own ending in ``:``.  So the printed table
splits back into its cells on runs of two or more spaces.
HTML: a ``<table>`` with the spanning headers as ``colspan`` cells.

Stages return tables among the lines of their ``report_section``
(:class:`mechcal.stages.base.Stage`); the text report renders them with
:meth:`Table.text`, ``report.html`` with :meth:`Table.html`.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from html import escape

from ..core.named_parameters import decimals
from ..core.units import factor, kind_of, small_error

#: Between two columns of the text.
GAP = "  "
#: Before every line of a table's text (the title and notes start at the margin).
INDENT = "  "
#: What an empty cell prints.
EMPTY = "-"


@dataclass(frozen=True)
class Column:
    """One column.

    Attributes
    ----------
    header : str
    unit : str
        The unit of every cell where they are bare numbers (shown with the
        header: ``RMS (µm)``); empty where each cell carries its unit or has none.
    align : str
        ``"right"`` (numbers) or ``"left"`` (names, units, notes).
    groups : tuple of str
        Spanning headers above this column, outermost first; neighbouring
        columns with the same labels share one.
    wrap : bool
        In HTML the cells may wrap (long notes).
    """

    header: str
    unit: str = ""
    align: str = "right"
    groups: tuple = ()
    wrap: bool = False

    @property
    def label(self) -> str:
        return f"{self.header} ({self.unit})" if self.unit else self.header


@dataclass(frozen=True)
class Group:
    """A label above the rows that follow it (e.g. the parameters of one joint)."""

    label: str


@dataclass
class Table:
    """Columns, rows and what is said above and below them.

    Attributes
    ----------
    columns : sequence of Column
    rows : list
        Each a sequence of cells (``str``, or ``(str, css class)`` for HTML
        emphasis) as long as ``columns``, or a :class:`Group`.
    title : str
        The line above the table.
    notes : tuple of str
        Lines below it (what the columns mean).
    css : str
        The HTML table's class.
    """

    columns: tuple
    rows: list = field(default_factory=list)
    title: str = ""
    notes: tuple = ()
    css: str = ""

    def __post_init__(self):
        self.columns = tuple(self.columns)
        self.rows = list(self.rows)
        for row in self.rows:
            self._check(row)

    def _check(self, row):
        if not isinstance(row, Group) and len(row) != len(self.columns):
            raise ValueError(f"a row of {len(row)} cells in a table of {len(self.columns)} columns "
                             f"({self.title!r})")

    def add(self, *cells) -> None:
        self._check(cells)
        self.rows.append(tuple(cells))

    def group(self, label: str) -> None:
        self.rows.append(Group(label))

    @property
    def data_rows(self) -> list:
        return [r for r in self.rows if not isinstance(r, Group)]

    # ------------------------------------------------------------------ text
    def text(self) -> list[str]:
        """The table as lines of text (title, spanning headers, headers, rule, rows, notes)."""
        cells = [[_text(c) for c in row] for row in self.data_rows]
        widths = [max([len(col.label)] + [len(r[k]) for r in cells]) for k, col in enumerate(self.columns)]
        depth = max((len(c.groups) for c in self.columns), default=0)
        for level in reversed(range(depth)):
            for start, stop, label in self._spans(level):
                need = len(label) - (sum(widths[start:stop]) + len(GAP) * (stop - start - 1))
                for k in range(start, stop) if need > 0 else ():      # spread over the span
                    widths[k] += need // (stop - start) + (k - start < need % (stop - start))
        out = [self.title] if self.title else []
        for level in range(depth):
            line, pos = "", 0
            for start, stop, label in self._spans(level):
                left = sum(widths[:start]) + len(GAP) * start
                span = sum(widths[start:stop]) + len(GAP) * (stop - start - 1)
                line += " " * (left - pos) + label.center(span).rstrip()
                pos = left + len(label.center(span).rstrip())
            out.append((INDENT + line).rstrip())
        out.append(INDENT + self._line([c.label for c in self.columns], widths))
        out.append(INDENT + GAP.join("-" * w for w in widths))
        for row in self.rows:
            if isinstance(row, Group):
                out.append(INDENT + _one_line(row.label).rstrip(":") + ":")
            else:
                out.append(INDENT + self._line([_text(c) for c in row], widths))
        return out + list(self.notes)

    def _line(self, texts, widths) -> str:
        parts = [t.rjust(w) if c.align == "right" else t.ljust(w)
                 for t, w, c in zip(texts, widths, self.columns)]
        return GAP.join(parts).rstrip()

    def _spans(self, level):
        """``(start, stop, label)`` of the spanning headers at ``level`` (columns without one: none)."""
        out, k, cols = [], 0, self.columns
        while k < len(cols):
            key = cols[k].groups[:level + 1]
            if len(key) <= level or not key[level]:
                k += 1
                continue
            stop = k + 1
            while stop < len(cols) and cols[stop].groups[:level + 1] == key:
                stop += 1
            out.append((k, stop, key[level]))
            k = stop
        return out

    # ------------------------------------------------------------------ HTML
    def html(self) -> str:
        """The table as HTML: the title and notes as paragraphs around a ``<table>``."""
        cols = self.columns
        depth = max((len(c.groups) for c in cols), default=0)
        starts = {s for s, _, _ in self._spans(0)} if depth else set()
        head = []
        for level in range(depth):
            cells, k = [], 0
            for start, stop, label in self._spans(level):
                cells += ["<th></th>"] * (start - k)
                cells.append(f"<th colspan='{stop - start}' class='g'>{escape(label)}</th>"
                             if stop - start > 1 else f"<th class='g'>{escape(label)}</th>")
                k = stop
            cells += ["<th></th>"] * (len(cols) - k)
            head.append("<tr>" + "".join(cells) + "</tr>")
        head.append("<tr>" + "".join(
            f"<th{_classes(c, k in starts)}>{escape(c.label)}</th>" for k, c in enumerate(cols)) + "</tr>")
        body = []
        for row in self.rows:
            if isinstance(row, Group):
                body.append(f"<tr class='group'><th colspan='{len(cols)}' class='l'>"
                            f"{escape(row.label)}</th></tr>")
                continue
            tds = []
            for k, (cell, c) in enumerate(zip(row, cols)):
                text, mark = (cell, "") if isinstance(cell, str) else cell
                tds.append(f"<td{_classes(c, k in starts, mark)}>{escape(_one_line(text) or EMPTY)}</td>")
            body.append("<tr>" + "".join(tds) + "</tr>")
        css = f" class='{escape(self.css)}'" if self.css else ""
        out = f"<p>{escape(self.title)}</p>" if self.title else ""
        out += (f"<div class='table'><table{css}><thead>{''.join(head)}</thead>"
                f"<tbody>{''.join(body)}</tbody></table></div>")
        return out + "".join(f"<p class='muted'>{escape(n)}</p>" for n in self.notes)


def _classes(col, group_start: bool, mark: str = "") -> str:
    names = [n for n, on in (("l", col.align == "left"), ("g", group_start), ("w", col.wrap), (mark, True))
             if on and n]
    return f" class='{' '.join(names)}'" if names else ""


def _one_line(text: str) -> str:
    """Whitespace runs to one space: a cell never holds the columns' separator."""
    return re.sub(r"\s+", " ", str(text)).strip()


def _text(cell) -> str:
    text = cell if isinstance(cell, str) else cell[0]
    return _one_line(text) or EMPTY


# ---------------------------------------------------------------------- cells
def number(value, fmt: str = ".4g") -> str:
    """A bare number (``-`` where not finite)."""
    try:
        value = float(value)
    except (TypeError, ValueError):
        return EMPTY
    return format(value, fmt) if math.isfinite(value) else EMPTY


def quantity(value, unit: str, resolution: float | None = None) -> str:
    """A small error with its unit: µm (mm from 1 mm on), µrad (mrad, degrees): ``'1.87 µm'``.

    ``resolution`` (in ``unit``): print to that place (e.g. a standard error's
    second significant digit) instead of three significant digits.
    """
    try:
        value = float(value)
    except (TypeError, ValueError):
        return EMPTY
    if not math.isfinite(value):
        return EMPTY
    text = small_error(value, unit)
    if resolution is None or not (math.isfinite(resolution) and resolution > 0):
        return text
    shown, label = text.rsplit(" ", 1) if " " in text else (text, "")
    target = _UNIT_OF_LABEL.get(label or text[-1:])
    if target is None:
        return text
    f = factor(unit, target)
    step = resolution * f
    places = -math.floor(math.log10(step) + 1e-9)
    x = value * f
    if places <= 0:
        x = round(x, places)
        body = f"{x:.0f}"
    else:
        body = f"{x:.{places}f}"
    return f"{body}°" if target == "deg" else f"{body} {label}"


_UNIT_OF_LABEL = {"µm": "um", "mm": "mm", "µrad": "urad", "mrad": "mrad", "°": "deg"}


def value_at(value, std_error) -> str:
    """``value`` to the decimal place of its standard error's second significant digit
    (``.10g`` where there is none)."""
    value = float(value)
    if not math.isfinite(value):
        return EMPTY
    if math.isfinite(std_error) and std_error > 0:
        return f"{value:.{decimals(std_error)}f}"
    return f"{value:.10g}"


def with_error(value, std_error, unit: str) -> tuple[str, str]:
    """``(value, standard error)`` cells: the error to two significant digits in µm / µrad, the value
    (in ``unit``) to the same decimal place."""
    if not (math.isfinite(std_error) and std_error > 0):
        return value_at(value, std_error), EMPTY
    return value_at(value, std_error), quantity(std_error, unit, 10.0 ** -decimals(std_error))


def resolution_of(std_error) -> float | None:
    """The place a standard error supports (its second significant digit), or None."""
    return 10.0 ** -decimals(std_error) if math.isfinite(std_error) and std_error > 0 else None


def is_quantity_unit(unit: str) -> bool:
    """Whether ``unit`` is one :func:`quantity` converts (a length or angle unit)."""
    try:
        kind_of(unit)
    except Exception:  # noqa: BLE001 - an unknown unit (e.g. "mm / rad") is just not one
        return False
    return True


def text_lines(items) -> list[str]:
    """Report items (lines and tables) as lines of text."""
    out = []
    for item in items:
        out.extend(item.text() if isinstance(item, Table) else [item])
    return out


__all__ = ["Column", "Group", "Table", "number", "quantity", "value_at", "with_error", "resolution_of",
           "is_quantity_unit", "text_lines"]
