"""Compensation beyond the parametric model: the numerics (numpy and scipy only).

* :mod:`.residual_map`: a smoothing spline of the calibrated model's residual
  displacements over the workspace (output or input space);
* :mod:`.extended`: a mechanism with per-axis error functions (guide
  straightness, periodic drive errors) as extra parameters;
* :mod:`.cross_validation`: folds, per-pose losses and the rules that choose.

:class:`Compensation` is what a compensation stage leaves for commanding the
machine, :func:`apply` the pure function that corrects coordinates with a map.
The pipeline's stage is :mod:`mechcal.stages.compensation` (docs/compensation.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import residual_map as _map
from .residual_map import ResidualMap

METHODS = ("none", "residual_map", "extended")


@dataclass(frozen=True, eq=False)
class Compensation:
    """What commanding the compensated machine needs.

    Attributes
    ----------
    method : str
        ``none``, ``residual_map`` or ``extended``.
    d : ndarray (p,)
        The plain calibration's parameters (the model the map corrects).
    map : ResidualMap or None
        With ``residual_map``.
    extended_names : tuple of str
        With ``extended``: the extended model's parameters (the mechanism's,
        then the error coefficients).
    extended_d : ndarray or None
        Their identified values.
    terms : tuple of Term
        The error functions (:mod:`.extended`).
    """

    method: str
    d: np.ndarray
    map: ResidualMap | None = None
    extended_names: tuple = ()
    extended_d: np.ndarray | None = None
    terms: tuple = ()

    def __post_init__(self):
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {', '.join(METHODS)}, got {self.method!r}")


def apply(compensation, X, *, extrapolate: bool = False) -> np.ndarray:
    """Coordinates corrected by a compensation: a pure function of ``compensation`` and ``X``.

    ``compensation`` is a :class:`Compensation` or a :class:`ResidualMap`.
    For a map in ``outputs`` space ``X`` are targets ``(n, k)`` and the result
    the targets to command the calibrated model to; in ``inputs`` space ``X``
    are the calibrated model's inputs for the targets and the result the
    inputs to send (see :func:`mechcal.core.compensation.residual_map.apply`).
    ``none`` returns ``X`` unchanged.  An extended model corrects through its
    own kinematics: command it with :func:`mechcal.stages.compensation.command`.

    Raises
    ------
    DomainError
        Points outside the box of the calibration poses, unless ``extrapolate``.
    """
    if isinstance(compensation, ResidualMap):
        return _map.apply(compensation, X, extrapolate=extrapolate)
    if compensation.method == "none":
        return np.array(X, float)
    if compensation.method == "residual_map":
        return _map.apply(compensation.map, X, extrapolate=extrapolate)
    raise ValueError("an extended model is applied through its kinematics: use "
                     "mechcal.stages.compensation.command(compensation, mechanism, targets)")


__all__ = ["Compensation", "ResidualMap", "apply", "METHODS"]
