"""mechcal: kinematic calibration of mechanisms.

The Python API mirrors the command line::

    import mechcal
    mech = mechcal.load_mechanism("trijoint_900h")
    data = mechcal.read_measurements("calibration.csv", mech)
    result = mechcal.calibrate(mech, data)
    result.dataset            # xarray.Dataset
    mechcal.run_pipeline("pipeline.yaml")
"""

from __future__ import annotations

__version__ = "0.1.0"

from .api import (  # noqa: E402
    calibrate,
    load_mechanism,
    modified_calibration,
    read_measurements,
    run_pipeline,
    simulate,
)
from .errors import DomainError, RankDeficiencyWarning, UserError  # noqa: E402
from .hookspecs import hookimpl  # noqa: E402  (plugins import it from here)

__all__ = [
    "__version__", "hookimpl", "load_mechanism", "read_measurements", "calibrate",
    "run_pipeline", "simulate", "modified_calibration", "UserError", "DomainError", "RankDeficiencyWarning",
]
