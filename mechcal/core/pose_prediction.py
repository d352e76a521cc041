"""Self-calibration's solved poses predicted at other parameters: the next solve's start values.

A solved pose is stationary, ``Aᵀ L⁻¹ f = 0`` (``A = L⁻¹ df/dv_U`` whitened,
``A = Q1 R1``).  At other parameters ``d`` one Gauss-Newton step with the last
linearisation's (frozen) ``A`` predicts it::

    v(d) ≈ v - R1⁻¹ Q1ᵀ L⁻¹ (f(d, v) - f(d0, v))

which to first order is ``v + G (d - d0)``, ``G = -A⁺ J_d`` (the first-order
motion of the solution with the parameters), at the price of one evaluation of
the constraints (no ``df/dd``, no product with it, ``u x m`` numbers per pose
kept).  Its error is of second order in the step (and in the residuals'
curvature): the pose's Gauss-Newton then usually needs one iteration instead
of three or four.  Only start values: the solve's own convergence test decides,
so single precision is kept.
"""

from __future__ import annotations

import numpy as np

from .common import upper_solve


class PosePrediction:
    """The poses' last solve, ready to predict them at other parameters (module docstring).

    Parameters
    ----------
    d : ndarray (p,)
        The parameters the poses were solved for.
    R1 : ndarray (n, u, u)
        The upper triangular factor of each pose's whitened ``A``.
    Q1tw : ndarray (n, u, m)
        ``Q1ᵀ L⁻¹`` of each pose.
    b0 : ndarray (n, u)
        ``Q1ᵀ L⁻¹ f`` at the solved poses (zero but for the solve's tolerance).
    """

    def __init__(self, d, R1, Q1tw, b0):
        self.d = np.array(d, dtype=float)
        self.R1, self.Q1tw, self.b0 = (np.asarray(a, np.float32) for a in (R1, Q1tw, b0))

    def shift(self, f):
        """The predicted change ``(n, u)`` of the poses from their constraints ``f (n, m)`` at the new
        parameters and the old poses."""
        b = np.einsum("nkm,nm->nk", self.Q1tw, f.astype(np.float32)) - self.b0
        return -upper_solve(self.R1, b)
