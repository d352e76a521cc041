"""The calibration stage, the one calibration step, and its settings, dataset part and report part."""

from .settings import Parameters, Solver, Weights
from .stage import CalibrationStage
from .step import CalibrationOutcome, CalibrationSettings, calibration_step, check_domain

__all__ = ["CalibrationStage", "CalibrationSettings", "CalibrationOutcome", "calibration_step", "Parameters",
           "Weights", "Solver", "check_domain"]
