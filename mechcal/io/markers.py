"""Lost markers in a data file: the empty cells of a marker's columns (motion capture loses markers).

A mechanism's measured points (its frames, :mod:`mechcal.core.frames`) are
markers; a file may leave any of a marker's cells empty in a pose: that
marker's three equations are dropped for that pose (its coordinates are NaN
in ``Measurements.V``; the calibration gives them zero residual and zero
Jacobian and does not count them).  A pose with every marker empty measures
nothing: an error naming its line.  The count is reported as a warning.
"""

from __future__ import annotations

from ..core.data import drop_lost_markers, marker_groups
from ..errors import UserError, warn

__all__ = ["marker_columns", "check_lost_markers"]


def marker_columns(mechanism, absent=()) -> set:
    """The output columns that may have empty cells (the measured points' positions)."""
    names = mechanism.output_names
    return {names[j] for cols in marker_groups(mechanism, absent) for j in cols}


def check_lost_markers(mechanism, V, absent, where: str, locate):
    """``V`` with each partly empty marker wholly NaN; warn with the count; a pose with none left is an error.

    ``locate(row) -> where`` names a row (the line of a CSV file).
    """
    V, lost = drop_lost_markers(mechanism, V, absent)
    if not lost.size or not lost.any():
        return V
    groups = marker_groups(mechanism, absent)
    every = lost.all(axis=1)
    if every.any():
        i = int(every.argmax())
        cols = [mechanism.output_names[j] for g in groups for j in g]
        raise UserError(f"every marker is empty ({', '.join(cols)}): the pose measures nothing", locate(i))
    poses = int(lost.any(axis=1).sum())
    warn(f"{where}: {int(lost.sum())} marker reading(s) empty in {poses} of {len(V)} poses: "
         f"those markers' equations are left out of those poses", UserWarning)
    return V
