"""The parts of report.html: the same tables as the text report (:class:`~mechcal.stages.table.Table`),
rendered as HTML, and the paragraphs around them."""

from __future__ import annotations

from html import escape

import numpy as np

from ..plugins import registry
from ..stages.calibration import report as cal
from ..stages.table import Column, Table
from .text import straightness_table


def items_html(items) -> str:
    """Report items as HTML: a table as a table, a line as a paragraph (blank lines dropped)."""
    out = []
    for item in items:
        if isinstance(item, Table):
            out.append(item.html())
        elif item.strip():
            out.append(f"<p>{escape(item.strip())}</p>")
    return "".join(out)


def verdict_box(result) -> str:
    r = result
    code = r.verdict.code if r.verdict is not None else "warning"
    text = r.verdict.text() if r.verdict is not None else "no verdict"
    meaning = cal.verdict_meaning(r)
    return (f'<div class="verdict {code}" id="verdict">Verdict: {escape(text)}'
            + (f'<div class="meaning">{escape(meaning)}</div>' if meaning else "") + "</div>")


def headline(result, ev) -> str:
    """One line under the verdict: the held-out (else the calibration) data's measured outputs."""
    parts = cal.headline(result, [s.errors for s in ev.sets], ev.outputs)
    if not parts:
        return ""
    return "<p class='headline'>" + "".join(f"<b>{escape(t)}</b>" if bold else escape(t)
                                            for t, bold in parts) + "</p>"


def error_tables(result, ev) -> str:
    """The measured outputs' errors, the constraint residuals where they differ, the worst poses."""
    errors = [s.errors for s in ev.sets]
    primary = cal.output_error_table(result, errors, ev.outputs)
    items = [primary] if primary is not None else []
    if errors and (primary is None or ev.outputs.through_model):
        items.append(cal.constraint_table(result, errors, secondary=primary is not None))
    first = next((e for e in errors if e.role == "calibration"), None) or \
        cal.SetErrors("calibration", result.pose, result.residual)
    worst = cal.worst_pose_table(result, first, ev.outputs)
    items += [worst] if worst is not None else []
    acc = cal.accuracy_line(result, errors)
    return items_html(items + [acc])


def summary_table(result, ev) -> str:
    t = straightness_table(result, ev)
    return t.html() if t is not None else "<p class='muted'>No data sets.</p>"


def condition_section(result) -> str:
    """The iterations, the singular values, one calibrability C (the others on demand), the rank."""
    r = result
    lines = cal.condition_lines(r)
    head, others = cal.calibrability_lines(r)
    out = [cal.iteration_table(r).html()]
    for line in lines:
        if line == head:
            out.append(f"<p>{escape(head)}</p><details><summary>C in the other conventions</summary>"
                       f"<p>{escape(others)}</p></details>")
        elif line.strip() != others:
            out.append(f"<p>{escape(line.strip())}</p>")
    return "".join(out)


def parameter_section(result, truth=None, threshold: float = 0.9, mechanism=None, groups=None) -> str:
    """The parameter table (grouped by ``groups``), the strong correlations, and the truth where the
    data are simulated."""
    from .truth import truth_table

    out = cal.parameter_table(result, groups).html()
    corr = result.correlation
    names = result.parameter_names
    pairs = sorted(((abs(corr[i, j]), names[i], names[j], corr[i, j]) for i in range(len(names))
                    for j in range(i + 1, len(names))
                    if np.isfinite(corr[i, j]) and abs(corr[i, j]) > threshold), reverse=True)
    if pairs:
        out += (f"<p>Correlations above {threshold:g}: " + ", ".join(
            f"<span class='strong'>{escape(a)}~{escape(b)} {c:+.3f}</span>" for _, a, b, c in pairs) + "</p>")
    if truth is not None:
        out += truth_table(result, truth, mechanism).html()
    return out


def invariant_section(result) -> str:
    return cal.invariant_table(result.invariants).html() if result.invariants is not None else ""


def stage_sections(result) -> dict:
    """Each stage's part of the report by stage name (its lines as paragraphs, its tables as tables)."""
    stages = registry().by_kind["stage"]
    return {name: items_html(stages[name].cls.report_section(outcome, result))
            for name, outcome in result.stages.items()}


def provenance_table(result, when: str) -> str:
    t = Table([Column("item", align="left"), Column("value", align="left")], css="provenance")
    for k, v in result.provenance.items():
        if v not in ("", None):
            t.add(str(k), str(v))
    t.add("report_time", f"{when} (UTC)")
    return t.html()
