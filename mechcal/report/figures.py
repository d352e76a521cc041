"""The calibration's figures for report.html (matplotlib, imported only when a report is written).

Every function takes the Result (and the :class:`~mechcal.report.evidence.Evidence`)
and returns a :class:`matplotlib.figure.Figure`, or None where it has nothing
to show.  Figures are made without pyplot (no global backend is chosen: the
Agg canvas renders them), errors are drawn in µm (µrad for angles), or mm
where they are that large, and every axis names its unit.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..core.units import factor
from ..stages.calibration.report import channel_unit, distance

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
    from ..core.units import kind_of

    small, label, large = kind_small[kind_of(unit)]
    f = factor(unit, small)
    peak = np.nanmax(np.abs(values)) * f if np.size(values) and np.isfinite(values).any() else 0.0
    if peak >= 1000:
        return factor(unit, large), large
    return f, label


def _drawn(n: int) -> np.ndarray:
    return np.arange(n) if n <= MAX_DRAWN else np.linspace(0, n - 1, MAX_DRAWN).round().astype(int)


def _edges(values) -> np.ndarray:
    """Common bin edges for the data sets of one histogram."""
    v = values[np.isfinite(values)]
    if v.size == 0:
        return np.linspace(-1, 1, 11)
    lo, hi = float(v.min()), float(v.max())
    hi = hi if hi > lo else lo + 1.0
    return np.linspace(lo, hi, min(50, max(10, int(2 * np.sqrt(v.size)))) + 1)


def _nice(x: float) -> float:
    """A round number near ``x`` (1, 2 or 5 times a power of ten)."""
    if not np.isfinite(x) or x <= 0:
        return 1.0
    e = np.floor(np.log10(x))
    m = x / 10**e
    return float((1 if m < 1.5 else 2 if m < 3.5 else 5 if m < 7.5 else 10) * 10**e)


def _panel_vectors(fig, ax, xy, uv, unit, title, names):
    """Arrows ``uv`` (data unit ``unit``) at positions ``xy``, coloured by their length."""
    mult, label = display_unit(uv, unit)
    uv = uv * mult
    mag = np.hypot(uv[:, 0], uv[:, 1])
    extent = float(np.ptp(xy, axis=0).max()) or 1.0
    peak = float(np.nanpercentile(mag, 98)) if mag.size else 1.0
    scale = (peak or 1.0) / (0.07 * extent)          # the 98th percentile arrow: 7 % of the field
    q = ax.quiver(xy[:, 0], xy[:, 1], uv[:, 0], uv[:, 1], mag, angles="xy", scale_units="xy",
                  scale=scale, cmap="viridis", width=0.004)
    arrow_key(ax, q, _nice(peak), label)
    fig.colorbar(q, ax=ax, label=f"error ({label})", shrink=0.8, location="bottom", aspect=30)
    ax.set_title(title, loc="left", fontsize=10)
    _workspace_axes(ax, names, unit_of_positions=names[2])


def arrow_key(ax, q, length: float, label: str) -> None:
    """The reference arrow, in the empty strip that :func:`_workspace_axes` leaves below the poses."""
    key = ax.quiverkey(q, 0.86, 0.035, length, f"{length:g} {label}", labelpos="W", coordinates="axes",
                       fontproperties={"size": 8})
    key.text.set_backgroundcolor("white")


def _workspace_axes(ax, names, unit_of_positions):
    ax.set_xlabel(f"{names[0]} ({unit_of_positions})")
    ax.set_ylabel(f"{names[1]} ({unit_of_positions})")
    ax.set_aspect("equal", adjustable="box")
    ax.margins(x=0.06, y=0.14)


def _panel_sizes(fig, ax, xy, size, unit, title, names, what):
    mult, label = display_unit(size, unit)
    sc = ax.scatter(xy[:, 0], xy[:, 1], c=size * mult, cmap="viridis", s=18)
    fig.colorbar(sc, ax=ax, label=f"{what} ({label})", shrink=0.8, location="bottom", aspect=30)
    ax.set_title(title, loc="left", fontsize=10)
    _workspace_axes(ax, names, unit_of_positions=names[2])


def error_vectors(result, ev, role: str, compensated=None):
    """Error vectors of one data set over the measured positions, before and after (and compensated).

    ``compensated`` : ``(label, residual (n, m))`` after a compensation, optional.
    """
    view = ev.get(role)
    if view is None or view.position is None or view.position.shape[1] < 2:
        return None
    e = view.errors
    pos = list(ev.outputs.position[:2]) if ev.outputs is not None else []
    arrows = bool(pos) and e.outputs is not None and np.isfinite(e.outputs[:, pos]).all(axis=1).any()
    if arrows:       # the measured outputs' position errors (never those of unmeasured outputs)
        panels = [("before calibration", None if e.outputs_before is None else e.outputs_before[:, pos]),
                  ("after calibration", e.outputs[:, pos])]
        if compensated is not None and ev.vector:
            panels.append((compensated[0], compensated[1][:, list(ev.vector)]))
        poses = np.flatnonzero(np.isfinite(e.outputs[:, pos]).all(axis=1))
    elif e.measures_outputs or (ev.outputs is not None and not ev.outputs.through_model):
        return None  # the outputs measured here are not a position: nothing to draw over the workspace
    else:
        panels = [("before calibration", e.before), ("after calibration", e.after)]
        poses = np.arange(len(e.pose))
    panels = [(t, r) for t, r in panels if r is not None]
    rows = poses[_drawn(len(poses))]
    xy = view.position[rows][:, :2]
    names = (*view.position_names[:2], result.length_unit)
    fig = new_figure(4.8 if len(panels) < 3 else 4.0)
    axes = fig.subplots(1, len(panels), squeeze=False)[0]
    n_note = "" if len(rows) == len(e.pose) else f", {len(rows)} of {len(e.pose)} poses drawn"
    for ax, (title, r) in zip(axes, panels):
        r = r[rows]
        if arrows:
            _panel_vectors(fig, ax, xy, r, result.length_unit, title + n_note, names)
        else:
            lengths = [j for j, k in enumerate(result.constraint_kinds) if k == "length"]
            size = np.sqrt(np.mean(r[:, lengths] ** 2, axis=1)) if lengths else np.abs(r).max(axis=1)
            _panel_sizes(fig, ax, xy, size, result.length_unit, title + n_note, names,
                         "RMS of the constraint residuals (no output measured)")
    source = Path(view.source).name if view.source and not view.source.startswith("<") else role
    fig.suptitle(f"Errors over the workspace, {role} data ({source}): before = at the design values",
                 fontsize=11)
    return fig


def residual_histograms(result, ev):
    """Histograms of the residuals after calibration, per channel, each data set overlaid."""
    m = len(result.constraint_names)
    if not ev.sets or m == 0:
        return None
    cols = min(m, 3)
    nrow = int(np.ceil(m / cols))
    fig = new_figure(2.8 * nrow + 0.4)
    axes = fig.subplots(nrow, cols, squeeze=False).ravel()
    explicit = ev.outputs is not None and not ev.outputs.through_model
    for j, name in enumerate(result.constraint_names):
        ax, unit = axes[j], channel_unit(result, j)
        # an explicit mechanism's channel is an output: only where the pose measures it
        values = [_measured_channel(s.errors, ev.outputs, name) if explicit else s.errors.after[:, j]
                  for s in ev.sets]
        if not any(np.isfinite(v).any() for v in values):
            ax.text(0.5, 0.5, f"{name}: not measured", ha="center", va="center", transform=ax.transAxes)
            ax.set_axis_off()
            continue
        mult, label = display_unit(np.concatenate(values), unit)
        edges = _edges(np.concatenate(values) * mult)
        for s, v in zip(ev.sets, values):
            v = v[np.isfinite(v)] * mult
            ax.hist(v, bins=edges, histtype="stepfilled", alpha=0.45, density=True,
                    label=f"{s.role} ({v.size})")
        ax.set_xlabel(f"{name} residual ({label})")
        ax.set_ylabel(f"density (1/{label})")
    for ax in axes[m:]:
        ax.set_visible(False)
    axes[0].legend(fontsize=8)
    fig.suptitle("Residuals after calibration (measured - computed)", fontsize=11)
    return fig


def _measured_channel(errors, outputs, name):
    """The errors of output ``name`` where measured (all NaN where not)."""
    if errors.outputs is None or name not in outputs.names:
        return errors.after[:, 0] * np.nan
    return errors.outputs[:, outputs.names.index(name)]


def distance_histogram(result, ev):
    """The distance of each pose's position error after calibration (planar or 3-D), per data set
    (the poses that measure the position)."""
    pos = ev.outputs.position if ev.outputs is not None else ()
    sets = [s for s in ev.sets if pos and s.errors.outputs is not None
            and np.isfinite(distance(s.errors.outputs, pos)).any()]
    if not sets:
        return None
    fig = new_figure(3.0)
    ax = fig.subplots()
    values = [(lambda d: d[np.isfinite(d)])(distance(s.errors.outputs, pos)) for s in sets]
    mult, label = display_unit(np.concatenate(values), result.length_unit)
    edges = _edges(np.concatenate(values) * mult)
    for s, v in zip(sets, values):
        ax.hist(v * mult, bins=edges, histtype="stepfilled", alpha=0.45, density=True,
                label=f"{s.role} ({v.size})")
    ax.set_xlabel(f"distance: length of the error vector ({label})")
    ax.set_ylabel(f"density (1/{label})")
    ax.legend(fontsize=8)
    ax.set_title("Distance errors after calibration", loc="left", fontsize=10)
    return fig


def singular_spectrum(result):
    """The singular values of JᵀJ (unit-norm columns) of every iteration, log scale."""
    sv = result.singular_values
    if sv.size == 0:
        return None
    fig = new_figure(3.6)
    ax, ax2 = fig.subplots(1, 2, width_ratios=[3, 2])
    k = np.arange(1, sv.shape[1] + 1)
    colors = [(0.2 + 0.6 * i / max(len(sv) - 1, 1), 0.3, 0.8 - 0.6 * i / max(len(sv) - 1, 1))
              for i in range(len(sv))]
    for i, (s, c) in enumerate(zip(sv, colors)):
        ax.semilogy(k, np.where(s > 0, s, np.nan), "o-", color=c, ms=4, lw=1,
                    label="design values" if i == 0 else f"iteration {i}")
    ax.set_xlabel("component (descending)")
    ax.set_ylabel(r"singular value of $J^TJ$ (dimensionless)")
    ax.set_xticks(k)
    ax.legend(fontsize=8)
    ax.set_title("Singular spectrum per iteration (unit-norm columns of J)", loc="left", fontsize=10)
    length = set(result.constraint_kinds) == {"length"}
    rms, mx = result.residual_rms, result.residual_max
    # µm on a log scale whatever the first iteration's size (mm at the design values)
    mult, label = ((factor(result.length_unit, "um"), "µm") if length
                   else (1.0, result.length_unit + " / " + result.angle_unit))
    it = np.arange(len(rms))
    ax2.semilogy(it, rms * mult, "o-", label="RMS")
    ax2.semilogy(it, mx * mult, "s--", label="max")
    ax2.set_xlabel("iteration (0: design values)")
    ax2.set_ylabel(f"residual ({label})")
    ax2.set_xticks(it)
    ax2.legend(fontsize=8)
    ax2.set_title("Convergence", loc="left", fontsize=10)
    return fig


def correlation_matrix(result):
    """The correlations of the free parameters; |ρ| above :data:`STRONG` framed in red."""
    free = np.flatnonzero(result.free)
    if free.size < 2:
        return None
    C = result.correlation[np.ix_(free, free)]
    names = [result.parameter_names[j] for j in free]
    size = min(8.0, 2.5 + 0.45 * len(free))
    fig = new_figure(size, size + 1.2)
    ax = fig.subplots()
    im = ax.imshow(C, cmap="RdBu_r", vmin=-1, vmax=1)
    ax.set_xticks(range(len(names)), names, rotation=60, ha="right")
    ax.set_yticks(range(len(names)), names)
    ax.set_xlabel("parameter")
    ax.set_ylabel("parameter")
    from matplotlib.patches import Rectangle

    for i in range(len(names)):
        for j in range(len(names)):
            if not np.isfinite(C[i, j]):
                continue
            strong = i != j and abs(C[i, j]) > STRONG
            if len(names) <= 16:
                ax.text(j, i, f"{C[i, j]:.2f}", ha="center", va="center", fontsize=7,
                        color="white" if abs(C[i, j]) > 0.6 else "black",
                        fontweight="bold" if strong else "normal")
            if strong:
                ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, ec="red", lw=2))
    fig.colorbar(im, ax=ax, label="correlation ρ (dimensionless)", shrink=0.8)
    ax.set_title(f"Correlation of the free parameters (|ρ| > {STRONG:g} framed)", loc="left", fontsize=10)
    return fig
