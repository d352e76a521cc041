"""Reading a results directory back: ``results.nc`` (HDF5 read directly) and ``parameters.csv``.

``mechcal command`` reads results on every call: the variables are read with
h5py (results.nc is netCDF-4, an HDF5 file), without loading xarray and pandas
for what is a few arrays and attributes; :meth:`StoredResults.dataset` opens
the same file as an ``xarray.Dataset`` where the whole is wanted.
"""

from __future__ import annotations

import csv
import hashlib
import io
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import UserError
from .userfiles import check_name, read_bytes, read_text

__all__ = ["StoredResults", "read_stored_results", "results_path"]

RESULTS_FILE = "results.nc"
PARAMETERS_FILE = "parameters.csv"


#: The largest parameters.csv read (a line per parameter).
PARAMETERS_LIMIT = 16 * 2**20


def results_path(path) -> Path:
    """``results.nc`` of a results directory (or the file itself)."""
    path = Path(path)
    check_name(path)
    if path.is_dir():
        return path / RESULTS_FILE
    return path


def _exists(path: Path) -> bool:
    """Whether anything is at ``path`` (a link to nothing counts: reading it says so)."""
    return os.path.lexists(path)


class RecordedAttributes(dict):
    """The global attributes of a results file; a missing one is a :class:`UserError` naming the file
    (results of an older version of mechcal, or a damaged file), never a bare ``KeyError``."""

    def __init__(self, values, path):
        super().__init__(values)
        self.path = str(path)

    def __missing__(self, key):
        raise UserError(f"results.nc has no attribute {key!r} (not written by this version of mechcal, "
                        f"or damaged)", self.path)


@dataclass(frozen=True)
class StoredResults:
    """The variables and attributes of a results file.

    Attributes
    ----------
    path : Path
        The results.nc read.
    attrs : dict
        Global attributes: str, int or float.
    variables : dict of str to ndarray
        Every variable and coordinate (text decoded to ``str`` arrays).
    sha256 : str
        Of results.nc's bytes.
    parameters_csv : list of dict or None
        The rows of parameters.csv beside it, where there is one.
    """

    path: Path
    attrs: dict
    variables: dict
    sha256: str
    parameters_csv: list | None = None
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    def __contains__(self, name) -> bool:
        return name in self.variables

    def __getitem__(self, name) -> np.ndarray:
        try:
            return self.variables[name]
        except KeyError:
            raise UserError(f"results.nc has no variable {name!r} (not written by this version of "
                            f"mechcal?)", str(self.path)) from None

    def dataset(self):
        """The file as an ``xarray.Dataset`` (loaded into memory, the file closed)."""
        if "ds" not in self._cache:
            import xarray as xr

            raw = read_bytes(self.path)           # the same reader, and the same bytes as read first
            if hashlib.sha256(raw).hexdigest() != self.sha256:
                raise UserError("changed since it was read: read the results again", str(self.path))
            with xr.open_dataset(io.BytesIO(raw), engine="h5netcdf") as ds:
                self._cache["ds"] = ds.load()
        return self._cache["ds"]


def _attr(value):
    if isinstance(value, bytes):
        return value.decode("utf-8", "replace")
    if isinstance(value, np.ndarray):
        if value.size == 1:
            value = value.reshape(-1)[0]
        else:
            return value.tolist()
    if isinstance(value, np.generic):
        value = value.item()
    return value.decode("utf-8", "replace") if isinstance(value, bytes) else value


def _variable(h5, item) -> np.ndarray:
    import h5py

    if h5py.check_string_dtype(item.dtype) is not None:
        return np.array(item.asstr()[()], dtype=str)
    return np.asarray(item[()])


def read_stored_results(path) -> StoredResults:
    """Read ``results.nc`` of a results directory (or the file) and ``parameters.csv`` beside it.

    Raises
    ------
    UserError
        No such directory or file, or not a results file (not HDF5/netCDF-4).
    """
    import h5py

    file = results_path(path)
    where = str(file)
    if not _exists(file):
        what = "no results.nc in this directory" if file.parent.is_dir() and file.name == RESULTS_FILE \
            else "no such results directory or file"
        raise UserError(f"{what} (a results directory of 'mechcal run')", where)
    raw = read_bytes(file, where)
    sha = hashlib.sha256(raw).hexdigest()
    try:
        with h5py.File(io.BytesIO(raw), "r") as h5:
            attrs = {k: _attr(v) for k, v in h5.attrs.items() if not k.startswith("_")}
            variables = {k: _variable(h5, v) for k, v in h5.items() if isinstance(v, h5py.Dataset)}
    except OSError:
        raise UserError("not a results file of mechcal (results.nc is netCDF-4/HDF5)", where) from None
    csv_path = file.parent / PARAMETERS_FILE
    rows = _parameters_csv(csv_path) if _exists(csv_path) else None
    return StoredResults(file, RecordedAttributes(attrs, file), variables, sha, rows)


def _parameters_csv(path: Path) -> list:
    """Rows of parameters.csv as dicts (``identified`` and ``std_error`` as floats)."""
    where = str(path)
    text = read_text(path, where, limit=PARAMETERS_LIMIT)
    reader = csv.DictReader(io.StringIO(text))
    need = ("name", "identified", "std_error", "unit")
    if reader.fieldnames is None or any(k not in reader.fieldnames for k in need):
        raise UserError(f"not a parameters.csv of mechcal (columns {', '.join(need)} expected)", where)
    rows = []
    for lineno, row in enumerate(reader, start=2):
        try:
            value = float(row["identified"])
            se = float(row["std_error"]) if row["std_error"] else math.nan
        except (TypeError, ValueError):
            raise UserError("not a number in 'identified' or 'std_error'",
                            f"{where}: line {lineno}") from None
        rows.append({"name": row["name"], "identified": value, "std_error": se, "unit": row["unit"],
                     "line": lineno})
    return rows
