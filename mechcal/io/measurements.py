"""Reading measurements from CSV and netCDF (see docs/data.md).

CSV: one header row naming the mechanism's inputs and outputs (any order),
optionally a ``pose`` column (integer labels) and a ``line`` column (labels
of straight lines for straightness tests); lines starting with ``#`` are
comments, and a comment ``# units: length=mm, angle=rad`` declares the units.
The file is read columnar by pyarrow (:mod:`mechcal.io.csvfile`).

netCDF: one variable per channel along the dimension ``pose``, each with a
``units`` attribute (or units given by the caller).

Outputs may be declared unmeasured (``unmeasured=``): their columns of ``V``
hold NaN.
"""

from __future__ import annotations

import hashlib
import io
from pathlib import Path

import numpy as np

from ..core import units as _units
from ..core.data import Measurements, channel_factors
from ..errors import UserError
from . import csvfile
from .atomic import atomic_write
from .columns import (
    OPTIONAL_COLUMNS,
    _absent,
    _unmeasured_spec,
    check_header,
    column_kinds,
    resolve_units,
    units_from_comments,
)
from .csvwrite import csv_bytes
from .markers import check_lost_markers, marker_columns
from .orientation import orientation_step
from .userfiles import read_bytes

NETCDF_SUFFIXES = (".nc", ".nc4", ".netcdf")
_MiB = 1 << 20


def read_measurements(path, mechanism, units=None, unmeasured=None) -> Measurements:
    """Read a CSV or netCDF (``.nc``) file of measurements for ``mechanism``.

    Parameters
    ----------
    path : str or Path
    mechanism : Mechanism
    units : dict, optional
        ``{"length": ..., "angle": ...}`` of the file.  Required where the
        file declares none; where it does, they must agree.
    unmeasured : None, "outputs" or list of str
        Outputs the file does not measure.  None: every output is required;
        ``"outputs"``: every output the file lacks is unmeasured; a list of
        output names: those are unmeasured and the file must not have them.
        Their columns of ``V`` are NaN; ``Measurements.unmeasured`` names them
        (in the mechanism's output order).

    Raises
    ------
    UserError
        Missing or unreadable file, missing, unknown or repeated column,
        non-numeric, empty or non-finite cell, bad or repeated pose label (naming
        the line), undeclared or conflicting units, a bad ``unmeasured``.
    """
    spec = _unmeasured_spec(unmeasured, mechanism)
    path = Path(path)
    where = str(path)
    if path.suffix.lower() in NETCDF_SUFFIXES:
        raw, sha = read_file_bytes(path, where)
        table, file_units, absent, step = _read_netcdf(raw, where, mechanism, spec)

        def locate(i):
            return f"{where}: pose index {i}"
    else:
        table, file_units, absent, sha, step = _read_csv(path, where, mechanism, spec)

        def locate(i):         # an error's line: the file is read again only then
            return f"{where}: line {csvfile.row_line(read_file_bytes(path, where)[0], table.header_line, i)}"
    kinds = dict(zip(mechanism.input_names + mechanism.output_names,
                     mechanism.input_kinds + mechanism.output_kinds))
    needed = {kinds[n] for n in mechanism.input_names + mechanism.output_names
              if n not in absent and n not in step.unit_free}
    length, angle = resolve_units(file_units, units, where, mechanism, needed)
    table.columns.update(step.rotation_vectors(lambda c: column_matrix(table, [c], [1.0])[:, 0], angle,
                                               locate))
    S = column_matrix(table, mechanism.input_names,
                channel_factors(mechanism.input_kinds, mechanism, length, angle))
    V = column_matrix(table, mechanism.output_names,
                channel_factors(mechanism.output_kinds, mechanism, length, angle))
    V = check_lost_markers(mechanism, V, absent, where, locate)
    pose = table.columns.get("pose")
    pose = np.arange(table.n) if pose is None else pose
    return Measurements(S, V, pose, length, angle, where, sha, table.columns.get("line"), unmeasured=absent,
                        orientation=step.form)


def column_matrix(table, names, factors) -> np.ndarray:
    """Channels ``names`` of ``table`` side by side, times ``factors``; NaN for a name it lacks."""
    out = np.empty((table.n, len(names)))
    for j, name in enumerate(names):
        if name not in table.columns and name not in table.chunks:
            out[:, j] = np.nan
            continue
        parts = [table.columns[name]] if name in table.columns else \
            [csvfile.float_values(c) for c in table.chunks[name]]
        pos = 0
        for part in parts:        # straight from pyarrow's chunks into the matrix
            np.multiply(part, factors[j], out=out[pos:pos + len(part), j])
            pos += len(part)
    return out


def read_file_bytes(path, where: str) -> tuple[bytes, str]:
    """The file's bytes (read once, bounded: :func:`mechcal.io.userfiles.read_bytes`) and their SHA-256."""
    raw = read_bytes(path, where)
    digest = hashlib.sha256()
    with memoryview(raw) as view:
        for pos in range(0, len(raw), _MiB):
            digest.update(view[pos:pos + _MiB])
    return raw, digest.hexdigest()


def _read_csv(path, where: str, mechanism, spec):
    channels = mechanism.input_names + mechanism.output_names
    known = channels + OPTIONAL_COLUMNS
    absent, step = (), None

    def kinds_of(header, header_line):
        nonlocal absent, step
        at = f"{where}: line {header_line}"
        step = orientation_step(header, mechanism, at)      # roll, pitch, yaw -> rx, ry, rz, ...
        seen = check_header(step.channels(header), known, at, f"expected {', '.join(channels)}", suggest=True)
        absent = _absent(spec, seen, mechanism, where, at)
        lost = marker_columns(mechanism, absent)            # empty cells: a lost marker
        return {h: csvfile.MAYBE if h in lost else k for h, k in column_kinds(header).items()}

    raw, sha = read_file_bytes(path, where)
    table = csvfile.read_table(raw, where, kinds_of)
    del raw             # before the caller builds the matrices
    file_units = units_from_comments(table.comments, where)
    if table.n == 0:
        raise UserError("no data rows after the header", where)
    return table, file_units, absent, sha, step


def _read_netcdf(raw: bytes, where: str, mechanism, spec):
    import xarray as xr

    try:
        ds = xr.open_dataset(io.BytesIO(raw))
    except Exception as exc:  # the backends raise many types for a bad file
        raise UserError(f"cannot read as netCDF ({type(exc).__name__}: {csvfile.one_line(exc)})",
                        where) from None
    with ds:
        try:
            return _netcdf_columns(ds, where, mechanism, spec)
        except UserError:
            raise
        except Exception as exc:  # reading the values of a damaged file
            raise UserError(f"cannot read as netCDF ({type(exc).__name__}: {csvfile.one_line(exc)})",
                            where) from None


def _netcdf_columns(ds, where, mechanism, spec):
    step = orientation_step(list(ds.variables), mechanism, where)
    absent = _absent(spec, set(step.channels(list(ds.variables))), mechanism, where, noun="variable")
    lost = marker_columns(mechanism, absent)
    names = [n for n in mechanism.input_names + mechanism.output_names if n not in absent]
    kinds = dict(zip(mechanism.input_names + mechanism.output_names,
                     mechanism.input_kinds + mechanism.output_kinds))
    kinds.update({c: kinds[step.targets[0]] for c in step.columns if step.form != "rotation_vector"})
    names = [n for n in names if n not in step.targets or step.form in ("", "rotation_vector")]
    names += [c for c in step.columns if step.form not in ("", "rotation_vector")]
    file_units, columns = {}, {}
    for n in names:
        var = ds[n]
        if var.dims != ("pose",):
            raise UserError(f"variable {n!r} must have the single dimension 'pose', has {var.dims}", where)
        if var.dtype.kind not in "iuf":
            raise UserError(f"variable {n!r} holds {var.dtype} values, not numbers", where)
        u = var.attrs.get("units")
        if step.form == "quaternion" and n in step.columns:
            u = None                     # a quaternion has no unit
        if u is not None:
            u = _units.check_unit(str(u), kinds[n], f"{where}: {n}.units")
            if file_units.setdefault(kinds[n], u) != u:
                raise UserError(f"variables of kind {kinds[n]} use different units", where)
        values = np.asarray(var.values, dtype=float)
        bad = ~np.isfinite(values) & ~(np.isnan(values) if n in lost else False)
        if bad.any():
            first = int(np.flatnonzero(bad)[0])
            raise UserError(f"variable {n!r} is not finite at pose index {first}", where)
        columns[n] = values
    if "pose" in ds.variables:
        columns["pose"] = _netcdf_pose(ds["pose"], where)
    if "line" in ds.variables:
        line = np.asarray(ds["line"].values)
        columns["line"] = np.char.decode(line, "utf-8") if line.dtype.kind == "S" else line.astype(str)
    n = len(columns[names[0]]) if names else ds.sizes.get("pose", 0)
    if "pose" in columns and len(columns["pose"]) != n:
        raise UserError(f"coordinate 'pose' has {len(columns['pose'])} labels for {n} poses", where)
    return csvfile.Table(columns, n), file_units, absent, step


def _netcdf_pose(var, where) -> np.ndarray:
    """The ``pose`` labels as int64: integer-valued, in range, unique."""
    at = f"{where}: variable 'pose'"
    values = np.asarray(var.values).ravel()
    if values.dtype.kind == "u" and values.size and values.max() >= 2 ** 63:
        raise UserError(f"pose label {int(values.max())} is out of range (labels are 64-bit integers)", at)
    if values.dtype.kind == "f":
        bad = ~np.isfinite(values) | (values != np.round(values))
        bad |= (values < -2.0 ** 63) | (values >= 2.0 ** 63)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise UserError(f"pose label {values[i]!r} at index {i} is not an integer", at)
    elif values.dtype.kind not in "iu":
        raise UserError(f"pose labels must be integers, not {values.dtype} values", at)
    labels = values.astype(np.int64)
    uniq, counts = np.unique(labels, return_counts=True)
    if (counts > 1).any():
        raise UserError(f"pose label {int(uniq[np.argmax(counts > 1)])} appears more than once", at)
    return labels


def measurements_csv(mechanism, data: Measurements, header_comment="", omit=()) -> bytes:
    """``data`` as CSV bytes in its own units, with a units comment; without the columns ``omit``
    (a self-calibration file leaves its unmeasured outputs out)."""
    fl = 1.0 / channel_factors(mechanism.input_kinds, mechanism, data.length_unit, data.angle_unit)
    fo = 1.0 / channel_factors(mechanism.output_kinds, mechanism, data.length_unit, data.angle_unit)
    S, V = data.S * fl, data.V * fo
    columns = {"pose": np.asarray(data.pose, dtype=np.int64)}
    columns.update((n, S[:, j]) for j, n in enumerate(mechanism.input_names) if n not in omit)
    columns.update((n, V[:, j]) for j, n in enumerate(mechanism.output_names) if n not in omit)
    comments = [*(header_comment.splitlines() if header_comment else []),
                f"units: length={data.length_unit}, angle={data.angle_unit}"]
    if data.line is None:
        return csv_bytes(columns, comments)
    # Line labels are text: these (small) files are formatted here, floats as repr (shortest, exact).
    out = io.StringIO()
    out.write("".join(f"# {c}\n" for c in comments) + ",".join([*columns, "line"]) + "\n")
    values = list(columns.values())
    for i in range(data.n):
        cells = [str(int(values[0][i]))] + [repr(float(v[i])) for v in values[1:]] + [str(data.line[i])]
        out.write(",".join(cells) + "\n")
    return out.getvalue().encode()


def write_measurements_csv(path, mechanism, data: Measurements, header_comment=""):
    """Write ``data`` as CSV in its own units, with a units comment (atomically)."""
    atomic_write(path, measurements_csv(mechanism, data, header_comment))
