"""Pipeline stages: the calibration, the weak-subspace stage, and the protocol they share.

The stages register as plugins (``registry.add_stage``), mechcal's own like any
other (:func:`mechcal_register` below is the entry point ``stages``).
"""

from ..hookspecs import hookimpl
from .base import DatasetPart, Run, Stage
from .calibration import CalibrationStage
from .subspace import SubspaceStage

__all__ = ["Stage", "Run", "DatasetPart", "CalibrationStage", "SubspaceStage"]


@hookimpl
def mechcal_register(registry):
    registry.add_stage(CalibrationStage)
    registry.add_stage(SubspaceStage)
