"""The tables of report.html (the same numbers and rules as the text report)."""

from __future__ import annotations

from html import escape

import numpy as np

from ..plugins import registry
from ..stages.calibration import report as cal
from ..stages.calibration.report import error_text


def _table(head_rows, rows, cls="") -> str:
    """``head_rows``: lists of ``(text, colspan)``; ``rows``: lists of cells (str, or (str, css class))."""
    out = [f"<table class='{cls}'>"]
    for hr in head_rows:
        cells = []
        for t, span, *css in hr:
            attrs = (f" colspan='{span}'" if span > 1 else "") + (f" class='{css[0]}'" if css else "")
            cells.append(f"<th{attrs}>{escape(t)}</th>")
        out.append("<tr>" + "".join(cells) + "</tr>")
    for row in rows:
        cells = []
        for c in row:
            text, css = (c, "") if isinstance(c, str) else c
            cells.append(f"<td class='{css}'>{escape(text)}</td>" if css else f"<td>{escape(text)}</td>")
        out.append("<tr>" + "".join(cells) + "</tr>")
    return "".join(out) + "</table>"


def _num(v, fmt=".4g") -> str:
    return format(v, fmt) if np.isfinite(v) else "-"


def error_table(result, ev) -> str:
    """Every data set's errors before and after, per channel and as a distance (RMS and max)."""
    errors = [s.errors for s in ev.sets]
    if not errors:
        return ""
    head = [[("", 1)] + [(f"{e.role} ({len(e.pose)} poses)", 4, "g") for e in errors],
            [("", 1)] + [(w, 2, "g" if w == "before" else "") for _ in errors for w in ("before", "after")],
            [("channel", 1, "l")] + [(w, 1, "g" if k == 0 else "") for _ in errors
                                     for k, w in enumerate(("RMS", "max", "RMS", "max"))]]
    rows = []
    for label, unit, cells in cal.error_rows(result, errors, ev.columns):
        text = [error_text(v, unit) if " / " not in unit else _num(v) for cell in cells for v in cell]
        rows.append([(label, "l")] + [(t, "g") if k % 4 == 0 else t for k, t in enumerate(text)])
    note = ""
    if ev.columns:
        names = ", ".join(result.constraint_names[j] for j in ev.columns)
        note = (f"<p class='muted'>Measured minus computed. Distance: the length of the "
                f"{cal.distance_label(ev.columns)} error vector ({escape(names)}) of each pose.</p>")
    return _table(head, rows, "errors") + note


def worst_table(result, ev, k: int = cal.WORST) -> str:
    r = result.residual
    if len(r) == 0:
        return ""
    order, size, by = cal.worst_poses(result, ev.columns, k)
    outlier = result.verdict.outliers if result.verdict is not None else np.zeros(len(r), bool)
    head = [[("pose", 1)] + [(n, 1) for n in result.constraint_names]
            + ([("distance", 1)] if ev.columns else []) + [("", 1)]]
    units = [cal.channel_unit(result, j) for j in range(r.shape[1])]
    rows = [[str(result.pose[i])] + [error_text(r[i, j], u) for j, u in enumerate(units)]
            + ([error_text(size[i], result.length_unit)] if ev.columns else [])
            + [("outlier", "strong") if outlier[i] else ""] for i in order]
    return f"<p>Worst poses after calibration (by {escape(by)}; calibration data):</p>" + _table(head, rows)


def straightness_table(result, ev) -> str:
    """Per data set: the headline error before and after, the improvement, the straightness."""
    if not ev.sets:
        return "<p class='muted'>No data sets.</p>"
    lengths = [j for j, k in enumerate(result.constraint_kinds) if k == "length"]
    what = ("distance" if ev.columns else "length channels") if lengths else "all channels"

    def size(res):
        if res is None:
            return None
        if ev.columns:
            return cal.distance(res, ev.columns)
        return res[:, lengths] if lengths else res

    lines = any(s.straightness is not None for s in ev.sets)
    head = [[("data set", 1, "l"), ("poses", 1), ("RMS before", 1), ("RMS after", 1),
             ("max before", 1), ("max after", 1), ("RMS after / before", 1)]
            + ([("straightness before", 1), ("straightness after", 1)] if lines else [])]
    rows = []
    unit = result.length_unit if lengths else cal.unit_of(result)
    for s in ev.sets:
        b, a = size(s.errors.before), size(s.errors.after)
        rb, mb = (cal.rms_max(b.ravel()) if b is not None else (np.nan, np.nan))
        ra, ma = cal.rms_max(a.ravel())
        st = s.straightness or (np.nan, np.nan)
        rows.append([(s.role, "l"), str(len(s.errors.pose)), error_text(rb, unit), error_text(ra, unit),
                     error_text(mb, unit), error_text(ma, unit), _num(ra / rb, ".3g") if rb else "-"]
                    + ([error_text(st[0], unit), error_text(st[1], unit)] if lines else []))
    note = f"<p class='muted'>Errors: the {what} (measured - computed). " + (
        "Straightness: the largest deviation of the errors across a commanded line from their "
        "best-fit line, max over the lines (data with a <code>line</code> column); - where a data set "
        "has no lines.</p>" if lines else "No data set has line labels: no straightness.</p>")
    return _table(head, rows) + note


def condition_section(result) -> str:
    lines = cal.condition_lines(result, wrap=False)
    scale = "dimensionless: residuals whitened by sigma" if result.weighted else cal.unit_of(result)
    lines.append(f"Residual standard deviation {result.sigma_hat:.4g} ({scale}), {result.dof} degrees "
                 f"of freedom; {result.message}")
    return "".join(f"<p>{escape(line.strip())}</p>" for line in lines)


def parameter_table(result, truth=None, threshold: float = 0.9) -> str:
    """Nominal, identified ± standard error, the change (and in standard errors); true values if known."""
    notes = any(p.note for p in result.parameters.values())
    head = [[("name", 1, "l"), ("unit", 1, "l"), ("nominal", 1), ("identified", 1), ("± s.e.", 1),
             ("change", 1), ("change / s.e.", 1)]
            + ([("true", 1, "g"), ("identified - true", 1), ("z", 1)] if truth is not None else [])
            + ([("note", 1, "l")] if notes else [])]
    truth_rows = truth.rows(result) if truth is not None else None
    rows = []
    for j, p in enumerate(result.parameters.values()):
        has_se = np.isfinite(p.std_error) and p.std_error > 0
        row = [(p.name, "l"), (p.unit, "l"), f"{p.nominal:.10g}", f"{p.value:.10g}",
               error_text(p.std_error, p.unit) if has_se else "-", error_text(p.change, p.unit),
               _num(p.change / p.std_error, "+.3g") if has_se else "-"]
        if truth_rows is not None:
            _, _, true, diff, _, z = truth_rows[j]
            row += [(f"{true:.10g}", "g"), error_text(diff, p.unit),
                    (_num(z, "+.2f"), "strong" if np.isfinite(z) and abs(z) > 3 else "")]
        rows.append(row + ([(p.note, "l")] if notes else []))
    out = _table(head, rows, "parameters") + (
        "<p class='muted'>s.e.: standard error, from the residual variance and (JᵀJ)⁻¹; change: "
        "identified - nominal.</p>")
    if truth is not None:
        out += (f"<p class='muted'>True values from {escape(truth.path.name)} (simulated data); "
                f"z = (identified - true) / std error, about 1 where the standard errors are honest."
                + "".join(f" {escape(n[0].upper() + n[1:])}." for n in truth.notes) + "</p>")
    corr = result.correlation
    names = result.parameter_names
    pairs = sorted(((abs(corr[i, j]), names[i], names[j], corr[i, j]) for i in range(len(names))
                    for j in range(i + 1, len(names))
                    if np.isfinite(corr[i, j]) and abs(corr[i, j]) > threshold), reverse=True)
    if pairs:
        out += (f"<p>Correlations above {threshold:g}: " + ", ".join(
            f"<span class='strong'>{escape(a)}~{escape(b)} {c:+.3f}</span>" for _, a, b, c in pairs) + "</p>")
    return out


def invariant_table(result) -> str:
    inv = result.invariants
    if inv is None:
        return ""
    head = [[("invariant", 1), ("unit", 1), ("value", 1), ("± std error", 1), ("note", 1)]]
    rows = [[(n, "l"), (u, "l"), f"{v:.10g}", error_text(se, u) if not note else "-", (note, "l")]
            for n, v, se, u, note in zip(inv.names, inv.values, inv.std_error, inv.units, inv.notes)]
    return "<p>Gauge-invariant quantities (estimable whatever the gauge):</p>" + _table(head, rows)


def stage_sections(result) -> list:
    """Each stage's own report lines (its words, as printed)."""
    stages = registry().by_kind["stage"]
    out = []
    for name, outcome in result.stages.items():
        lines = stages[name].cls.report_section(outcome, result)
        text = "\n".join(lines).strip("\n")
        if text:
            out.append(f"<h2>Stage {escape(name)}: its report</h2><pre>{escape(text)}</pre>")
    return out


def provenance_table(result) -> str:
    rows = [[(str(k), "l"), (str(v), "l")] for k, v in result.provenance.items() if v not in ("", None)]
    return _table([], rows) if rows else ""


def headline(result, ev) -> str:
    """One line under the verdict: the held-out (else the calibration) error before and after."""
    view = ev.get("validation") or (ev.sets[0] if ev.sets else None)
    if view is None or view.errors.before is None:
        return ""
    e = view.errors
    lengths = [j for j, k in enumerate(result.constraint_kinds) if k == "length"]
    if not lengths:
        return ""
    if ev.columns:
        what, b, a = "distance RMS", cal.distance(e.before, ev.columns), cal.distance(e.after, ev.columns)
    else:
        what, b, a = "RMS of the length channels", e.before[:, lengths], e.after[:, lengths]
    (rb, _), (ra, _) = cal.rms_max(b.ravel()), cal.rms_max(a.ravel())
    u = result.length_unit
    return (f"<p class='headline'>{escape(view.role.capitalize())} data ({len(e.pose)} poses), {what}: "
            f"<b>{escape(error_text(rb, u))}</b> at the design values, <b>{escape(error_text(ra, u))}</b> "
            f"after calibration.</p>")
