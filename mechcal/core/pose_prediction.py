"""Self-calibration's solved poses predicted at other parameters: the next solve's start values.

At a solved pose the whitened stationarity ``Aᵀ f = 0`` (``A = df/dv_U``)
moves with the parameters as ``dv = G dd``, ``G = -A⁺ J_d`` to first order
(``J_d = df/dd``, both whitened).  With ``A = Q1 R1`` (the projection's QR)
``G = -R1⁻¹ Q1ᵀ J_d``: the projection keeps ``R1`` and ``H = Q1ᵀ J_d`` of the
parameters that move, and a solve at ``d`` starts at ``v + G (d - d0)``, whose
error is of second order in the step: the pose's Gauss-Newton then usually
needs one iteration instead of three or four.  Only start values: the solve's
own convergence test decides.
"""

from __future__ import annotations

import numpy as np

from .common import upper_solve


class PosePrediction:
    """The first-order motion of solved poses with the parameters ``cols`` of ``d`` (module docstring).

    Parameters
    ----------
    d : ndarray (p,)
        The parameters the poses were solved for.
    cols : ndarray of int (k,)
        The parameters that may move (the free ones).
    R1 : ndarray (n, u, u)
        The upper triangular factor of each pose's whitened ``A``.
    H : ndarray (n, u, k)
        ``Q1ᵀ`` times the whitened ``df/dd`` of those parameters.

    Both are kept in single precision (half the memory; the prediction's error stays the first-order
    model's, tests/test_pose_warm_start.py) and ``G δd = -R1⁻¹ (H δd)`` is formed only when asked
    (forming ``G`` costs more than the one product with ``δd`` the next solve needs).
    """

    def __init__(self, d, cols, R1, H):
        self.d = np.array(d, dtype=float)
        self.cols = np.asarray(cols, dtype=int)
        self.R1, self.H = np.asarray(R1, np.float32), np.asarray(H, np.float32)

    def shift(self, d):
        """The predicted change ``(n, u)`` of the poses at ``d``, or None where ``d`` moved a parameter
        outside ``cols`` (the state passed to a problem with other free parameters) or is not finite."""
        delta = np.asarray(d, dtype=float) - self.d
        moved = np.zeros(len(delta), bool)
        moved[self.cols] = True
        if np.any(delta[~moved]) or not np.isfinite(delta).all():
            return None
        return -upper_solve(self.R1, self.H @ delta[self.cols].astype(np.float32))
