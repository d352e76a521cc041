"""The reports of a calibration: the printed text and the self-contained ``report.html``.

* :mod:`.text`: :func:`format_report`, the text ``mechcal run`` prints (the
  calibration's part, then each stage's);
* :mod:`.evidence`: each data set's errors before and after, and the measured
  positions, from the Result (and the mechanism and data where given);
* :mod:`.truth`: identified against true values for simulated data;
* :mod:`.figures`, :mod:`.html`: the figures (matplotlib, imported only when
  a report is written) and the HTML page that embeds them
  (:func:`report_files`: ``report.html`` and ``figures/NAME.png``).
"""

from .evidence import Evidence, collect
from .html import report_files
from .text import format_report

__all__ = ["format_report", "report_files", "collect", "Evidence"]
