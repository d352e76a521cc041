"""The text report printed by ``mechcal run``: the calibration's part, each stage's, the validation."""

from __future__ import annotations

from .plugins import registry
from .stages.calibration import report as calibration_report


def format_report(result, correlation_threshold: float = 0.9) -> str:
    """A readable report of a :class:`~mechcal.core.result.Result`.

    Parameters
    ----------
    correlation_threshold : float
        Correlations whose magnitude exceeds this are listed.
    """
    out = calibration_report.report_lines(result, correlation_threshold)
    stages = registry().by_kind["stage"]
    for name, outcome in result.stages.items():
        out.extend(stages[name].cls.report_section(outcome, result))
    out.extend(calibration_report.validation_lines(result))
    return "\n".join(out)
