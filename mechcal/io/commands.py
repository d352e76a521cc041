"""Files of ``mechcal command``: the targets read, the commands written (docs/commands.md).

A targets file is a CSV in the layout of :mod:`mechcal.io.csvfile`: a column
per commanded output of the mechanism (a mechanism's ``derived_outputs`` may
be left out), optionally ``pose`` (integer labels, kept in the commands) and
``line``, and optionally every input column: start values of the inverse
kinematics per target (required where it is not square).  The ``# units:``
comment is required for the kinds of the columns read.  The commands file has
the same units, the pose labels, the inputs, the predicted error in µm and
the flag of targets outside the calibrated region.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from ..core import units as _units
from ..core.commanding import positional_columns
from ..core.data import channel_factors, report_factors
from ..errors import UserError
from . import csvfile
from .csvwrite import csv_bytes
from .measurements import check_header, column_kinds, column_matrix, read_file_bytes, units_from_comments
from .orientation import orientation_step

__all__ = ["Targets", "read_targets", "commands_csv", "csv_bytes"]

_BREAK = re.compile(r"\r\n|\r|\n")


@dataclass(frozen=True)
class Targets:
    """Targets read from a file, in the mechanism's units.

    Attributes
    ----------
    values : ndarray (n, q)
        The outputs (NaN for a derived output the file does not give).
    start : ndarray (n, r) or None
        The inputs, where the file has their columns.
    pose : ndarray of int (n,) or None
    units : dict
        ``{"length": unit, "angle": unit}``: the file's declared units (the
        mechanism's for a kind it does not declare).
    source, sha256 : str
    """

    values: np.ndarray
    start: np.ndarray | None
    pose: np.ndarray | None
    units: dict
    source: str
    sha256: str
    _raw: bytes = b""
    _header_line: int = 0

    def lines(self, rows) -> list[int]:
        """The file's line numbers (1-based) of data rows ``rows`` (0-based)."""
        text = self._raw.decode("utf-8", "replace")
        wanted = sorted(set(int(r) for r in rows))
        found, k = {}, -1
        for lineno, line in enumerate(_BREAK.split(text), start=1):
            if lineno <= self._header_line:
                continue
            stripped = line.strip(" \t")
            if not stripped or stripped.startswith("#"):
                continue
            k += 1
            if k in wanted:
                found[k] = lineno
                if len(found) == len(wanted):
                    break
        return [found.get(int(r), 0) for r in rows]


def read_targets(path, mechanism) -> Targets:
    """Read the targets of ``mechanism`` (and start values, if given) from a CSV file.

    Raises
    ------
    UserError
        A missing or unreadable file, a missing, unknown or repeated column,
        some but not all input columns, a bad cell (naming its line), no
        ``# units:`` comment for a kind read, no rows.
    """
    where = str(path)
    outputs, inputs = list(mechanism.output_names), list(mechanism.input_names)
    derived = set(mechanism.derived_outputs)
    known = outputs + inputs + ["pose", "line"]
    header_line, step = 0, None

    def kinds_of(header, line):
        nonlocal header_line, step
        header_line = line
        at = f"{where}: line {line}"
        step = orientation_step(header, mechanism, at)      # roll, pitch, yaw -> rx, ry, rz, ...
        seen = check_header(step.channels(header), known, at, f"expected the outputs of {mechanism.name} "
                            f"({', '.join(outputs)}), optionally pose and the inputs as start values "
                            f"({', '.join(inputs)})")
        missing = [n for n in outputs if n not in seen and n not in derived]
        if missing:
            raise UserError(f"missing column(s) {', '.join(map(repr, missing))} (the outputs of "
                            f"{mechanism.name}: {', '.join(outputs)})", at)
        given = [n for n in inputs if n in seen]
        if given and len(given) < len(inputs):
            lacking = [n for n in inputs if n not in seen]
            raise UserError(f"start values need every input column: {', '.join(map(repr, lacking))} "
                            f"missing (given {', '.join(given)})", at)
        return column_kinds(header)

    raw, sha = read_file_bytes(path, where)
    table = csvfile.read_table(raw, where, kinds_of)
    if table.n == 0:
        raise UserError("no data rows after the header", where)
    declared = units_from_comments(table.comments, where)
    present = set(table.columns) | set(table.chunks) | (set(step.targets) if step.form else set())
    kinds_read = {k for n, k in zip(outputs + inputs, mechanism.output_kinds + mechanism.input_kinds)
                  if n in present and n not in step.unit_free}
    for kind in ("length", "angle"):
        if kind in kinds_read and kind not in declared:
            raise UserError(f"{kind} unit not declared: add '# units: length=mm, angle=rad' to the file "
                            f"(the units of the targets)", where)
    units = {"length": declared.get("length", mechanism.length_unit),
             "angle": declared.get("angle", mechanism.angle_unit)}

    def locate(i):
        return f"{where}: line {csvfile.row_line(raw, header_line, i)}"

    table.columns.update(step.rotation_vectors(lambda c: column_matrix(table, [c], [1.0])[:, 0],
                                               units["angle"], locate))
    V = column_matrix(table, outputs, channel_factors(mechanism.output_kinds, mechanism, units["length"],
                                                 units["angle"]))
    start = None
    if inputs[0] in present:
        factors = channel_factors(mechanism.input_kinds, mechanism, units["length"], units["angle"])
        start = column_matrix(table, inputs, factors)
    return Targets(V, start, table.columns.get("pose"), units, where, sha, raw, header_line)


def commands_csv(mechanism, commands, targets: Targets, header: str) -> bytes:
    """The commands file: pose, the inputs in the targets' units, predicted error (µm), flag."""
    factors = report_factors(mechanism.input_kinds, mechanism, targets.units["length"],
                                     targets.units["angle"])
    cols = {}
    n = len(commands.inputs)
    cols["pose"] = targets.pose if targets.pose is not None else np.arange(n)
    for j, name in enumerate(mechanism.input_names):
        cols[name] = commands.inputs[:, j] * factors[j]
    # The error is of the positional outputs: lengths, or angles on a machine that has no length output.
    positional = positional_columns(mechanism.output_names, mechanism.output_kinds, mechanism.derived_outputs)
    if all(mechanism.output_kinds[j] == "angle" for j in positional):
        small, to_small = "urad", _units.factor(mechanism.angle_unit, "urad")
    else:
        small, to_small = "um", _units.factor(mechanism.length_unit, "um")
    error = f"predicted_error_{small}"
    cols[error] = commands.total_error * to_small
    cols["outside_calibrated"] = commands.outside_calibrated.astype(np.int8)
    limits = commands.travel_limits or {}
    if limits:
        cols["outside_travel"] = commands.outside_travel.astype(np.int8)
    u = targets.units
    comments = [header, f"units: length={u['length']}, angle={u['angle']}",
                f"{error}: 1-sigma position error at the target (radial, {small}) from the parameters' "
                "covariance" + ("" if np.isnan(commands.remaining_error) else
                                f", with the compensation's remaining error "
                                f"{commands.remaining_error * to_small:.3g} {small} (cross-validated)"),
                "outside_calibrated: 1 where the target lies outside the region of the calibration poses"]
    if limits:
        kinds = dict(zip(mechanism.input_names, mechanism.input_kinds))
        shown = []
        for name, (lo, hi) in limits.items():
            f = _units.factor(mechanism.units_of((kinds[name],))[0], u[kinds[name]])
            shown.append(f"{name} {lo * f:g} ... {hi * f:g} {u[kinds[name]]}")
        comments.append(f"outside_travel: 1 where the computed command lies beyond the travel limits "
                        f"({', '.join(shown)}): commanded at the nearest limit (--clip) or as computed "
                        f"(--allow-outside)")
    return csv_bytes(cols, comments)
