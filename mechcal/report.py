"""The text summary printed by ``mechcal run``."""

from __future__ import annotations

import numpy as np


def _fmt(x, width=12):
    if not np.isfinite(x):
        return f"{'-':>{width}}"
    return f"{x:>{width}.6g}"


def format_report(result, correlation_threshold: float = 0.9) -> str:
    """A readable report of a :class:`~mechcal.core.result.Result`.

    Parameters
    ----------
    correlation_threshold : float
        Correlations whose magnitude exceeds this are listed.
    """
    r = result
    lu = r.length_unit
    unit = lu if set(r.constraint_kinds) == {"length"} else f"{lu} / {r.angle_unit}"
    n = len(r.pose)
    out = []
    out.append(f"mechcal {r.provenance.get('mechcal_version', '')}: {r.mechanism}, "
               f"{r.provenance.get('data_source', '')} ({n} poses, {r.residual.size} equations), "
               f"{int(r.free.sum())} of {len(r.free)} parameters free")
    if r.identifiability is not None:
        out.append("")
        out.append(r.identifiability.text())
    out.append("")
    out.append(f"Iterations (residual = measured - computed, {unit}):")
    out.append(f"  {'iteration':>9} {'rms':>12} {'max':>12}")
    for i, (rms, mx) in enumerate(zip(r.residual_rms, r.residual_max)):
        out.append(f"  {i:>9} {_fmt(rms)} {_fmt(mx)}")
    out.append(f"Stop: {r.message} (status {int(r.status)}, {r.n_iterations} iterations, "
               f"{r.nfev} evaluations)")
    out.append("")
    sv = r.singular_values[-1]
    out.append("Singular values of JᵀJ at the solution (unit-norm columns of J):")
    out.append("  " + "  ".join(f"{s:.3g}" for s in sv))
    c = r.calibrability
    out.append(f"Calibrability C = cond(JᵀJ): {c['own_units']:.3g} in the parameters' units "
               f"({', '.join(sorted(set(r.parameter_units)))}), {c['si']:.3g} in m and rad, "
               f"{c['scaled']:.3g} with unit-norm columns")
    out.append(f"Rank {r.rank} of {int(r.free.sum())}"
               + ("" if not r.null_space else
                  "; not determined by the data: " + "; ".join(nd.text for nd in r.null_space)))
    scale = "dimensionless: residuals whitened by sigma" if r.weighted else unit
    out.append(f"Residual standard deviation {r.sigma_hat:.4g} ({scale}), {r.dof} degrees of freedom")
    out.append("")
    out.append("Parameters (standard errors from the residual variance and (JᵀJ)⁻¹):")
    out.append(f"  {'name':<10} {'nominal':>14} {'identified':>14} {'change':>12} {'std error':>12}  unit")
    for name, nom, val, ch, se, u, note in r.parameter_table():
        se_txt = _fmt(se) if note == "" else f"{'-':>12}"
        line = f"  {name:<10} {nom:>14.8g} {val:>14.8g} {ch:>12.4g} {se_txt}  {u}"
        if note:
            line += f"   ({note})"
        out.append(line)
    corr = r.correlation
    pairs = []
    p = len(r.parameter_names)
    for i in range(p):
        for j in range(i + 1, p):
            if np.isfinite(corr[i, j]) and abs(corr[i, j]) > correlation_threshold:
                pairs.append((abs(corr[i, j]), r.parameter_names[i], r.parameter_names[j], corr[i, j]))
    if pairs:
        out.append(f"Correlations above {correlation_threshold:g}: "
                   + ", ".join(f"{a}~{b} {c:+.3f}" for _, a, b, c in sorted(pairs, reverse=True)))
    if r.subspace is not None:
        out.append("")
        out.extend(_subspace_report(r.subspace, unit))
    if r.validation is not None:
        v = r.validation
        (rb, mb), (ra, ma) = v.before, v.after
        out.append("")
        out.append(f"Validation ({v.source}, {len(v.pose)} poses), {unit}:")
        out.append(f"  before (design values): rms {rb:.4g}  max {mb:.4g}")
        out.append(f"  after calibration:      rms {ra:.4g}  max {ma:.4g}")
    return "\n".join(out)


def _subspace_report(o, unit) -> list:
    """Variants against the plain Gauss-Newton solution, set by set, with the choice."""
    lines = [f"Subspace stage: {o.message}; {len(o.labels)} free variables "
             f"({', '.join(o.labels)}); selection rule {o.rule!r}"]
    chosen = "the plain Gauss-Newton solution (no variant beats it)" if o.selected < 0 else \
        f"variant {o.selected} of {len(o.X)}"
    lines.append(f"  selected: {chosen}")
    width = max(len(lbl) for lbl in o.objective_labels) + 2
    for which, F in o.F.items():
        lines.append(f"  {which} data, {unit}:{'':<4}" + "".join(
            f"{lbl:>{width + 10}}" for lbl in o.objective_labels))
        gn = o.F_gauss_newton[which]
        lines.append(f"    {'Gauss-Newton':<22}" + "".join(_cell(v, width + 10) for v in gn))
        if o.selected >= 0:
            sel = F[o.selected]
            lines.append(f"    {'selected':<22}" + "".join(_cell(v, width + 10) for v in sel))
            lines.append(f"    {'change':<22}" + "".join(_cell(v, width + 10) for v in sel - gn))
        if len(F) > 1:
            best = [np.nan if np.isnan(col).all() else np.nanmin(col) for col in F.T]
            lines.append(f"    {'best of the variants':<22}" + "".join(_cell(v, width + 10) for v in best))
    if "validation" in o.F and o.selected >= 0:
        dv = o.F["validation"][o.selected] - o.F_gauss_newton["validation"]
        verdict = ("better than" if np.nanmax(dv) < 0 else "worse than" if np.nanmin(dv) > 0
                   else "mixed (better on some norms, worse on others) against")
        lines.append(f"  On the validation data the selected variant is {verdict} plain "
                     f"Gauss-Newton. Tuning fits the calibration set; only errors the model "
                     f"lacks can be compensated, noise cannot.")
    lines.append("  (-: the objective needs line labels that this data set lacks)")
    return lines


def _cell(v, width) -> str:
    return f"{'-':>{width}}" if not np.isfinite(v) else f"{v:>{width}.4g}"
