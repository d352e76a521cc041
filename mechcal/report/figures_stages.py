"""The stages' figures for report.html: the Pareto front, self-calibration, the compensation map.

Like :mod:`.figures`: each returns a Figure or None, without pyplot.
"""

from __future__ import annotations

import numpy as np

from ..core.units import factor
from .figures import _drawn, _nice, arrow_key, display_unit, new_figure


def _nondominated(F: np.ndarray) -> np.ndarray:
    """Mask of the rows of ``F`` (minimised columns) that no other row dominates."""
    ok = np.isfinite(F).all(axis=1)
    G = np.where(ok[:, None], F, np.inf)
    le = (G[:, None, :] <= G[None, :, :]).all(axis=2)
    lt = (G[:, None, :] < G[None, :, :]).any(axis=2)
    dominated = (le & lt).any(axis=0)
    return ok & ~dominated


def pareto(result):
    """The variants' first two objectives per data set: the front, Gauss-Newton, the chosen variant.

    With fewer than three variants (a weighted-sum search returns one) there is no front to
    draw: every objective of the chosen variant beside Gauss-Newton's instead.
    """
    o = result.stages.get("subspace")
    if o is None or not o.F:
        return None
    labels = list(o.objective_labels)
    if len(o.X) < 3 or len(labels) < 2:
        return _variant_bars(result, o)
    from matplotlib.ticker import MaxNLocator

    sets = list(o.F)
    fig = new_figure(3.9)
    axes = fig.subplots(1, len(sets), squeeze=False)[0]
    unit = result.length_unit
    for ax, which in zip(axes, sets):
        F = o.F[which][:, :2]
        gn = o.F_gauss_newton[which][:2]
        if not np.isfinite(F).any():
            ax.set_visible(False)
            continue
        mult, label = display_unit(np.r_[F.ravel(), gn], unit)
        front = _nondominated(F)
        ax.scatter(F[:, 0] * mult, F[:, 1] * mult, s=14, color="0.6", label=f"variants ({len(F)})")
        order = np.argsort(F[front, 0])
        ax.plot(F[front][order, 0] * mult, F[front][order, 1] * mult, "o-", color="tab:blue", ms=4,
                lw=1, label="non-dominated")
        ax.plot(gn[0] * mult, gn[1] * mult, "k*", ms=13, label="Gauss-Newton")
        if o.selected >= 0:
            s = F[o.selected]
            ax.plot(s[0] * mult, s[1] * mult, "o", ms=13, mfc="none", mec="red", mew=2,
                    label=f"chosen (variant {o.selected})")
        ax.set_xlabel(f"{labels[0]} ({label})")
        ax.set_ylabel(f"{labels[1]} ({label})")
        ax.xaxis.set_major_locator(MaxNLocator(4))
        ax.set_title(f"{which} data", loc="left", fontsize=10)
        ax.legend(fontsize=7)
    fig.suptitle(f"Weak-subspace stage: objectives of the variants ({o.optimizer}; rule {o.rule!r})",
                 fontsize=11)
    return fig


def _variant_bars(result, o):
    """Every objective on every data set: Gauss-Newton beside the chosen variant (or the best)."""
    sets = list(o.F)
    labels = list(o.objective_labels)
    k = o.selected if o.selected >= 0 else None
    fig = new_figure(3.6)
    axes = fig.subplots(1, len(sets), squeeze=False)[0]
    for ax, which in zip(axes, sets):
        gn = o.F_gauss_newton[which]
        var = o.F[which][k] if k is not None else np.full(len(labels), np.nan)
        mult, label = display_unit(np.r_[gn, var], result.length_unit)
        x = np.arange(len(labels))
        ax.bar(x - 0.2, gn * mult, 0.4, label="Gauss-Newton", color="0.4")
        ax.bar(x + 0.2, var * mult, 0.4, label=f"chosen (variant {k})" if k is not None else "kept: none",
               color="tab:red")
        ax.set_xticks(x, labels, rotation=20, ha="right", fontsize=8)
        ax.set_xlabel("objective")
        ax.set_ylabel(f"value ({label})")
        ax.set_title(f"{which} data", loc="left", fontsize=10)
    axes[0].legend(fontsize=7, loc="upper left")
    chosen = "the Gauss-Newton solution kept" if k is None else f"variant {k} of {len(o.X)} chosen"
    fig.suptitle(f"Weak-subspace stage ({o.optimizer}; rule {o.rule!r}): {chosen}", fontsize=11)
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


def compensation_map(result):
    """The residual map's correction field over the box of the calibration poses (2 output coordinates)."""
    o = result.stages.get("compensation")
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


def compensation_scores(result):
    """Each method's cross-validated (and validation) RMS and max errors."""
    o = result.stages.get("compensation")
    if o is None or not o.cv:
        return None
    from ..stages.compensation.choose import LABELS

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
