"""Pipeline stages: the calibration, the weak-subspace and compensation stages, and their protocol.

The stages register as plugins (``registry.add_stage``), mechcal's own like any
other (:func:`mechcal_register` below is the entry point ``stages``).
"""

from ..hookspecs import hookimpl
from .base import DatasetPart, Run, Stage
from .calibration import CalibrationStage
from .compensation import CompensationStage
from .subspace import SubspaceStage

__all__ = ["Stage", "Run", "DatasetPart", "CalibrationStage", "SubspaceStage", "CompensationStage"]


@hookimpl
def mechcal_register(registry):
    registry.add_stage(CalibrationStage)
    registry.add_stage(SubspaceStage)
    registry.add_stage(CompensationStage)
