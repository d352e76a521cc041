"""Is the calibrated model better than the nominal design?  The predicted positioning accuracy.

A least-squares solution can be worse than the design it started from: where
the data determine some parameter combinations poorly (a hexapod
self-calibrated over small tilts), their estimates scatter by more than the
manufacturing tolerances they correct.  So every fit is compared, by
prediction, with the nominal design:

* the calibrated model's positioning error at the calibration poses is
  ``G_j C G_jᵀ`` with ``C`` the covariance of the parameters and
  ``G_j = -(∂f/∂v)⁺ ∂f/∂d`` how the pose the model assigns to the sensor
  readings moves with the parameters;
* the nominal design's is the same with ``C`` the covariance of the
  manufacturing errors (the design's ``manufacturing_errors`` ranges: an
  error of magnitude uniform in ``[low, high]`` with either sign has
  ``E[e²] = (low² + low·high + high²) / 3``), less its components along the
  null directions of the data (frame motions that are no error of the
  machine, and which the calibration's covariance leaves out alike).

Both are RMS over the poses of the length outputs' error (the mechanism's
length unit).  A calibration not predicted to position *clearly* better than
the nominal (at most :data:`CLEARLY_BETTER` times its error) is a warning,
never a silent success: one machine's measured error scatters about its
prediction (benchmarks/selfcal_tilt.py: 0.44-1.45 times it for the
calibrated model, 0.59-1.54 times for the nominal, 10-90 %), so a predicted
ratio near 1 decides nothing.  There, over 100 hexapod self-calibrations,
warning at a predicted ratio above 1 missed 9 of the 34 calibrations that
positioned worse than the nominal; above 0.5 it missed 2.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import units as _units
from .commanding import sensitivities

#: The prediction uses at most this many poses (evenly spaced over the data).
MAX_POSES = 2000
#: A calibration is predicted to be clearly better than the nominal below this ratio of errors.
CLEARLY_BETTER = 0.5


@dataclass(frozen=True)
class PredictedAccuracy:
    """Predicted RMS positioning error (length outputs) of the calibrated model and of the nominal.

    Attributes
    ----------
    calibrated, nominal : float
        In ``unit`` (the mechanism's length unit); ``nominal`` NaN without tolerances.
    note : str
        What was compared (or why the nominal is missing).
    unit : str
    """

    calibrated: float
    nominal: float
    note: str
    unit: str = "mm"

    @property
    def worse_than_nominal(self) -> bool:
        return bool(np.isfinite(self.nominal) and self.calibrated >= self.nominal)

    @property
    def clearly_better(self) -> bool:
        """Predicted at most :data:`CLEARLY_BETTER` times the nominal's error (True without a nominal)."""
        return bool(not np.isfinite(self.nominal) or self.calibrated <= CLEARLY_BETTER * self.nominal)


def tolerance_covariance(mechanism) -> np.ndarray | None:
    """Diagonal covariance ``(p,)`` of the design's manufacturing errors, or None without them."""
    spec = mechanism.design.extras.get("manufacturing_errors")
    if not isinstance(spec, dict):
        return None
    second = {}
    for key, value in spec.items():
        kind, _, unit = str(key).partition("_")
        if kind not in _units.KINDS:
            return None
        to = mechanism.length_unit if kind == "length" else mechanism.angle_unit
        lo, hi = (float(v) * _units.factor(unit, to) for v in value)
        second[kind] = (lo * lo + lo * hi + hi * hi) / 3.0
    return np.array([second.get(k, 0.0) for k in mechanism.parameter_kinds])


def output_sensitivities(mechanism, d, S, V, free):
    """``G_j = -(∂f/∂v)⁺ ∂f/∂d`` for the length outputs: ``(n, q_length, p_free)``."""
    _, Jd, _, Jv = mechanism.derivatives(d, S, V)
    G = sensitivities(Jd[:, :, free], Jv)
    lengths = [j for j, k in enumerate(mechanism.output_kinds) if k == "length"]
    return G[:, lengths]


def predicted_accuracy(mechanism, d, S, V, covariance, free, null_directions=None, scale=None,
                       normal=None, df_dd=None, df_dv=None) -> PredictedAccuracy | None:
    """The calibrated model's and the nominal design's predicted positioning error.

    Parameters
    ----------
    d, S, V : the solution and the calibration poses (``V`` measured or estimated)
    covariance : ndarray (p, p)
        Of the solution.
    free : ndarray of bool (p,)
    null_directions : ndarray (p_free, k), optional
        Directions the data do not determine (in the parameters' units).
    scale : ndarray (p_free,), optional
        The solver's column scaling, in which "along a null direction" is measured.
    normal : ndarray (p_free, p_free), optional
        ``Σ_j G_jᵀ G_j / n`` where the caller has it (an explicit mechanism whose outputs are all
        lengths of one weight: the solver's ``RᵀR`` over the weight squared): the mean of
        ``G_j C G_jᵀ`` is then ``tr(C M)``, with no pose evaluated again.
    df_dd, df_dv : ndarray (n, m, p), (n, m, q), optional
        ``∂f/∂d`` and ``∂f/∂v`` at ``d`` of every pose (``n <= MAX_POSES``), where the caller has them
        (the solve's last linearisation): no pose is evaluated again (an implicit mechanism's ``∂f/∂v``
        without ``df_dv``; an explicit one's is the identity).
    """
    if not any(k == "length" for k in mechanism.output_kinds) or S.shape[0] == 0:
        return None
    C = covariance if free.all() else covariance[np.ix_(free, free)]
    if normal is None and df_dd is not None and df_dd.shape[0] == S.shape[0] <= MAX_POSES:
        lengths = [j for j, k in enumerate(mechanism.output_kinds) if k == "length"]
        if df_dv is None and mechanism.explicit:          # f = v - g(d, s): ∂f/∂v = I, G = -∂f/∂d
            G = -df_dd[:, lengths][:, :, free]
        else:
            Jv = mechanism.evaluate_poses(d, S, V)[2] if df_dv is None else df_dv
            G = sensitivities(df_dd[:, :, free], Jv)[:, lengths]
        M = np.einsum("nip,niq->pq", G, G) / S.shape[0]
    elif normal is None:
        rows = np.unique(np.linspace(0, S.shape[0] - 1, min(S.shape[0], MAX_POSES)).astype(int))
        G = output_sensitivities(mechanism, d, S[rows], V[rows], free)
        M = np.einsum("nip,niq->pq", G, G) / len(rows)
    else:
        M = normal
    calibrated = float(np.sqrt(max(float(np.einsum("pq,qp->", C, M)), 0.0)))
    prior = tolerance_covariance(mechanism)
    if prior is None:
        return PredictedAccuracy(calibrated, float("nan"), "the design has no manufacturing_errors: "
                                 "no nominal to compare with", mechanism.length_unit)
    C0 = np.diag(prior[free])
    if null_directions is not None and null_directions.shape[1]:
        s = np.ones(C0.shape[0]) if scale is None else scale
        Q = np.linalg.qr(null_directions / s[:, None])[0]
        P = (np.eye(C0.shape[0]) - Q @ Q.T) * (1.0 / s)[None, :] * s[:, None]   # D (I - QQᵀ) D⁻¹
        C0 = P @ C0 @ P.T
    nominal = float(np.sqrt(max(float(np.einsum("pq,qp->", C0, M)), 0.0)))
    return PredictedAccuracy(calibrated, nominal,
                             "RMS over the calibration poses of the length outputs' error: the "
                             "calibrated model from the parameters' covariance, the nominal design "
                             "from the design's manufacturing_errors (frame motions the data do not "
                             "see left out)", mechanism.length_unit)
