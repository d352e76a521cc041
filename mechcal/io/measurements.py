"""Reading measurements from CSV and netCDF.

CSV: one header row naming the mechanism's inputs and outputs (any order),
optionally a ``pose`` column (integer labels) and a ``line`` column (labels
of straight lines for straightness tests); lines starting with ``#`` are
comments, and a comment ``# units: length=mm, angle=rad`` declares the units.

netCDF: one variable per channel along the dimension ``pose``, each with a
``units`` attribute (or units given by the caller).
"""

from __future__ import annotations

import csv
import difflib
import hashlib
import io
import re
from pathlib import Path

import numpy as np

from ..core import units as _units
from ..core.data import Measurements, _channel_factors
from ..errors import UserError
from .atomic import atomic_write

_UNITS_COMMENT = re.compile(r"^#\s*units\s*:\s*(.*)$", re.IGNORECASE)
OPTIONAL_COLUMNS = ("pose", "line")


def read_measurements(path, mechanism, units=None) -> Measurements:
    """Read a CSV or netCDF (``.nc``) file of measurements for ``mechanism``.

    Parameters
    ----------
    path : str or Path
    mechanism : Mechanism
    units : dict, optional
        ``{"length": ..., "angle": ...}`` of the file.  Required where the
        file declares none; where it does, they must agree.

    Raises
    ------
    UserError
        Missing file, missing or unknown column, non-numeric or non-finite
        cell (naming the line), undeclared or conflicting units.
    """
    path = Path(path)
    where = str(path)
    if not path.is_file():
        raise UserError("file not found", where)
    raw = path.read_bytes()
    if path.suffix.lower() in (".nc", ".nc4", ".netcdf"):
        columns, file_units, lines = _read_netcdf(path, mechanism)
    else:
        columns, file_units, lines = _read_csv(raw, where, mechanism)
    length, angle = _resolve_units(file_units, units, where, mechanism)
    S = np.column_stack([columns[n] for n in mechanism.input_names]) if mechanism.input_names \
        else np.zeros((len(lines), 0))
    V = np.column_stack([columns[n] for n in mechanism.output_names]) if mechanism.output_names \
        else np.zeros((len(lines), 0))
    S = S * _channel_factors(mechanism.input_kinds, mechanism, length, angle)
    V = V * _channel_factors(mechanism.output_kinds, mechanism, length, angle)
    pose = columns.get("pose")
    pose = np.arange(len(S)) if pose is None else pose.astype(int)
    if len(np.unique(pose)) != len(pose):
        dup = pose[np.flatnonzero(np.diff(np.sort(pose)) == 0)[0]]
        raise UserError(f"pose label {int(dup)} appears more than once", f"{where}: column 'pose'")
    return Measurements(S, V, pose, length, angle, where, hashlib.sha256(raw).hexdigest(),
                        columns.get("line"))


def _resolve_units(file_units, units, where, mechanism):
    given = dict(units or {})
    for kind in given:
        if kind not in _units.KINDS:
            raise UserError(f"unknown unit kind {kind!r} (use length, angle)", where)
    out = {}
    kinds_needed = set(mechanism.input_kinds + mechanism.output_kinds)
    for kind in ("length", "angle"):
        f_u, g_u = file_units.get(kind), given.get(kind)
        if f_u and g_u and f_u != g_u:
            raise UserError(f"the file declares {kind} unit {f_u!r} but the pipeline says {g_u!r}", where)
        u = f_u or g_u
        if u is None and kind in kinds_needed:
            raise UserError(f"{kind} unit not declared: add '# units: length=mm, angle=rad' to the "
                            f"file or give units in the pipeline", where)
        out[kind] = _units.check_unit(u, kind, where) if u else (
            mechanism.length_unit if kind == "length" else mechanism.angle_unit)
    return out["length"], out["angle"]


def _read_csv(raw: bytes, where: str, mechanism):
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise UserError("not a UTF-8 text file", where) from None
    file_units, body, line_numbers = {}, [], []
    for lineno, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped:
            continue
        if stripped.startswith("#"):
            m = _UNITS_COMMENT.match(stripped)
            if m:
                for item in re.split(r"[,\s]+", m.group(1).strip()):
                    if not item:
                        continue
                    kind, _, unit = item.partition("=")
                    if kind not in _units.KINDS or not unit:
                        raise UserError(f"units comment: expected kind=unit, got {item!r}",
                                        f"{where}: line {lineno}")
                    file_units[kind] = _units.check_unit(unit, kind, f"{where}: line {lineno}")
            continue
        body.append(line)
        line_numbers.append(lineno)
    if not body:
        raise UserError("no header row and no data", where)
    rows = list(csv.reader(io.StringIO("\n".join(body))))
    header = [h.strip() for h in rows[0]]
    data_rows, data_lines = rows[1:], line_numbers[1:]
    known = set(mechanism.input_names + mechanism.output_names + OPTIONAL_COLUMNS)
    for h in header:
        if h not in known:
            lower = {k.lower(): k for k in known}   # 'yv' -> 'yV' too
            close = difflib.get_close_matches(h.lower(), sorted(lower), n=1)
            hint = f" (did you mean {lower[close[0]]!r}?)" if close else ""
            expected = ", ".join(mechanism.input_names + mechanism.output_names)
            raise UserError(f"unknown column {h!r}{hint}; expected {expected}",
                            f"{where}: line {line_numbers[0]}")
    if len(set(header)) != len(header):
        raise UserError("a column name appears twice in the header", f"{where}: line {line_numbers[0]}")
    missing = [n for n in mechanism.input_names + mechanism.output_names if n not in header]
    if missing:
        raise UserError(f"missing column(s) {', '.join(repr(n) for n in missing)}", where)
    if not data_rows:
        raise UserError("no data rows after the header", where)
    for row, lineno in zip(data_rows, data_lines):
        if len(row) != len(header):
            raise UserError(f"{len(row)} cells, but the header has {len(header)}", f"{where}: line {lineno}")
    cells = np.array(data_rows, dtype=str)
    columns = {}
    for k, name in enumerate(header):
        col = np.char.strip(cells[:, k])
        if name == "line":
            columns[name] = col
            continue
        try:
            values = col.astype(float)
        except ValueError:
            for i, c in enumerate(col):
                try:
                    float(c)
                except ValueError:
                    raise UserError(f"column {name!r}: {str(c)!r} is not a number",
                                    f"{where}: line {data_lines[i]}") from None
            raise
        bad = ~np.isfinite(values)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise UserError(f"column {name!r}: {str(col[i])!r} is not a finite number",
                            f"{where}: line {data_lines[i]}")
        if name == "pose" and (values != np.round(values)).any():
            i = int(np.flatnonzero(values != np.round(values))[0])
            raise UserError(f"column 'pose': {str(col[i])!r} is not an integer label",
                            f"{where}: line {data_lines[i]}")
        columns[name] = values
    return columns, file_units, data_lines


def _read_netcdf(path: Path, mechanism):
    import xarray as xr

    where = str(path)
    try:
        ds = xr.open_dataset(path)
    except Exception as exc:  # the backends raise many types for a bad file
        raise UserError(f"cannot read as netCDF ({type(exc).__name__}: {exc})", where) from None
    with ds:
        names = mechanism.input_names + mechanism.output_names
        missing = [n for n in names if n not in ds.variables]
        if missing:
            raise UserError(f"missing variable(s) {', '.join(repr(n) for n in missing)}", where)
        file_units, columns = {}, {}
        kinds = dict(zip(names, mechanism.input_kinds + mechanism.output_kinds))
        for n in names:
            var = ds[n]
            if var.dims != ("pose",):
                raise UserError(f"variable {n!r} must have the single dimension 'pose', has {var.dims}",
                                where)
            u = var.attrs.get("units")
            if u is not None:
                u = _units.check_unit(str(u), kinds[n], f"{where}: {n}.units")
                if file_units.setdefault(kinds[n], u) != u:
                    raise UserError(f"variables of kind {kinds[n]} use different units", where)
            values = np.asarray(var.values, dtype=float)
            bad = ~np.isfinite(values)
            if bad.any():
                first = int(np.flatnonzero(bad)[0])
                raise UserError(f"variable {n!r} is not finite at pose index {first}", where)
            columns[n] = values
        if "pose" in ds.coords:
            columns["pose"] = np.asarray(ds["pose"].values)
        if "line" in ds.variables:
            columns["line"] = np.asarray(ds["line"].values).astype(str)
        n = len(columns[names[0]])
    return columns, file_units, list(range(n))


def measurements_csv(mechanism, data: Measurements, header_comment="") -> bytes:
    """``data`` as CSV bytes in its own units, with a units comment."""
    fl = 1.0 / _channel_factors(mechanism.input_kinds, mechanism, data.length_unit, data.angle_unit)
    fo = 1.0 / _channel_factors(mechanism.output_kinds, mechanism, data.length_unit, data.angle_unit)
    cols = ["pose", *mechanism.input_names, *mechanism.output_names]
    cols += ["line"] if data.line is not None else []
    out = io.StringIO()
    if header_comment:
        for line in header_comment.splitlines():
            out.write(f"# {line}\n")
    out.write(f"# units: length={data.length_unit}, angle={data.angle_unit}\n")
    out.write(",".join(cols) + "\n")
    S, V = data.S * fl, data.V * fo
    for i in range(data.n):
        vals = [str(int(data.pose[i]))] + [repr(float(x)) for x in S[i]] + [repr(float(x)) for x in V[i]]
        if data.line is not None:
            vals.append(str(data.line[i]))
        out.write(",".join(vals) + "\n")
    return out.getvalue().encode()


def write_measurements_csv(path, mechanism, data: Measurements, header_comment=""):
    """Write ``data`` as CSV in its own units, with a units comment (atomically)."""
    atomic_write(path, measurements_csv(mechanism, data, header_comment))
