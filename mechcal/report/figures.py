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
from ..stages.figure_kit import DPI, MAX_DRAWN, STRONG, WIDTH, arrow_key, display_unit, new_figure  # noqa: F401
from ..stages.figure_kit import drawn as _drawn
from ..stages.figure_kit import nice as _nice


def _edges(values) -> np.ndarray:
    """Common bin edges for the data sets of one histogram."""
    v = values[np.isfinite(values)]
    if v.size == 0:
        return np.linspace(-1, 1, 11)
    lo, hi = float(v.min()), float(v.max())
    hi = hi if hi > lo else lo + 1.0
    return np.linspace(lo, hi, min(50, max(10, int(2 * np.sqrt(v.size)))) + 1)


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


def self_calibration(result, ev):
    """The estimated poses (unmeasured outputs) and their standard errors."""
    out = result.outputs
    if out is None:
        return None
    est = np.isfinite(out.value).any(axis=1)
    lengths = [j for j, u in enumerate(out.units) if u == result.length_unit]
    if est.sum() == 0 or len(lengths) < 2:
        return None
    rows = np.flatnonzero(est)
    rows = rows[_drawn(len(rows))]
    a, b = lengths[:2]
    se = np.sqrt(np.nansum(out.std_error[rows][:, lengths] ** 2, axis=1))
    mult, label = display_unit(se, result.length_unit)
    fig = new_figure(4.2, 7.5)
    ax = fig.subplots()
    sc = ax.scatter(out.value[rows, a], out.value[rows, b], c=se * mult, cmap="magma_r", s=18)
    fig.colorbar(sc, ax=ax, label=f"standard error of the estimated position ({label})", shrink=0.9)
    ax.set_xlabel(f"{out.names[a]} ({out.units[a]})")
    ax.set_ylabel(f"{out.names[b]} ({out.units[b]})")
    ax.set_aspect("equal", adjustable="box")
    ax.margins(0.08)
    ax.set_title(f"Self-calibration: estimated poses ({int(est.sum())} of {len(est)})", loc="left",
                 fontsize=10)
    return fig


def cross_validation(result):
    """``select: cross_validation``: the held-out error of every candidate free set, the one chosen."""
    sel = result.selection
    if sel is None:
        return None
    fig = new_figure(3.6, 7.5)
    ax = fig.subplots()
    ok = np.isfinite(sel.error)
    se = np.where(np.isfinite(sel.error_se[ok]), sel.error_se[ok], 0.0)
    ax.errorbar(sel.n_free[ok], sel.error[ok], yerr=se, fmt="o-", ms=3, color="0.3", ecolor="0.6", capsize=2,
                label="held-out poses")
    pick = int(np.flatnonzero(sel.n_free == sel.selected)[0])
    ax.plot([sel.selected], [sel.error[pick]], "o", color="tab:red", ms=7,
            label=f"chosen: {sel.selected} parameters")
    ax.set_xlabel(f"free parameters (the frames first, then the best determined; {sel.folds} folds)")
    ax.set_ylabel("mean whitened squared residual (1)")
    ax.legend(fontsize=8)
    ax.set_title("How many parameters the data support (cross-validation)", loc="left", fontsize=10)
    return fig

