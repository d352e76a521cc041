"""One linearisation of a calibration problem: the triangular factor of ``[J | F]`` and what goes with it.

``R`` has ``RᵀR = JᵀJ`` and gives the same singular values and right singular
vectors as ``J``, so memory does not grow with the number of poses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .common import lapack, upper_mask


@dataclass(frozen=True)
class Linearization:
    """The linearised problem at one ``d``.

    Attributes
    ----------
    R : ndarray, shape (pf, pf)
        Triangular factor of the whitened Jacobian of the free parameters.
    qtf : ndarray, shape (pf,)
        ``Qᵀ F`` (whitened): the least-squares step is ``-R⁻¹ qtf``.
    rss : float
        Whitened residual sum of squares ``|F|²`` (with the loss's pose weights).
    rms, max_abs : float
        RMS and max of the raw constraint values, in the data's units.
    cost : float
        The objective the solver minimises: ``rss`` for least squares, the
        robust loss's cost otherwise (:mod:`mechcal.core.robust`).
    """

    R: np.ndarray
    qtf: np.ndarray
    rss: float
    rms: float
    max_abs: float
    cost: float = float("nan")

    def __post_init__(self):
        if self.cost != self.cost:          # NaN: least squares, the cost is the rss
            object.__setattr__(self, "cost", self.rss)



def restrict(lin: Linearization, columns) -> Linearization:
    """The linearisation of the same problem with only ``columns`` of the parameters free.

    ``J = Q R``, so ``J[:, cols] = Q R[:, cols]``: the triangular factor of the
    subset is that of the small ``[R[:, cols] | Qᵀ F]`` (no pose is evaluated again).
    """
    columns = np.asarray(columns, dtype=int)
    k = columns.size
    A = np.empty((max(lin.R.shape[0], k + 1), k + 1), order="F")
    A[:lin.R.shape[0], :k] = lin.R[:, columns]
    A[:lin.R.shape[0], k] = lin.qtf
    A[lin.R.shape[0]:] = 0.0
    qr = lapack().dgeqrf(A, overwrite_a=True)[0]
    R = qr[:k + 1] * upper_mask(k + 1, k + 1)
    return Linearization(R[:k, :k].copy(), R[:k, k].copy(), lin.rss, lin.rms, lin.max_abs, lin.cost)
