"""Reading the text report's tables back, independently of the formatter that wrote them.

A table is found by its rule (a line of dash runs under the column headers).
Its header is the line above; its rows the indented lines below, up to the
first line that is blank or not indented.  Every row must split, on runs of
two or more spaces, into as many cells as the header, each cell inside its
column's dash run; a row of one cell ending in ``:`` is a group label.
Cells with a unit carry a known unit, and a column never mixes bare numbers
with quantities.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

RULE = re.compile(r"^  -+(?:  +-+)*$")
NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:e[-+]?\d+)?"
QUANTITY = re.compile(rf"^({NUMBER}) (µm|mm|µrad|mrad)$|^({NUMBER})°$")
BARE = re.compile(rf"^{NUMBER}$")
KIND = {"µm": "length", "mm": "length", "µrad": "angle", "mrad": "angle", "°": "angle"}
UNIT_KIND = {"mm": "length", "um": "length", "m": "length", "rad": "angle", "mrad": "angle",
             "urad": "angle", "deg": "angle"}


@dataclass
class ParsedTable:
    title: str
    header: list
    rows: list = field(default_factory=list)          # lists of cells
    groups: list = field(default_factory=list)        # (row index, label)
    spans: list = field(default_factory=list)         # (start, stop) of each column's dash run
    line: int = 0

    def column(self, name) -> list:
        k = self.header.index(name)
        return [r[k] for r in self.rows]

    def row(self, first) -> list:
        return next(r for r in self.rows if r[0] == first)


def cells_of(line: str) -> list:
    return re.split(r" {2,}", line.strip())


def _positions(line: str):
    """``(start, stop)`` of every run of non-separator text (split at two or more spaces)."""
    return [(m.start(), m.end()) for m in re.finditer(r"\S+(?: \S+)*", line)]


def parse_tables(text: str) -> list:
    lines = text.splitlines()
    out = []
    for i, line in enumerate(lines):
        if not RULE.match(line):
            continue
        spans = [(m.start(), m.end()) for m in re.finditer(r"-+", line)]
        header_line = lines[i - 1]
        header = cells_of(header_line)
        assert len(header) == len(spans), f"header {header_line!r} over rule {line!r}"
        _inside(header_line, spans, header_line)
        k = i - 2
        while k >= 0 and lines[k].startswith("  ") and lines[k].strip():
            k -= 1
        t = ParsedTable(lines[k] if k >= 0 else "", header, spans=spans, line=i)
        j = i + 1
        while j < len(lines) and lines[j].startswith("  ") and lines[j].strip():
            cells = cells_of(lines[j])
            if len(cells) == 1 and cells[0].endswith(":") and len(header) > 1:
                t.groups.append((len(t.rows), cells[0][:-1]))
            else:
                assert len(cells) == len(header), (
                    f"{t.title}: a row of {len(cells)} cells under {len(header)} headers:\n"
                    f"{header_line}\n{lines[j]}")
                _inside(lines[j], spans, f"{t.title}\n{header_line}\n{lines[j]}")
                t.rows.append(cells)
            j += 1
        out.append(t)
    return out


def _inside(line, spans, what):
    """Every cell lies inside its column's dash run (the columns do not run together)."""
    for (a, b), (lo, hi) in zip(_positions(line), spans):
        assert lo <= a and b <= hi, f"a cell outside its column: {what}"


def check_units(t: ParsedTable, kinds: dict | None = None) -> None:
    """No column mixes bare numbers and quantities; a quantity's unit is known and, where the row
    declares its unit (a ``unit`` column) or its label is a channel of known kind, of that kind."""
    kinds = kinds or {}
    unit_col = t.header.index("unit") if "unit" in t.header else None
    for k, name in enumerate(t.header):
        values = [r[k] for r in t.rows if r[k] != "-"]
        quantities = [v for v in values if QUANTITY.match(v)]
        bare = [v for v in values if BARE.match(v)]
        assert not (quantities and bare), f"{t.title}: column {name!r} mixes {quantities[:2]} and {bare[:2]}"
        m = re.search(r"\(([^)]+)\)$", name)
        if m and m[1] in KIND or (m and m[1] in UNIT_KIND):
            assert not quantities, f"{t.title}: column {name!r} declares {m[1]}, its cells carry units"
    for r in t.rows:
        kind = None
        if unit_col is not None and r[unit_col] in UNIT_KIND:
            kind = UNIT_KIND[r[unit_col]]
        elif r[0] in kinds:
            kind = kinds[r[0]]
        for cell in r[1:]:
            m = QUANTITY.match(cell)
            if m and kind is not None:
                unit = m[2] or "°"
                assert KIND[unit] == kind, f"{t.title}: row {r[0]!r} is a {kind}, cell {cell!r}"


def check_report(text: str, kinds: dict | None = None, expect: tuple = ()) -> list:
    """Parse every table of ``text``, check it, and that the tables titled ``expect`` are there."""
    tables = parse_tables(text)
    assert tables, "no table in the report"
    for t in tables:
        assert t.rows, f"{t.title}: no rows"
        check_units(t, kinds)
    titles = [t.title for t in tables]
    for want in expect:
        assert any(x.startswith(want) for x in titles), (want, titles)
    return tables


def table(tables, title: str) -> ParsedTable:
    return next(t for t in tables if t.title.startswith(title))


def um(cell: str) -> float:
    """A printed length in µm."""
    value, unit = cell.split()
    return float(value) * {"µm": 1.0, "mm": 1000.0}[unit]


def urad(cell: str) -> float:
    value, unit = cell.split()
    return float(value) * {"µrad": 1.0, "mrad": 1000.0}[unit]
