"""The files of a results directory: ``results.nc``, ``parameters.csv``, the report, written as one unit."""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from .atomic import replace_directory

#: What a results directory of an older version (without a manifest) may hold.
RESULT_FILES = ("results.nc", "parameters.csv")
#: The report's files (``report.html``, ``figures/NAME.png``): made by :mod:`mechcal.report`.
REPORT = "report.html"
FIGURES = "figures"


def parameters_csv(result) -> bytes:
    """``parameters.csv``: name, nominal, identified, change, standard error, unit, note."""
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow(["name", "nominal", "identified", "change", "std_error", "unit", "note"])
    for name, nom, val, ch, se, unit, note in result.parameter_table():
        w.writerow([name, repr(float(nom)), repr(float(val)), repr(float(ch)),
                    "" if not np.isfinite(se) else repr(float(se)), unit, note])
    return out.getvalue().encode()


def write_results(result, directory, report: dict | None = None) -> list[Path]:
    """Write ``results.nc`` and ``parameters.csv`` (and the report) into ``directory``, replaced whole.

    Every file is made in memory, written into a fresh directory beside
    ``directory`` and swapped in (:func:`mechcal.io.atomic.replace_directory`):
    a failure or a kill never leaves a mixed set, and the manifest lists them all.

    Parameters
    ----------
    report : dict, optional
        ``{"report.html": bytes, "figures/NAME.png": bytes, ...}``
        (:func:`mechcal.report.report_files`); only those names are accepted.
    """
    report = dict(report or {})
    for name in report:
        if name != REPORT and not (name.startswith(FIGURES + "/") and name.endswith(".png")
                                   and "/" not in name[len(FIGURES) + 1:] and ".." not in name):
            raise ValueError(f"not a report file: {name!r}")
    files = {"results.nc": bytes(result.dataset.to_netcdf(engine="h5netcdf")),
             "parameters.csv": parameters_csv(result), **{k: bytes(v) for k, v in report.items()}}
    return replace_directory(directory, files, owned=RESULT_FILES)
