"""The text report printed by ``mechcal run``: the calibration's part, the truth, each stage's part.

Every table goes through :class:`mechcal.stages.table.Table`; :func:`report_items`
gives the report as lines and tables (``report.html`` renders the same
tables), :func:`format_report` as text.
"""

from __future__ import annotations

from datetime import datetime, timezone

import numpy as np

from ..plugins import registry
from ..stages.calibration import report as calibration_report
from ..stages.calibration.report_errors import rms_max
from ..stages.table import Column, Table, number, quantity, text_lines
from .evidence import collect, mechanism_of
from .truth import truth_table


def report_time(now: datetime | None = None) -> str:
    """The date and time of the report, UTC, ISO 8601 (``2025-05-01T09:30:00Z``)."""
    now = now or datetime.now(timezone.utc)
    return now.astimezone(timezone.utc).replace(microsecond=0).strftime("%Y-%m-%dT%H:%M:%SZ")


def report_items(result, correlation_threshold: float = 0.9, *, mechanism=None, data=None,
                 evidence=None, now: str | None = None) -> list:
    """The report as lines (str) and tables (:class:`~mechcal.stages.table.Table`), in order."""
    ev = evidence if evidence is not None else collect(result, mechanism, data)
    out = calibration_report.report_items(result, correlation_threshold, [s.errors for s in ev.sets],
                                          ev.outputs, ev.groups)
    at = next(i for i, x in enumerate(out) if isinstance(x, str) and x.startswith("mechcal "))
    out[at] = f"{out[at]}; report of {now or report_time()}"
    straight = straightness_table(result, ev)
    if straight is not None and any(s.straightness is not None for s in ev.sets):
        out += ["", straight]
    mech = mechanism or mechanism_of(result)
    if ev.truth is not None:
        out += ["", truth_table(result, ev.truth, mech)]
    stages = registry().by_kind["stage"]
    for name, outcome in result.stages.items():
        out.extend(stages[name].cls.report_section(outcome, result))
    out += [f"Note: {n}" for n in ev.notes]
    return out


def format_report(result, correlation_threshold: float = 0.9, *, mechanism=None, data=None,
                  evidence=None, now: str | None = None) -> str:
    """A readable report of a :class:`~mechcal.core.result.Result`.

    Parameters
    ----------
    correlation_threshold : float
        Correlations whose magnitude exceeds this are listed.
    mechanism, data : optional
        The calibrated mechanism and the data sets by role (``mechcal run``
        gives both): then the errors of the measured outputs (through the model
        for an implicit mechanism), the calibration data's errors at the design
        values, the selection data and straightness are in the report too.
    evidence : Evidence, optional
        Already collected (:func:`mechcal.report.evidence.collect`).
    now : str, optional
        The report's date and time (default: now, UTC, ISO 8601).
    """
    return "\n".join(text_lines(report_items(result, correlation_threshold, mechanism=mechanism, data=data,
                                             evidence=evidence, now=now)))



def straightness_table(result, ev) -> Table | None:
    """Per data set: the headline error (distance, else the measured outputs, else the length
    channels) before and after, their ratio, and the straightness where the data have lines."""
    if not ev.sets:
        return None
    outputs = ev.outputs
    pos = list(outputs.position) if outputs is not None else []
    lengths = [j for j, k in enumerate(result.constraint_kinds) if k == "length"]
    lines = any(s.straightness is not None for s in ev.sets)
    cols = [Column("data set", align="left"), Column("poses"), Column("errors", align="left"),
            Column("RMS before"), Column("RMS after"), Column("max before"), Column("max after"),
            Column("after / before")]
    cols += [Column("straightness before"), Column("straightness after")] if lines else []
    t = Table(cols, css="summary", title="Per data set: the errors before and after, and straightness:")
    for s in ev.sets:
        e = s.errors
        unit = result.length_unit
        if e.measures_outputs and pos and np.isfinite(e.outputs[:, pos]).all(axis=1).any():
            what = "distance"
            b = None if e.outputs_before is None else calibration_report.distance(e.outputs_before, pos)
            a = calibration_report.distance(e.outputs, pos)
        elif lengths:
            what = "constraints (lengths)"
            b, a = (None if e.before is None else e.before[:, lengths]), e.after[:, lengths]
        else:
            what, unit = "all channels", calibration_report.unit_of(result)
            b, a = e.before, e.after
        (rb, mb) = rms_max(np.ravel(b)) if b is not None else (np.nan, np.nan)
        ra, ma = rms_max(np.ravel(a))
        st = s.straightness or (np.nan, np.nan)
        cells = [quantity(v, unit) if " / " not in unit else number(v) for v in (rb, ra, mb, ma)]
        row = [s.role, str(len(e.pose)), what, *cells,
               number(ra / rb, ".3g") if rb else "-"]
        t.add(*row, *((quantity(st[0], unit), quantity(st[1], unit)) if lines else ()))
    t.notes = (("Straightness: the largest deviation of the errors across a commanded line from their "
                "best-fit line, max over the lines (data with a line column); - where a data set has "
                "no lines.") if lines else "No data set has line labels: no straightness.",)
    return t
