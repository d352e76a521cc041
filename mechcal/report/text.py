"""The text report printed by ``mechcal run``: the calibration's part, the truth, each stage's part."""

from __future__ import annotations

import numpy as np

from ..plugins import registry
from ..stages.calibration import report as calibration_report
from ..stages.calibration.report import error_text
from .evidence import collect
from .truth import read_truth


def format_report(result, correlation_threshold: float = 0.9, *, mechanism=None, data=None,
                  evidence=None) -> str:
    """A readable report of a :class:`~mechcal.core.result.Result`.

    Parameters
    ----------
    correlation_threshold : float
        Correlations whose magnitude exceeds this are listed.
    mechanism, data : optional
        The calibrated mechanism and the data sets by role (``mechcal run``
        gives both): then the calibration data's errors at the design values,
        the selection data and straightness are in the report too.
    evidence : Evidence, optional
        Already collected (:func:`mechcal.report.evidence.collect`).
    """
    ev = evidence if evidence is not None else collect(result, mechanism, data)
    out = calibration_report.report_lines(result, correlation_threshold, [s.errors for s in ev.sets],
                                          ev.columns)
    out += straightness_lines(ev, result.length_unit)
    out += truth_lines(result)
    stages = registry().by_kind["stage"]
    for name, outcome in result.stages.items():
        out.extend(stages[name].cls.report_section(outcome, result))
    out += [f"Note: {n}" for n in ev.notes]
    return "\n".join(out)


def straightness_lines(ev, unit: str) -> list[str]:
    """Straightness of the data sets with line labels, before and after."""
    rows = [(s.role, s.straightness) for s in ev.sets if s.straightness is not None]
    if not rows:
        return []
    return ["", "Straightness (largest deviation of the errors across a commanded line from their "
                "best-fit line, max over the lines):"] + [
        f"  {role:<12} before {error_text(b, unit):>10}   after {error_text(a, unit):>10}"
        for role, (b, a) in rows]


def truth_lines(result, truth=None) -> list[str]:
    """Identified against true values, where the calibration data have a truth file."""
    truth = truth if truth is not None else read_truth(result)
    if truth is None:
        return []
    out = ["", f"Identified vs true (simulated data: {truth.path.name}"
               + (f"; {truth.notes[0]}" if truth.notes else "") + "):",
           f"  {'name':<10} {'unit':<5} {'true':>16} {'identified-true':>16} {'std error':>12} {'z':>7}"]
    zs = []
    for name, unit, true, diff, se, z in truth.rows(result):
        if np.isfinite(z):
            zs.append(z)
        out.append(f"  {name:<10} {unit:<5} {true:>16.10g} {error_text(diff, unit):>16} "
                   f"{error_text(se, unit) if se > 0 else '-':>12} "
                   f"{f'{z:+.2f}' if np.isfinite(z) else '-':>7}")
    if zs:
        zs = np.asarray(zs)
        out.append(f"  z = (identified - true) / std error: RMS {np.sqrt(np.mean(zs**2)):.2f}, largest "
                   f"|z| {np.abs(zs).max():.2f} over {len(zs)} parameters (about 1 and below ~3 where "
                   f"the model is right and the standard errors are honest)")
    out += [f"  {n}" for n in truth.notes[1:]]
    return out
