"""A CSV table with comments and typed columns, read columnar and fast, with line-numbered errors.

Layout: lines whose first non-blank character is ``#`` are comments, anywhere
in the file; blank lines are skipped; the first other line is the header
(cells stripped of spaces); each further line is a row with one cell per
header cell.  UTF-8, with or without a byte-order mark; lines end in ``\\n``,
``\\r\\n`` or ``\\r``.  A quoted cell may hold commas and doubled quotes, not
line breaks.

The good path is columnar: the body (less its comment lines, where it has a
``#``) goes to pyarrow's CSV reader (threaded for a large body), and every
check is vectorised.  Only on an error is the text scanned line by line, to
name the line and the cell.
"""

from __future__ import annotations

import codecs
import itertools
import re
from dataclasses import dataclass, field

import numpy as np

from ..errors import UserError
from .csvcells import FLOAT, LABEL, MAYBE, TEXT, cell_problem, one_line, show, split_cells

__all__ = ["FLOAT", "LABEL", "TEXT", "MAYBE", "Table", "read_table", "show", "one_line", "split_cells",
           "cell_problem", "values", "float_values", "row_line"]

_HEX = "hex"        # a LABEL column read as text, to find "0x10" (which pyarrow takes for 16)

_MiB = 1 << 20
_BLANK = b" \t"
# The line break before a comment line or a line of spaces (the body starts at the header's break).
_CUT = re.compile(rb"[\r\n](?:[ \t]*#[^\r\n]*|[ \t]+(?=[\r\n]|\Z))")
_EOL = re.compile(rb"[\r\n]")
_GOOD = {FLOAT: rb"[ \t]*[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]{1,2})?[ \t]*",
         LABEL: rb"[ \t]*-?[0-9]{1,18}[ \t]*", TEXT: rb'[^,"\r\n]*'}
_GOOD[MAYBE] = rb"(?:" + _GOOD[FLOAT] + rb"|[ \t]*)"


# --------------------------------------------------------------------------- the text
def _check_utf8(raw, start: int, where: str) -> None:
    if raw.isascii():
        return
    decoder = codecs.getincrementaldecoder("utf-8")()
    with memoryview(raw) as view:
        for pos in range(start, len(raw), _MiB):
            pending = len(decoder.getstate()[0])
            try:
                decoder.decode(view[pos:pos + _MiB], final=pos + _MiB >= len(raw))
            except UnicodeDecodeError as exc:
                line = 1 + _breaks(raw, start, pos - pending + exc.start)
                raise UserError("not a UTF-8 text file", f"{where}: line {line}") from None


def _breaks(raw, a: int, b: int) -> int:
    """Line breaks (``\\n``, ``\\r\\n``, ``\\r``) in ``raw[a:b]``."""
    return raw.count(b"\n", a, b) + raw.count(b"\r", a, b) - raw.count(b"\r\n", a, b)


def _lines(raw, pos: int, lineno: int):
    """``(line number, start, end)`` of each line from ``pos`` (a line start) on."""
    n = len(raw)
    while pos < n:
        k = raw.find(b"\n", pos)
        end = n if k < 0 else k
        a = pos
        while (r := raw.find(b"\r", a, end)) >= 0:     # lone "\r" breaks (or the "\r" of "\r\n")
            lineno += 1
            yield lineno, a, r
            a = r + 1
        if a < end or a == pos:
            lineno += 1
            yield lineno, a, end
        pos = end + 1


def _is_row(raw, a: int, b: int) -> bool:
    return a < b and (raw[a] not in b" \t#" or raw[a:b].lstrip(_BLANK)[:1] not in (b"", b"#"))


# --------------------------------------------------------------------------- the table
@dataclass
class Table:
    """Columns (numpy arrays) and comments ``(line number, text)`` of a file.

    A CSV file's FLOAT and MAYBE columns are pyarrow ``chunks`` (numpy views: :func:`values`;
    :func:`float_values` with NaN for a MAYBE column's empty cells).
    """

    columns: dict
    n: int
    comments: list = field(default_factory=list)
    header_line: int = 0
    chunks: dict = field(default_factory=dict, repr=False)


class _Source:
    """The file's text and layout, to find the line and the cell of an error (the slow path)."""

    def __init__(self, raw, where, header, kinds, header_line, rows_start):
        self.raw, self.where, self.header, self.kinds = raw, where, header, kinds
        self.header_line, self.rows_start = header_line, rows_start

    def row(self, i: int):
        """``(line number, text)`` of data row ``i``."""
        rows = ((n, a, b) for n, a, b in _lines(self.raw, self.rows_start, self.header_line)
                if _is_row(self.raw, a, b))
        n, a, b = next(itertools.islice(rows, i, None), (self.header_line, 0, 0))
        return n, self.raw[a:b].decode("utf-8")

    def fail(self, message: str, lineno: int):
        raise UserError(message, f"{self.where}: line {lineno}")

    def check_row(self, lineno: int, text: str) -> None:
        """Raise for the first problem of one row: its cells, their count, their values."""
        try:
            cells = split_cells(text)
        except ValueError as exc:
            self.fail(str(exc), lineno)
        if len(cells) != len(self.header):
            self.fail(f"{len(cells)} cells, but the header has {len(self.header)}", lineno)
        for name, cell in zip(self.header, cells):
            problem = cell_problem(name, self.kinds[name], cell)
            if problem:
                self.fail(problem, lineno)

    def explain(self, failure) -> None:
        """Raise naming the first bad row (pyarrow failed with ``failure``).

        A row that one regular expression passes (plain finite numbers, short labels) is good.
        """
        good = re.compile(b",".join(_GOOD[self.kinds[h]] for h in self.header))
        for lineno, a, b in _lines(self.raw, self.rows_start, self.header_line):
            if not good.fullmatch(self.raw, a, b) and _is_row(self.raw, a, b):
                self.check_row(lineno, self.raw[a:b].decode("utf-8"))
        raise UserError(f"cannot read the rows ({one_line(failure)})", self.where)

    def explain_row(self, i: int, failure: str) -> None:
        lineno, text = self.row(i)
        self.check_row(lineno, text)
        self.fail(failure, lineno)


def _preamble(raw, start: int, where: str):
    """Comments before the header, the header's cells, its line and where the body starts."""
    comments = []
    for lineno, a, b in _lines(raw, start, 0):
        if not _is_row(raw, a, b):
            if raw[a:b].strip(_BLANK):
                comments.append((lineno, raw[a:b].decode("utf-8")))
            continue
        try:
            header = [h.strip() for h in split_cells(raw[a:b].decode("utf-8"))]
        except ValueError as exc:
            raise UserError(f"header: {exc}", f"{where}: line {lineno}") from None
        return comments, header, lineno, b
    raise UserError("no header row and no data", where)


def _cut_body(raw, body_start: int, spaces: bool):
    """The body without its comment lines (and lines of spaces if ``spaces``), and its comments.

    Without ``spaces`` only the ``#`` are visited (memchr), not every line.
    """
    out, comments, pos, counted, lineno = bytearray(), [], body_start, body_start, 0
    breaks = _breaks if raw.find(b"\r", body_start) >= 0 else lambda r, a, b: r.count(b"\n", a, b)
    with memoryview(raw) as view:
        for a, b in _cuts(raw, body_start, spaces):     # a: the line break before the line cut out
            out += view[pos:a]
            text = raw[a + 1:b]
            if text.lstrip(_BLANK)[:1] == b"#":
                lineno += breaks(raw, counted, a + 1)
                counted = a + 1
                comments.append((lineno, text.decode("utf-8")))
            pos = b
        out += view[pos:]
    return out, comments


def _cuts(raw, body_start: int, spaces: bool):
    if spaces:
        yield from (m.span() for m in _CUT.finditer(raw, body_start))
        return
    k = raw.find(b"#", body_start)
    while k >= 0:
        a = k - 1
        while raw[a] in (32, 9):
            a -= 1
        m = _EOL.search(raw, k)
        b = m.start() if m else len(raw)
        if raw[a] in (10, 13):
            yield a, b
        k = raw.find(b"#", b)


def read_table(raw: bytes, where: str, kinds_of) -> Table:
    """Check and read the bytes ``raw`` of the CSV file ``where``.

    ``kinds_of(header, header_line)`` checks the header (raising a UserError naming its
    line) and returns ``{name: FLOAT | MAYBE | LABEL | TEXT}`` for each of its cells.
    """
    import pyarrow as pa

    start = 3 if raw.startswith(codecs.BOM_UTF8) else 0
    _check_utf8(raw, start, where)
    comments, header, header_line, body_start = _preamble(raw, start, where)
    kinds = kinds_of(header, header_line)
    rows_start = body_start + (2 if raw[body_start:body_start + 2] == b"\r\n" else 1)
    src = _Source(raw, where, header, kinds, header_line, rows_start)
    quoted = raw.find(b'"', body_start) >= 0
    # Comments are cut out; lines of spaces (a slower search) once pyarrow fails on them.
    spaces = len(header) == 1
    if spaces or raw.find(b"#", body_start) >= 0:
        body, more = _cut_body(raw, body_start, spaces)
    else:
        body, more = pa.py_buffer(raw).slice(body_start), []
    chunks = _arrow_read(body, header, kinds, quoted)
    if not isinstance(chunks, dict) and not spaces and _CUT.search(raw, body_start):
        body, more = _cut_body(raw, body_start, spaces=True)
        chunks = _arrow_read(body, header, kinds, quoted)
    if not isinstance(chunks, dict):
        src.explain(chunks)
    comments += [(header_line + k, text) for k, text in more]
    _check_chunks(chunks, header, kinds, src)
    labels = [name for name in header if kinds[name] == LABEL]
    if labels and (raw.find(b"x", body_start) >= 0 or raw.find(b"X", body_start) >= 0):
        texts = _arrow_read(body, header, dict.fromkeys(labels, _HEX), quoted)
        if not isinstance(texts, dict):
            src.explain(texts)
        _check_chunks(texts, labels, dict.fromkeys(labels, _HEX), src)
    n = sum(len(c) for c in chunks[header[0]])
    columns = {name: _concat(chunks.pop(name), kinds[name]) for name in header
               if kinds[name] not in (FLOAT, MAYBE)}
    for name in header:
        if kinds[name] == LABEL:
            _check_unique(name, columns[name], src)
    return Table(columns, n, sorted(comments), header_line, chunks)


def _arrow_read(body, header, kinds, quoted: bool):
    """``{name: list of pyarrow chunks}`` of the columns ``kinds`` names, or pyarrow's exception."""
    import pyarrow as pa
    import pyarrow.csv as pacsv

    if len(body) == 0:
        return {name: [] for name in kinds}
    types = {FLOAT: pa.float64(), MAYBE: pa.float64(), LABEL: pa.int64(), TEXT: pa.string(),
             _HEX: pa.string()}
    convert = pacsv.ConvertOptions(column_types={h: types[k] for h, k in kinds.items()}, null_values=[""],
                                   include_columns=list(kinds), strings_can_be_null=False,
                                   quoted_strings_can_be_null=False, check_utf8=False)
    parse = pacsv.ParseOptions(newlines_in_values=quoted)
    # Threads only where they pay: pyarrow's global pools can abort the process at exit when a
    # readahead task is still running (apache/arrow#34314, #43604); a serial read joins its thread.
    block, threads = _MiB, len(body) >= 8 * _MiB
    while True:
        try:
            options = pacsv.ReadOptions(column_names=header, block_size=block, use_threads=threads)
            table = pacsv.read_csv(pa.BufferReader(body), parse_options=parse, convert_options=convert,
                                   read_options=options)
        except pa.ArrowException as exc:
            if "straddl" in str(exc) and block < len(body):     # a line longer than a block
                block = min(len(body) + 1, 2 ** 31 - 1)
                continue
            return exc
        return {name: table.column(name).chunks for name in kinds}


def values(chunk, dtype=np.float64):
    """The values of a pyarrow chunk of fixed-width numbers, as a numpy view (no pandas import)."""
    size = np.dtype(dtype).itemsize
    return np.frombuffer(chunk.buffers()[1], dtype=dtype, count=len(chunk), offset=chunk.offset * size)


def float_values(chunk) -> np.ndarray:
    """The values of a float64 chunk as numpy, NaN where a cell is empty (a MAYBE column)."""
    if not chunk.null_count:
        return values(chunk)
    return chunk.to_numpy(zero_copy_only=False)


def row_line(raw: bytes, header_line: int, i: int) -> int:
    """The line number (1-based) of data row ``i`` (0-based) of the CSV bytes ``raw`` (an error's line)."""
    start = 3 if raw.startswith(codecs.BOM_UTF8) else 0
    rows = (n for n, a, b in _lines(raw, start, 0) if n > header_line and _is_row(raw, a, b))
    return next(itertools.islice(rows, i, None), header_line)


def _first_bad(chunk, kind):
    """``(index, what)`` of the first bad value of a chunk, or None."""
    found = []
    valid = None
    if chunk.null_count:
        valid = np.unpackbits(np.frombuffer(chunk.buffers()[0], np.uint8), bitorder="little")
        valid = valid[chunk.offset:chunk.offset + len(chunk)].astype(bool)
        if kind != MAYBE:
            found.append((int(np.argmin(valid)), "an empty cell"))
    if kind in (FLOAT, MAYBE):
        finite = np.isfinite(values(chunk)) | (False if valid is None else ~valid)
        if not finite.all():
            found.append((int(np.argmin(finite)), "a value that is not a finite number"))
    elif kind in (TEXT, _HEX):     # a line break in a text; an "x" in a label (pyarrow reads 0x10)
        text = np.frombuffer(chunk.buffers()[2] or b"", np.uint8)
        ends = np.frombuffer(chunk.buffers()[1], np.int32, count=len(chunk) + 1, offset=chunk.offset * 4)
        text = text[ends[0]:ends[-1]]
        hits = np.flatnonzero(np.isin(text, (10, 13) if kind == TEXT else (88, 120)))
        if hits.size:
            i = int(np.searchsorted(ends, ends[0] + hits[0], side="right")) - 1
            found.append((i, "a quoted cell is not closed on its line" if kind == TEXT else "not an integer"))
    return min(found) if found else None


def _check_chunks(chunks, header, kinds, src) -> None:
    """Raise naming the line of the first row with an empty or non-finite cell (vectorised)."""
    worst = None
    for name in header:
        offset = 0
        for chunk in chunks[name]:
            bad = _first_bad(chunk, kinds[name]) if len(chunk) else None
            if bad is not None:
                row = (offset + bad[0], name, bad[1])
                worst = row if worst is None or row[0] < worst[0] else worst
                break
            offset += len(chunk)
    if worst is not None:
        src.explain_row(worst[0], f"column {worst[1]!r}: {worst[2]}")


def _concat(chunks, kind) -> np.ndarray:
    if kind == TEXT:        # few distinct labels: strip those, then index
        import pyarrow as pa

        if not sum(len(c) for c in chunks):
            return np.array([], dtype=str)
        coded = pa.chunked_array(chunks).combine_chunks().dictionary_encode()
        labels = np.array([s.strip() for s in coded.dictionary.to_pylist()], dtype=str)
        return labels[values(coded.indices, np.int32)]
    parts = [values(c, np.int64) for c in chunks if len(c)]
    return np.concatenate(parts) if parts else np.empty(0, np.int64)


def _check_unique(name: str, labels: np.ndarray, src) -> None:
    n = labels.size
    if n < 2 or (labels[1:] > labels[:-1]).all():
        return
    uniq, first = np.unique(labels, return_index=True)
    if uniq.size == n:
        return
    again = np.ones(n, bool)
    again[first] = False
    j = int(np.flatnonzero(again)[0])
    i = int(first[np.searchsorted(uniq, labels[j])])
    raise UserError(f"{name} label {int(labels[j])} appears more than once (first on line {src.row(i)[0]})",
                    f"{src.where}: line {src.row(j)[0]}")
