"""The calibration stage and its settings, dataset part and report part."""

from .settings import Parameters, Solver, Weights
from .stage import CalibrationSettings, CalibrationStage, check_domain

__all__ = ["CalibrationStage", "CalibrationSettings", "Parameters", "Weights", "Solver", "check_domain"]
