"""Reading target outputs or commanded inputs from a CSV file (``mechcal simulate``, studies).

A targets file has a column per output of the mechanism (``--targets FILE``:
where the machine is sent, e.g. the poses a pose selection chose), a commands
file a column per input (``--inputs FILE``: what the machine is commanded
to).  Either may also have a ``pose`` column (integer labels) and a ``line``
column (labels of straight lines), and the other channels of a measurement
file, which are ignored (a measurement file serves as either).  Outputs a
mechanism lists in ``derived_outputs`` (readings the machine is not sent to)
may be missing: they are NaN.  The units comment ``# units: length=mm,
angle=rad`` is required for the kinds of the columns read (an orientation may be given as a
rotation vector, roll-pitch-yaw or a quaternion: :mod:`mechcal.io.orientation`); values are
returned in the mechanism's units.  The layout and its errors are those of
:mod:`mechcal.io.csvfile` (the line of every bad cell is named).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core import units as _units
from ..core.data import channel_factors
from ..errors import UserError
from . import csvfile
from .measurements import OPTIONAL_COLUMNS, check_header, column_kinds, read_file_bytes, units_from_comments
from .orientation import OrientationStep, orientation_step

__all__ = ["Columns", "read_columns"]

#: What a file may give: the outputs (targets) or the inputs (commands).
WHICH = ("outputs", "inputs")


@dataclass(frozen=True)
class Columns:
    """Channels read from a file, in the mechanism's units and order.

    Attributes
    ----------
    values : ndarray (n, k)
        One column per output (or input) of the mechanism; NaN for a derived
        output the file does not give.
    pose : ndarray of int (n,) or None
    line : ndarray of str (n,) or None
    source, sha256 : str
    """

    values: np.ndarray
    pose: np.ndarray | None
    line: np.ndarray | None
    source: str
    sha256: str


def read_columns(path, mechanism, which: str = "outputs") -> Columns:
    """Read the outputs (``which='outputs'``) or the inputs (``'inputs'``) of ``mechanism`` from a CSV.

    Raises
    ------
    UserError
        A missing or unreadable file, a missing, unknown or repeated column, a
        bad cell (naming its line), no units comment for a kind read, no rows.
    """
    if which not in WHICH:
        raise ValueError(f"which: expected one of {WHICH}, got {which!r}")
    where = str(path)
    names = list(mechanism.output_names if which == "outputs" else mechanism.input_names)
    kinds = list(mechanism.output_kinds if which == "outputs" else mechanism.input_kinds)
    optional = set(mechanism.derived_outputs) if which == "outputs" else set()
    ignored = set(mechanism.input_names if which == "outputs" else mechanism.output_names) - set(names)
    known = names + list(OPTIONAL_COLUMNS) + sorted(ignored)
    step = None

    def kinds_of(header, header_line):
        nonlocal step
        at = f"{where}: line {header_line}"
        step = orientation_step(header, mechanism, at)      # roll, pitch, yaw -> rx, ry, rz, ...
        expected = f"expected the {which} of {mechanism.name} ({', '.join(names)})"
        seen = check_header(step.channels(header), known, at, expected)
        missing = [n for n in names if n not in seen and n not in optional]
        if missing:
            raise UserError(f"missing column(s) {', '.join(map(repr, missing))} (the {which} of "
                            f"{mechanism.name}: {', '.join(names)})", at)
        return column_kinds(header)

    raw, sha = read_file_bytes(Path(path), where)
    table = csvfile.read_table(raw, where, kinds_of)
    if table.n == 0:
        raise UserError("no data rows after the header", where)
    declared = units_from_comments(table.comments, where)
    if which == "inputs":
        step = OrientationStep()         # the outputs' columns are ignored
    given = set(table.columns) | set(table.chunks) | (set(step.targets) if step.form else set())
    present = [k for n, k in zip(names, kinds) if n in given and n not in step.unit_free]
    unit_of = {}
    for kind in ("length", "angle"):
        if kind in present and kind not in declared:
            raise UserError(f"{kind} unit not declared: add '# units: length=mm, angle=rad' to the file",
                            where)
        unit_of[kind] = declared.get(kind) or (mechanism.length_unit if kind == "length"
                                              else mechanism.angle_unit)
    factors = channel_factors(kinds, mechanism, _units.check_unit(unit_of["length"], "length"),
                               _units.check_unit(unit_of["angle"], "angle"))

    def locate(i):
        return f"{where}: line {csvfile.row_line(raw, table.header_line, i)}"

    table.columns.update(step.rotation_vectors(
        lambda c: np.concatenate([csvfile.values(ch) for ch in table.chunks[c]]), unit_of["angle"], locate))
    out = np.full((table.n, len(names)), np.nan)
    for j, name in enumerate(names):
        if name in table.chunks:
            out[:, j] = np.concatenate([csvfile.values(c) for c in table.chunks[name]]) * factors[j]
        elif name in table.columns:
            out[:, j] = np.asarray(table.columns[name], float) * factors[j]
    return Columns(out, table.columns.get("pose"), table.columns.get("line"), where, sha)
