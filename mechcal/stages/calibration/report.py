"""The calibration's part of the printed report."""

from __future__ import annotations

import numpy as np

from ...core.uncertainty import null_space_text
from ...core.units import small_length


def _fmt(x, width=12):
    if not np.isfinite(x):
        return f"{'-':>{width}}"
    return f"{x:>{width}.6g}"


def unit_of(result) -> str:
    """The unit the residuals are reported in (length, or length / angle)."""
    lu = result.length_unit
    return lu if set(result.constraint_kinds) == {"length"} else f"{lu} / {result.angle_unit}"


def report_lines(result, correlation_threshold: float = 0.9) -> list[str]:
    """The calibration's lines of the report (validation last: :func:`validation_lines`).

    Parameters
    ----------
    correlation_threshold : float
        Correlations whose magnitude exceeds this are listed.
    """
    r = result
    unit = unit_of(r)
    n = len(r.pose)
    out = []
    n_eq = r.n_equations or r.residual.size
    out.append(f"mechcal {r.provenance.get('mechcal_version', '')}: {r.mechanism}, "
               f"{r.provenance.get('data_source', '')} ({n} poses, {n_eq} equations), "
               f"{int(r.free.sum())} of {len(r.free)} parameters free")
    if r.verdict is not None:
        out.append(f"Verdict: {r.verdict.text()}")
    if r.outputs is not None:
        est = np.isfinite(r.outputs.value).any(axis=1)
        out.append(f"Self-calibration: the unmeasured outputs of {int(est.sum())} of {n} poses are "
                   f"estimated with the parameters (v_estimated in results.nc)")
    if r.loss is not None and not r.loss.linear:
        out.append(f"Robust fit: loss {r.loss.name}, scale {r.loss.c:.4g} (whitened units); "
                   f"{int(np.sum(r.weights < 0.5))} pose(s) weighted below 0.5")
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
    nulls = "" if not r.null_space else "; not determined by the data: " + null_space_text(r.null_space)
    out.append(f"Rank {r.rank} of {int(r.free.sum())}{nulls}")
    if r.accuracy is not None:
        a = r.accuracy
        nominal = ("" if not np.isfinite(a.nominal)
                   else f" (the nominal design: {small_length(a.nominal, a.unit)})")
        out.append(f"Predicted positioning error at the calibration poses: "
                   f"{small_length(a.calibrated, a.unit)} RMS{nominal}")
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
    if r.invariants is not None:
        out += invariant_lines(r.invariants)
    return out


def invariant_lines(inv) -> list[str]:
    """The gauge-invariant quantities, value ± standard error."""
    out = ["", "Gauge-invariant quantities (estimable whatever the gauge):",
           f"  {'name':<14} {'value':>14} {'std error':>12}  unit"]
    for name, value, se, unit, note in zip(inv.names, inv.values, inv.std_error, inv.units, inv.notes):
        se_txt = _fmt(se) if not note else f"{'-':>12}"
        out.append(f"  {name:<14} {value:>14.8g} {se_txt}  {unit}" + (f"   ({note})" if note else ""))
    return out


def validation_lines(result) -> list[str]:
    """Held-out residuals before and after, where the calibration had validation data."""
    v = result.validation
    if v is None:
        return []
    (rb, mb), (ra, ma) = v.before, v.after
    return ["", f"Validation ({v.source}, {len(v.pose)} poses), {unit_of(result)}:",
            f"  before (design values): rms {rb:.4g}  max {mb:.4g}",
            f"  after calibration:      rms {ra:.4g}  max {ma:.4g}"]


