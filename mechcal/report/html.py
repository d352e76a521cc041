"""``report.html``: one self-contained page (figures embedded as base64 PNG, no external address).

:func:`report_files` returns the page and a PNG of every figure
(``figures/NAME.png``), as bytes for :func:`mechcal.io.results.write_results`
to write with results.nc, in the same directory swap.
"""

from __future__ import annotations

import base64
import io
from html import escape

from .._version import __version__
from ..errors import warn
from ..plugins import registry
from ..stages.calibration import report as cal
from . import figures
from .evidence import collect, mechanism_of
from .html_parts import (
    condition_section,
    error_tables,
    headline,
    invariant_section,
    parameter_section,
    provenance_table,
    stage_sections,
    summary_table,
    verdict_box,
)
from .text import format_report, report_time

STYLE = """
body{font-family:system-ui,-apple-system,"Segoe UI",Helvetica,Arial,sans-serif;margin:0 auto;max-width:1060px;
padding:16px 24px;color:#1d1d1f;line-height:1.4}
h1{font-size:1.5em;margin:.2em 0}h2{font-size:1.2em;margin-top:1.6em;border-bottom:1px solid #ccc}
table{border-collapse:collapse;margin:.5em 0;font-size:.85em}
th,td{padding:2px 6px;text-align:right;border-bottom:1px solid #e4e4e4;white-space:nowrap}
th{background:#f3f3f3;white-space:normal}th[colspan]{text-align:center}td.l,th.l{text-align:left}
td.g,th.g{border-left:1px solid #bbb}.headline{font-size:1.05em}
.verdict{padding:10px 14px;border-radius:6px;margin:10px 0;font-weight:600}
.explains{background:#e3f4e1;border:1px solid #6bb26b}.warning{background:#fff4d6;border:1px solid #d9a400}
.fails{background:#fde2e1;border:1px solid #d9534f}
figure{margin:1em 0}figure img{max-width:100%;height:auto;border:1px solid #eee}
figcaption{font-size:.85em;color:#555}.strong{color:#b00;font-weight:600}.muted{color:#777}
pre{background:#f8f8f8;padding:8px;overflow-x:auto;font-size:.8em}
div.table{max-width:100%;overflow-x:auto}td.w,th.w{white-space:normal;text-align:left;min-width:16em}
tr.group th{background:#fafafa;font-weight:600}
.verdict .meaning{font-weight:400;font-size:.9em;margin-top:4px}
details summary{cursor:pointer;color:#555}
"""


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", metadata={"Software": None})
    return buf.getvalue()


def _figures(result, ev) -> list:
    """``[(name, caption, figure or None)]`` in the order of the page."""
    out = []
    for s in ev.sets:
        if s.role in ("calibration", "validation"):
            out.append((f"errors_{s.role}", f"Error vectors over the {s.role} poses before and after "
                        f"calibration (arrows to the scale of the key, colour: their length)",
                        lambda s=s: figures.error_vectors(result, ev, s.role, s.compensated)))
    out += [("residual_histograms", "Residuals after calibration, per channel",
             lambda: figures.residual_histograms(result, ev)),
            ("distance_histogram", "Distance errors after calibration",
             lambda: figures.distance_histogram(result, ev)),
            ("singular_spectrum", "Singular values per iteration (log scale) and the residuals per iteration",
             lambda: figures.singular_spectrum(result)),
            ("correlation", f"Correlations of the free parameters; |ρ| > {figures.STRONG:g} framed",
             lambda: figures.correlation_matrix(result)),
            ("cross_validation", "How many parameters the data support: the held-out error of each "
                                 "candidate free set (parameters: {select: cross_validation})",
             lambda: figures.cross_validation(result)),
            ("self_calibration", "Self-calibration: the estimated poses",
             lambda: figures.self_calibration(result, ev))]
    stages = registry().by_kind["stage"]
    for name, outcome in result.stages.items():       # each stage draws its own
        out += list(stages[name].cls.figures(outcome, result))
    return out


def _render(result, ev):
    """``(pngs by name, [(name, caption)], notes)``: a figure that fails is a note (and a warning)."""
    pngs, shown, notes = {}, [], []
    for name, caption, make in _figures(result, ev):
        try:
            fig = make()
            if fig is None:
                continue
            pngs[name] = _png(fig)
        except Exception as exc:   # a figure is not worth the results: say so, keep the rest
            notes.append(f"figure {name} could not be drawn: {type(exc).__name__}: {exc}")
            warn(notes[-1], UserWarning)
            continue
        shown.append((name, caption))
    return pngs, shown, notes


def _figure_html(name, caption, png) -> str:
    data = base64.b64encode(png).decode("ascii")
    return (f'<figure id="fig-{name}"><img src="data:image/png;base64,{data}" alt="{escape(caption)}" '
            f'data-figure="{name}"><figcaption>{escape(caption)} (figures/{name}.png)</figcaption></figure>')


def report_files(result, mechanism=None, data=None, correlation_threshold: float = 0.9,
                 evidence=None) -> dict:
    """``{"report.html": bytes, "figures/NAME.png": bytes, ...}`` of ``result``.

    Parameters
    ----------
    mechanism, data : optional
        The calibrated mechanism and the data sets by role (or the calibration
        data): the error-vector figures need the measured positions.
    correlation_threshold : float
        Correlations above it are listed (the pipeline's ``report.correlation_threshold``).
    """
    ev = evidence if evidence is not None else collect(result, mechanism, data)
    mech = mechanism or mechanism_of(result)
    truth = ev.truth
    pngs, shown, notes = _render(result, ev)
    figs = dict(shown)

    def fig(name):
        return _figure_html(name, figs[name], pngs[name]) if name in pngs else ""

    r = result
    when = report_time()
    head = cal.header_lines(r)[2:] if r.verdict is not None else cal.header_lines(r)
    body = [f"<h1>Calibration of {escape(r.mechanism)}</h1>", verdict_box(r), headline(r, ev),
            "".join(f"<p>{escape(line)}</p>" for line in head),
            "<h2>Errors before and after calibration</h2>", error_tables(r, ev)]
    body += [fig(f"errors_{s.role}") for s in ev.sets]
    body += [fig("residual_histograms"), fig("distance_histogram")]
    body += ["<h2>Validation and straightness</h2>", summary_table(r, ev)]
    body += ["<h2>Iterations and condition</h2>", fig("singular_spectrum"), condition_section(r)]
    body += ["<h2>Parameters</h2>", parameter_section(r, truth, correlation_threshold, mech, ev.groups),
             fig("correlation")]
    body.append(fig("cross_validation"))
    if r.outputs is not None or r.invariants is not None:
        body += ["<h2>Self-calibration</h2>", fig("self_calibration"), invariant_section(r)]
    stages = registry().by_kind["stage"]
    for name, html in stage_sections(r).items():        # every stage under its own title, figures first
        cls = stages[name].cls
        own = "".join(fig(f[0]) for f in cls.figures(r.stages[name], r))
        if own or html:
            body += [f"<h2>{escape(cls.title or 'Stage ' + name)}</h2>", own, html]
    text = format_report(r, correlation_threshold, mechanism=mech, evidence=ev, now=when)
    body += ["<h2>The text report</h2>", f"<details><summary>as printed by mechcal run</summary>"
             f"<pre>{escape(text)}</pre></details>", "<h2>Provenance</h2>", provenance_table(r, when)]
    if notes or ev.notes:
        body.append("<h2>Notes</h2>" + "".join(f"<p class='muted'>{escape(n)}</p>"
                                                for n in (*ev.notes, *notes)))
    page = ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<meta name=\"generator\" content=\"mechcal {escape(__version__)}\">"
            f"<title>mechcal report: {escape(r.mechanism)}</title><style>{STYLE}</style></head>\n<body>\n"
            + "\n".join(b for b in body if b) + "\n</body></html>\n")
    files = {"report.html": page.encode("utf-8")}
    files.update({f"figures/{name}.png": png for name, png in pngs.items()})
    return files
