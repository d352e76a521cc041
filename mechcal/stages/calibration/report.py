"""The calibration's part of the printed report, as a machine-tool engineer reads it.

Small errors are printed in µm and µrad (:func:`mechcal.stages.table.quantity`),
every table through :class:`mechcal.stages.table.Table` (the same object is
the text and the HTML table).  The verdict and what its numbers mean come
first; then the measured outputs' errors of every data set before and after
(:mod:`.report_errors`), the worst poses, the iterations, the calibrability,
and the parameters to the precision their standard errors support.
"""

from __future__ import annotations

import numpy as np

from ...core.uncertainty import null_space_text
from ...core.verdict import explains_limit
from ..table import Column, Table, number, quantity, resolution_of, with_error
from .report_errors import (  # noqa: F401 - the names other report modules take from here
    WORST,
    Outputs,
    SetErrors,
    channel_unit,
    constraint_table,
    distance,
    distance_label,
    headline,
    headline_text,
    output_error_table,
    rms_max,
    unit_of,
    worst_pose_table,
    worst_poses,
)


def error_text(value, unit: str) -> str:
    """A small error in µm or µrad (``-`` where not a number)."""
    return quantity(value, unit)


def verdict_meaning(result) -> str:
    """What the verdict's numbers mean, in a clause (empty without a verdict)."""
    v = result.verdict
    if v is None:
        return ""
    dof = result.dof
    if not v.weighted:
        return (f"(no sigma was given: the residuals' robust spread {v.scale:.3g} is in the data's units and "
                f"is not compared with a noise level; give weights.sigma to have it judged)")
    limit = explains_limit(dof)
    return (f"(\"{v.scale:.3g} times the stated sigma\": the residuals, divided by the measurement noise "
            f"stated in weights.sigma, spread {v.scale:.3g} times as much as that noise alone would (robust "
            f"scale; 1 is noise exactly as stated); noise alone stays below {limit:.3g} with "
            f"{dof} degrees of freedom, so above it the model lacks something or sigma is too small)")


def header_lines(result) -> list[str]:
    """The verdict and what it means, then what was fitted."""
    r = result
    n = len(r.pose)
    n_eq = r.n_equations or r.residual.size
    out = [] if r.verdict is None else [f"Verdict: {r.verdict.text()}", f"  {verdict_meaning(r)}"]
    out.append(f"mechcal {r.provenance.get('mechcal_version', '')}: {r.mechanism}, "
               f"{r.provenance.get('data_source', '')} ({n} poses, {n_eq} equations), "
               f"{int(r.free.sum())} of {len(r.free)} parameters free")
    if r.outputs is not None:
        est = np.isfinite(r.outputs.value).any(axis=1)
        out.append(f"Self-calibration: the unmeasured outputs of {int(est.sum())} of {n} poses are "
                   f"estimated with the parameters (v_estimated in results.nc)")
    if r.loss is not None and not r.loss.linear:
        out.append(f"Robust fit: loss {r.loss.name}, scale {r.loss.c:.4g} (whitened units); "
                   f"{int(np.sum(r.weights < 0.5))} pose(s) weighted below 0.5")
    return out


def accuracy_line(result, errors=()) -> str:
    """The predicted positioning error; beside a measured RMS, that it leaves the probing noise out."""
    a = result.accuracy
    if a is None:
        return ""
    nominal = "" if not np.isfinite(a.nominal) else f" (the nominal design: {quantity(a.nominal, a.unit)})"
    line = (f"Predicted positioning error at the calibration poses: {quantity(a.calibrated, a.unit)} RMS"
            f"{nominal}, from the parameters' uncertainty alone")
    if any(e.role == "validation" and e.measures_outputs for e in errors):
        line += ("; it excludes the probing noise, which the measured validation RMS above includes "
                 "(so the measured RMS is larger by about the noise)")
    return line


def iteration_table(result) -> Table:
    """RMS and max per iteration: in µm where every channel is a length, else whitened (in sigmas)."""
    r = result
    n_eq = r.n_equations or r.residual.size
    lengths = set(r.constraint_kinds) == {"length"}
    stop = (f"Stop: {r.message} (status {int(r.status)}, {r.n_iterations} iterations, "
            f"{r.nfev} evaluations)")
    if lengths:
        t = Table([Column("iteration"), Column("RMS"), Column("max")], css="iterations",
                  title="Iterations (residual = measured - computed):", notes=(stop,))
        for i, (rms, mx) in enumerate(zip(r.residual_rms, r.residual_max)):
            t.add(str(i), quantity(rms, r.length_unit), quantity(mx, r.length_unit))
        return t
    what = "whitened: residuals divided by their sigma" if r.weighted else \
        f"{unit_of(r)} together, no sigma given"
    t = Table([Column("iteration"), Column("RMS", unit="σ" if r.weighted else unit_of(r))], css="iterations",
              title=f"Iterations (RMS of the residuals, {what}; channels of both kinds):", notes=(stop,))
    for i, it in enumerate(r.history):
        t.add(str(i), number(np.sqrt(it.lin.rss / n_eq) if n_eq else np.nan))
    return t


def _c(x) -> str:
    return f"{x:.3g}" if np.isfinite(x) else "inf"


def calibrability_lines(result) -> tuple[str, str]:
    """``(headline, the others)``: C in m and rad (the paper's convention), then the two other conventions."""
    c = result.calibrability
    r = result
    head = (f"Calibrability C = cond(JᵀJ) = {_c(c['si'])} (lengths in m, angles in rad: the paper's "
            f"convention, which compares designs and pose sets; smaller is better)")
    if not np.isfinite(c["si"]):
        head += f"; infinite: rank {r.rank} of {int(r.free.sum())}, the data leave some combinations free"
    others = (f"C in the parameters' own units ({', '.join(sorted(set(r.parameter_units)))}): "
              f"{_c(c['own_units'])}; with unit-norm columns: {_c(c['scaled'])}")
    if np.isfinite(c["scaled"]) and c["scaled"] > 0:
        root = np.sqrt(c["scaled"])
        root = f"{root:.0f}" if 100 <= root < 1e7 else f"{root:.3g}"
        others += (f", so √C = cond(J) = {root}: the data determine the weakest combination of parameters "
                   f"{root} times less well than the strongest")
    return head, others


def condition_lines(result) -> list[str]:
    """The singular values, the calibrability (one headline C, the others on one line) and the rank."""
    r = result
    head, others = calibrability_lines(r)
    nulls = "" if not r.null_space else "; not determined by the data: " + null_space_text(r.null_space)
    scale = "dimensionless: residuals whitened by sigma" if r.weighted else unit_of(r)
    return ["Singular values of JᵀJ at the solution (unit-norm columns of J):",
            "  " + "  ".join(f"{s:.3g}" for s in r.singular_values[-1]),
            head, f"  {others}", f"Rank {r.rank} of {int(r.free.sum())}{nulls}",
            f"Residual standard deviation {r.sigma_hat:.4g} ({scale}), {r.dof} degrees of freedom"]


CHANGE_SE = ("change / s.e.: the change in standard errors; beyond about 3 the data say the machine "
             "differs from its design in that parameter, below about 2 the change may be noise")


def parameter_table(result, groups: dict | None = None) -> Table:
    """Nominal, identified (to its standard error's precision) ± s.e., the change and change / s.e.

    ``groups``: parameter name -> a label (e.g. the joint it belongs to): the rows then come group
    by group, in the order the groups first appear, under their labels.
    """
    r = result
    notes = any(note for *_, note in r.parameter_table())
    cols = [Column("name", align="left"), Column("unit", align="left"), Column("nominal"),
            Column("identified"), Column("± s.e."), Column("change"), Column("change / s.e.")]
    cols += [Column("note", align="left", wrap=True)] if notes else []
    t = Table(cols, css="parameters", title="Parameters (standard errors from the residual variance and "
                                            "(JᵀJ)⁻¹):",
              notes=("identified: to the decimal place of the standard error's second significant digit; "
                     "± s.e.: its standard error; change: identified - nominal; " + CHANGE_SE,))
    rows = r.parameter_table()
    if groups:
        order = list(dict.fromkeys(groups.get(row[0], "") for row in rows))
        rows = sorted(rows, key=lambda row: order.index(groups.get(row[0], "")))
    label = None
    for name, nom, val, ch, se, u, note in rows:
        if groups and groups.get(name, "") != label:
            label = groups.get(name, "")
            t.group(label or "other")
        has_se = note == "" and np.isfinite(se) and se > 0
        value, se_txt = with_error(val, se if has_se else np.nan, u)
        z = ch / se if has_se else np.nan
        row = [name, u, f"{nom:.10g}", value, se_txt, quantity(ch, u, resolution_of(se) if has_se else None),
               number(z, "+.3g")]
        t.add(*row, *((note,) if notes else ()))
    return t


def correlation_line(result, threshold: float = 0.9) -> str:
    corr = result.correlation
    names = result.parameter_names
    p = len(names)
    pairs = [(abs(corr[i, j]), names[i], names[j], corr[i, j]) for i in range(p) for j in range(i + 1, p)
             if np.isfinite(corr[i, j]) and abs(corr[i, j]) > threshold]
    if not pairs:
        return ""
    return f"Correlations above {threshold:g}: " + ", ".join(
        f"{a}~{b} {c:+.3f}" for _, a, b, c in sorted(pairs, reverse=True))


def invariant_table(inv) -> Table:
    """The gauge-invariant quantities: value (to its standard error's precision) ± standard error."""
    notes = any(inv.notes)
    cols = [Column("name", align="left"), Column("unit", align="left"), Column("value"), Column("± s.e.")]
    cols += [Column("note", align="left", wrap=True)] if notes else []
    t = Table(cols, css="invariants", title="Gauge-invariant quantities (estimable whatever the gauge):")
    for name, value, se, unit, note in zip(inv.names, inv.values, inv.std_error, inv.units, inv.notes):
        v, s = with_error(value, np.nan if note else se, unit)
        t.add(name, unit, v, s, *((note,) if notes else ()))
    return t


def report_items(result, correlation_threshold: float = 0.9, errors=(), outputs: Outputs | None = None,
                 groups: dict | None = None) -> list:
    """The calibration's part of the report: lines (str) and tables (Table), in order.

    Parameters
    ----------
    correlation_threshold : float
        Correlations whose magnitude exceeds this are listed.
    errors : sequence of SetErrors
        The data sets' errors before and after (the calibration data first).
    outputs : Outputs, optional
        The mechanism's outputs (without them: the constraint residuals only).
    """
    r = result
    out: list = header_lines(r)
    head = headline_text(headline(r, errors, outputs))
    if head:
        out += ["", head]
    primary = output_error_table(r, errors, outputs)
    if primary is not None:
        out += ["", primary]
    if errors and (primary is None or outputs.through_model):
        out += ["", constraint_table(r, errors, secondary=primary is not None)]
    cal = next((e for e in errors if e.role == "calibration"), None)
    if cal is None:
        cal = SetErrors("calibration", r.pose, r.residual)
    worst = worst_pose_table(r, cal, outputs)
    if worst is not None:
        out += ["", worst]
    acc = accuracy_line(r, errors)
    if acc:
        out += ["", acc]
    if r.identifiability is not None:
        out += ["", r.identifiability.text()]
    out += ["", iteration_table(r), ""] + condition_lines(r)
    out += ["", parameter_table(r, groups)]
    corr = correlation_line(r, correlation_threshold)
    if corr:
        out.append(corr)
    if r.invariants is not None:
        out += ["", invariant_table(r.invariants)]
    return out


__all__ = ["report_items", "header_lines", "verdict_meaning", "accuracy_line",
           "iteration_table", "condition_lines", "calibrability_lines", "parameter_table", "invariant_table",
           "correlation_line", "error_text", "CHANGE_SE"]
