"""The files of a results directory: ``results.nc``, ``parameters.csv``, written as one unit."""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from .atomic import replace_directory

#: What a results directory of an older version (without a manifest) may hold.
RESULT_FILES = ("results.nc", "parameters.csv")


def parameters_csv(result) -> bytes:
    """``parameters.csv``: name, nominal, identified, change, standard error, unit, note."""
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow(["name", "nominal", "identified", "change", "std_error", "unit", "note"])
    for name, nom, val, ch, se, unit, note in result.parameter_table():
        w.writerow([name, repr(float(nom)), repr(float(val)), repr(float(ch)),
                    "" if not np.isfinite(se) else repr(float(se)), unit, note])
    return out.getvalue().encode()


def write_results(result, directory) -> list[Path]:
    """Write ``results.nc`` and ``parameters.csv`` into ``directory``, replaced whole.

    Both files are made in memory, written into a fresh directory beside
    ``directory`` and swapped in (:func:`mechcal.io.atomic.replace_directory`):
    a failure or a kill never leaves a mixed pair.
    """
    files = {"results.nc": bytes(result.dataset.to_netcdf(engine="h5netcdf")),
             "parameters.csv": parameters_csv(result)}
    return replace_directory(directory, files, owned=RESULT_FILES)
