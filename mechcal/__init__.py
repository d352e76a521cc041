"""mechcal: kinematic calibration of mechanisms.

The Python API mirrors the command line::

    import mechcal
    mech = mechcal.load_mechanism("trijoint_900h")
    data = mechcal.read_measurements("calibration.csv", mech)
    result = mechcal.calibrate(mech, data)
    result.dataset            # xarray.Dataset
    mechcal.run_pipeline("pipeline.yaml")

Plugin authors import what they need from :mod:`mechcal.plugin`.
"""

from __future__ import annotations

import logging

from . import dataset as _dataset  # noqa: F401  (provides Result.dataset)
from ._version import __version__
from .api import calibrate, load_mechanism, modified_calibration, read_measurements, run_pipeline, simulate
from .errors import DomainError, RankDeficiencyWarning, UserError
from .hookspecs import hookimpl

# A library logs, the application decides where to: nothing is printed unless configured.
logging.getLogger("mechcal").addHandler(logging.NullHandler())

__all__ = [
    "__version__", "hookimpl", "load_mechanism", "read_measurements", "calibrate",
    "run_pipeline", "simulate", "modified_calibration", "UserError", "DomainError", "RankDeficiencyWarning",
]
