"""What every figure of report.html is drawn with: figures without pyplot, units for small errors, keys.

Stages draw their own figures (``Stage.figures``) with these; the report
draws the calibration's.  matplotlib is imported only when a figure is made.
"""

from __future__ import annotations

import numpy as np

from ..core.units import factor, kind_of

#: At most this many poses are drawn in one panel (evenly spaced by row).
MAX_DRAWN = 4000
#: Width of a full-width figure, inches (at :data:`DPI`).
WIDTH = 10.0
DPI = 100
#: Correlations above this magnitude are framed.
STRONG = 0.9


def new_figure(height: float = 4.2, width: float = WIDTH):
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), dpi=DPI, layout="constrained")


def display_unit(values, unit: str) -> tuple[float, str]:
    """``(multiplier, label)`` that shows ``values`` (in ``unit``) in µm or mm, µrad or mrad."""
    kind_small = {"length": ("um", "µm", "mm"), "angle": ("urad", "µrad", "mrad")}
    small, label, large = kind_small[kind_of(unit)]
    f = factor(unit, small)
    peak = np.nanmax(np.abs(values)) * f if np.size(values) and np.isfinite(values).any() else 0.0
    if peak >= 1000:
        return factor(unit, large), large
    return f, label


def drawn(n: int) -> np.ndarray:
    return np.arange(n) if n <= MAX_DRAWN else np.linspace(0, n - 1, MAX_DRAWN).round().astype(int)


def nice(x: float) -> float:
    """A round number near ``x`` (1, 2 or 5 times a power of ten)."""
    if not np.isfinite(x) or x <= 0:
        return 1.0
    e = np.floor(np.log10(x))
    m = x / 10**e
    return float((1 if m < 1.5 else 2 if m < 3.5 else 5 if m < 7.5 else 10) * 10**e)


def arrow_key(ax, q, length: float, label: str) -> None:
    """The reference arrow, in the empty strip that :func:`_workspace_axes` leaves below the poses."""
    key = ax.quiverkey(q, 0.86, 0.035, length, f"{length:g} {label}", labelpos="W", coordinates="axes",
                       fontproperties={"size": 8})
    key.text.set_backgroundcolor("white")
