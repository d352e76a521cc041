"""Studies: a grid of simulated calibration cases, run as pipelines on Dask, resumable.

A study file names a base pipeline, how each case's machine and data are
simulated, the axes of the grid (any key of the pipeline, of ``simulate:`` or
of a ``design:`` override) and the metrics to record.  ``mechcal study
STUDY.yaml`` runs every case and writes one xarray dataset with a dimension
per axis (docs/design.md, "Studies")::

    from mechcal.study import run_study
    run = run_study("examples/studies/calibrability_map.yaml", in_process=True)
    run.dataset["calibrability"]        # (l3, l4)

Modules: :mod:`~mechcal.study.schema` (the file's models),
:mod:`~mechcal.study.grid` (axes and overrides), :mod:`~mechcal.study.plan`
(the checked study and each case's task), :mod:`~mechcal.study.case` (one
case, on any worker), :mod:`~mechcal.study.metrics`,
:mod:`~mechcal.study.dataset`, :mod:`~mechcal.study.execute` (in-process or
Dask, the work folder).
"""

from __future__ import annotations

from .dataset import without_timing
from .execute import StudyRun, dask_available, run_study
from .metrics import METRICS
from .plan import Plan, load_study

__all__ = ["run_study", "load_study", "StudyRun", "Plan", "METRICS", "without_timing", "dask_available"]
