"""mechcal: kinematic calibration of mechanisms.

The Python API mirrors the command line::

    import mechcal
    mech = mechcal.load_mechanism("trijoint_900h")
    data = mechcal.read_measurements("calibration.csv", mech)
    result = mechcal.calibrate(mech, data)
    result.dataset            # xarray.Dataset
    mechcal.run_pipeline("pipeline.yaml")

Plugin authors import what they need from :mod:`mechcal.plugin`.  The names
below are imported on first use (``import mechcal`` itself is light: the
command line starts, and answers Ctrl-C, before the engine is loaded).
"""

from __future__ import annotations

import importlib
import logging

from ._version import __version__
from .errors import DomainError, FitFailed, FitWarning, RankDeficiencyWarning, UserError

# A library logs, the application decides where to: nothing is printed unless configured.
logging.getLogger("mechcal").addHandler(logging.NullHandler())

_API = ("load_mechanism", "read_measurements", "calibrate", "run_pipeline", "simulate",
        "modified_calibration", "compensate", "load_results", "monte_carlo",
        "observability", "select_poses", "candidates_from_targets")
_SUBMODULES = ("api", "cli", "core", "dataset", "errors", "hookspecs", "io", "mechanisms", "objectives",
               "optimizers", "pipeline", "plugin", "plugins", "report", "simulation", "stages", "testing")

__all__ = ["__version__", "hookimpl", *_API, "UserError", "DomainError", "RankDeficiencyWarning",
           "FitWarning", "FitFailed"]


def __getattr__(name):
    if name in _API:
        return getattr(importlib.import_module(".api", __name__), name)
    if name == "hookimpl":
        return importlib.import_module(".hookspecs", __name__).hookimpl
    if name in _SUBMODULES:
        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module 'mechcal' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_API) | set(_SUBMODULES) | {"hookimpl"})
