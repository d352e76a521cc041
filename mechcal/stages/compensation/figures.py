"""The compensation stage's figures for report.html: the residual map and the methods' errors."""

from __future__ import annotations

import numpy as np

from ...core.units import factor
from ..figure_kit import arrow_key, display_unit, new_figure
from ..figure_kit import nice as _nice


def compensation_map(outcome, result):
    """The residual map's correction field over the box of the calibration poses (2 output coordinates)."""
    o = outcome
    rm = None if o is None else o.residual_map
    if rm is None or rm.space != "outputs" or len(rm.names) < 2:
        return None
    lo = rm.offset + rm.centres.min(axis=0) * rm.scale
    hi = rm.offset + rm.centres.max(axis=0) * rm.scale
    gx, gy = np.meshgrid(np.linspace(lo[0], hi[0], 21), np.linspace(lo[1], hi[1], 17))
    X = np.tile(rm.offset + rm.centres.mean(axis=0) * rm.scale, (gx.size, 1))
    X[:, 0], X[:, 1] = gx.ravel(), gy.ravel()
    try:
        E = rm.field(X)[:, :2] * factor(o.mechanism_unit, result.length_unit)
    except ValueError:
        return None
    mult, label = display_unit(E, result.length_unit)
    E = E * mult
    mag = np.hypot(E[:, 0], E[:, 1])
    extent = float(max(hi[0] - lo[0], hi[1] - lo[1])) or 1.0
    peak = float(np.percentile(mag, 98)) or 1.0
    fig = new_figure(4.2, 7.5)
    ax = fig.subplots()
    q = ax.quiver(X[:, 0], X[:, 1], E[:, 0], E[:, 1], mag, angles="xy", scale_units="xy",
                  scale=peak / (0.05 * extent), cmap="viridis", width=0.003)
    arrow_key(ax, q, _nice(peak), label)
    fig.colorbar(q, ax=ax, label=f"map value e(x) ({label})", shrink=0.9)
    centres = rm.offset + rm.centres * rm.scale
    ax.plot(centres[:, 0], centres[:, 1], ".", color="0.5", ms=3, label="calibration poses")
    ax.set_xlabel(f"{rm.names[0]} ({o.mechanism_unit})")
    ax.set_ylabel(f"{rm.names[1]} ({o.mechanism_unit})")
    ax.set_aspect("equal", adjustable="box")
    ax.margins(x=0.06, y=0.14)
    ax.legend(fontsize=7, loc="lower left")
    ax.set_title(f"Residual map (smoothing {rm.smoothing:.3g}): the output error the model leaves",
                 loc="left", fontsize=9)
    return fig


def compensation_scores(outcome, result):
    """Each method's cross-validated (and validation) RMS and max errors."""
    o = outcome
    if o is None or not o.cv:
        return None
    from .choose import LABELS

    methods = list(o.cv)
    groups = [("CV RMS", [o.cv[m].rms for m in methods]), ("CV max", [o.cv[m].max for m in methods])]
    if o.validation:
        val = [o.validation.get(m) for m in methods]
        groups += [("validation RMS", [np.nan if v is None else v.rms for v in val]),
                   ("validation max", [np.nan if v is None else v.max for v in val])]
    values = np.array([v for _, v in groups], float) * factor(o.mechanism_unit, result.length_unit)
    mult, label = display_unit(values, result.length_unit)
    fig = new_figure(3.4, 7.5)
    ax = fig.subplots()
    width = 0.8 / len(methods)
    x = np.arange(len(groups))
    for k, m in enumerate(methods):
        ax.bar(x + (k - (len(methods) - 1) / 2) * width, values[:, k] * mult, width,
                      label=LABELS.get(m, m) + (" (applied)" if m == o.method else ""),
                      edgecolor="black" if m == o.method else "none")
    ax.set_xticks(x, [g for g, _ in groups])
    ax.set_ylabel(f"output error of the length outputs ({label})")
    ax.set_xlabel("score")
    ax.legend(fontsize=8)
    ax.set_title("Compensation: the methods' errors", loc="left", fontsize=10)
    return fig
