"""Robust losses for iteratively reweighted Gauss-Newton.

A loss acts on the poses: with whitened residuals ``r_j`` (m per pose) and a
scale ``c``, pose j has ``z_j = mean_k(r_jk²) / c²`` and contributes
``m c² ρ(z_j)`` to the cost (``ρ(z) = z``: least squares).  Gauss-Newton
minimises it by weighted least squares with the pose weights ``w_j = ρ'(z_j)``
recomputed at every iterate (IRLS), so the SVD, the rank and the
calibrability are those of the weighted Jacobian.  A pose is weighted as a
whole: a wrong measurement spoils all of its channels.

==========  ===========================  ===================  ==========
loss        ρ(z)                         ρ'(z)                 default k
==========  ===========================  ===================  ==========
linear      z                            1                     -
huber       z (z ≤ 1), 2√z − 1           1, 1/√z               1.345
soft_l1     2 (√(1 + z) − 1)             1/√(1 + z)            1.0
cauchy      ln(1 + z)                    1/(1 + z)             2.385
tukey       (1 − (1 − z)³)/3 (z ≤ 1),    (1 − z)² (z ≤ 1),     4.685
            1/3                          0
==========  ===========================  ===================  ==========

The scale ``c = k s`` where ``s`` is the residuals' robust scale (MAD) for
``loss_scale: auto``, or ``c = loss_scale`` in multiples of the stated sigma
(the whitened residuals' unit).  The defaults ``k`` give about 95 % of least
squares' efficiency on Gaussian noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .common import median

LOSSES = ("linear", "huber", "soft_l1", "cauchy", "tukey")
DEFAULT_K = {"huber": 1.345, "soft_l1": 1.0, "cauchy": 2.385, "tukey": 4.685}
#: 1 / Φ⁻¹(3/4): the MAD of standard normal values times this is 1.
MAD_TO_SIGMA = 1.482602218505602


def rho(name: str, z):
    """The loss of ``z`` (squared scaled residuals)."""
    z = np.asarray(z, float)
    if name == "linear":
        return z
    if name == "huber":
        return np.where(z <= 1.0, z, 2.0 * np.sqrt(z) - 1.0)
    if name == "soft_l1":
        return 2.0 * (np.sqrt(1.0 + z) - 1.0)
    if name == "cauchy":
        return np.log1p(z)
    if name == "tukey":
        return np.where(z <= 1.0, (1.0 - (1.0 - z) ** 3) / 3.0, 1.0 / 3.0)
    raise ValueError(f"unknown loss {name!r}")


def weight(name: str, z):
    """``ρ'(z)``: the IRLS weight of a pose."""
    z = np.asarray(z, float)
    if name == "linear":
        return np.ones_like(z)
    if name == "huber":
        return np.where(z <= 1.0, 1.0, 1.0 / np.sqrt(np.maximum(z, 1.0)))
    if name == "soft_l1":
        return 1.0 / np.sqrt(1.0 + z)
    if name == "cauchy":
        return 1.0 / (1.0 + z)
    if name == "tukey":
        return np.where(z <= 1.0, (1.0 - np.minimum(z, 1.0)) ** 2, 0.0)
    raise ValueError(f"unknown loss {name!r}")


#: Passes of a robust fit whose loss scale is re-estimated (``loss_scale: auto``), one rule for the
#: single solve (:mod:`mechcal.core.calibrate`) and the batched one (:mod:`mechcal.core.batch_gauss_newton`).
ROBUST_PASSES = 3
#: The relative change of the loss scale between passes below which it has settled.
SCALE_SETTLED = 0.02


def auto_loss_scale(name: str, scale, n_res, dof):
    """``loss_scale: auto``: ``k`` of the loss times the residuals' robust ``scale``, corrected for the
    ``n_res - dof`` fitted parameters (``sqrt(n_res / dof)``); arrays broadcast (a batch)."""
    return DEFAULT_K[name] * scale * np.sqrt(n_res / dof)


def scale_settled(c, c_prev):
    """Whether the loss scale ``c`` has settled since the last pass's ``c_prev`` (NaN: none yet)."""
    with np.errstate(invalid="ignore"):
        return np.abs(c - c_prev) <= SCALE_SETTLED * c_prev


def robust_scale(r) -> float:
    """``1.4826 · median |r|``: the standard deviation of Gaussian residuals, untouched by outliers."""
    r = np.asarray(r, float).ravel()
    r = r[np.isfinite(r)]          # NaN: no residual there (a pose's reduced equations are fewer)
    return float(MAD_TO_SIGMA * median(np.abs(r))) if r.size else float("nan")


@dataclass(frozen=True)
class Loss:
    """A loss and its scale ``c`` (whitened units)."""

    name: str = "linear"
    c: float = 1.0

    @property
    def linear(self) -> bool:
        return self.name == "linear"

    def pose_terms(self, fw):
        """``(cost, weights)`` of whitened residuals ``fw (n, m)``: the pose costs and weights."""
        return pose_terms(self.name, self.c, fw)


def pose_terms(name: str, c, fw):
    """``(cost, weights)`` of whitened residuals ``fw (..., n, m)`` per pose, for scales ``c``
    broadcasting against ``(..., n)`` (one per data set of a batch, or one number)."""
    fw = np.asarray(fw, float)
    if fw.ndim == 1:
        fw = fw[:, None]
    m = fw.shape[-1]
    sq = np.einsum("...j,...j->...", fw, fw)
    if name == "linear":
        return sq, np.ones(sq.shape)
    c2 = np.asarray(c, float) ** 2
    z = sq / (m * c2)
    return m * c2 * rho(name, z), weight(name, z)
