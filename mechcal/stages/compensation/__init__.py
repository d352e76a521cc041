"""The compensation stage: errors the parametric model lacks, compensated and cross-validated.

* :mod:`.settings`: the ``compensation:`` block of a pipeline;
* :mod:`.methods`, :mod:`.choose`: the plain model, the residual map and the
  extended model, each cross-validated on the calibration data, and the choice;
* :mod:`.axes`: which error functions a mechanism declares (``Mechanism.error_axes``);
* :mod:`.command`: the inputs for targets on the compensated machine, and the
  compensation read back from results.nc;
* :mod:`.report`, :mod:`.stage`: its part of results.nc and of the report, the stage.

The numerics are :mod:`mechcal.core.compensation` (docs/compensation.md).
"""

from ...core.compensation import Compensation, apply
from .choose import CompensationOutcome, compensate
from .command import command, extended_mechanism, from_dataset
from .settings import CompensationSettings, ExtendedSettings, ResidualMapSettings
from .stage import CompensationStage, run_compensation

__all__ = ["Compensation", "apply", "command", "from_dataset", "extended_mechanism", "CompensationOutcome",
           "compensate", "CompensationSettings", "ResidualMapSettings", "ExtendedSettings",
           "CompensationStage", "run_compensation"]
