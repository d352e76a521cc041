"""The weak-subspace stage's figure for report.html: the variants' objectives beside Gauss-Newton's."""

from __future__ import annotations

import numpy as np

from ..figure_kit import display_unit, new_figure


def _nondominated(F: np.ndarray) -> np.ndarray:
    """Mask of the rows of ``F`` (minimised columns) that no other row dominates."""
    ok = np.isfinite(F).all(axis=1)
    G = np.where(ok[:, None], F, np.inf)
    le = (G[:, None, :] <= G[None, :, :]).all(axis=2)
    lt = (G[:, None, :] < G[None, :, :]).any(axis=2)
    dominated = (le & lt).any(axis=0)
    return ok & ~dominated


def pareto(outcome, result):
    """The variants' first two objectives per data set: the front, Gauss-Newton, the chosen variant.

    With fewer than three variants (a weighted-sum search returns one) there is no front to
    draw: every objective of the chosen variant beside Gauss-Newton's instead.
    """
    o = outcome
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
