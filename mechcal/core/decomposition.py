"""The SVD of one iteration's scaled system: the least-squares (minimum-norm) step and what the rules read.

``J`` is column-scaled (unit-norm columns, :func:`mechcal.core.common.column_scale`)
and the SVD is taken of its triangular factor ``R``: ``R = W Σ Vᵀ`` gives the
singular values of ``J`` and its right singular vectors without squaring the
condition number.  Components whose singular value the rank rule
(:mod:`mechcal.core.rank`) counts as zero are left at zero.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from .common import column_scale, lapack, svd_of
from .linearization import Linearization
from .rank import decide_rank


@dataclass(frozen=True)
class StepSVD:
    """The SVD of one iteration's scaled system.

    Attributes
    ----------
    scale : ndarray (pf,)
        Column scaling ``D``: scaled parameter = parameter / D.
    sigma : ndarray (pf,)
        Singular values of the scaled ``J`` (descending); ``S_i = sigma**2``.
    V : ndarray (pf, pf)
        Right singular vectors (columns), in scaled coordinates.
    R : ndarray (pf, pf)
        Triangular factor of ``J`` (own units); ``sigma_raw`` comes from it.
    rank : int
        The numerical rank (:func:`mechcal.core.rank.decide_rank`: rounding,
        gaps, and the structure at the nominal design).
    rhs : ndarray (pf,)
        ``Σ⁻¹ Uᵀ Jᵀ δr`` for the first ``rank`` components, zero for the rest:
        the least-squares (minimum-norm) step is ``y = rhs``.
    """

    scale: np.ndarray
    sigma: np.ndarray
    V: np.ndarray
    R: np.ndarray
    rank: int
    rhs: np.ndarray
    rank_rule: str = "full"
    rank_text: str = "full rank"

    @functools.cached_property
    def sigma_raw(self) -> np.ndarray:
        """Singular values of ``J`` in the parameters' own units."""
        return lapack().dgesdd(self.R, compute_uv=0)[1]

    @property
    def predicted_decrease(self) -> float:
        """Decrease of the residual sum of squares that the full step predicts."""
        g = self.rhs[:self.rank] * self.sigma[:self.rank]
        return float(g @ g)

    def step(self, y=None) -> np.ndarray:
        """Parameter step ``δd`` (own units) for the components ``y`` (default: least squares)."""
        if y is None:
            y = self.rhs
        return self.scale * (self.V @ y)

    @property
    def y(self) -> np.ndarray:
        """Least-squares components ``y_i = V_iᵀ δd_i`` (scaled), null components zero."""
        return self.rhs

    def rotated(self):
        """``(s, h, keep)`` of :mod:`mechcal.core.step_control`, as a batch of one ``(1, pf)``."""
        s = self.sigma**2
        keep = np.arange(s.size) < self.rank
        return s[None], (-s * self.rhs)[None], keep[None]


def decompose(lin: Linearization, rcond: float, scaling: str = "columns",
              rank_cap: int | None = None) -> StepSVD:
    """SVD of the (scaled) linearised system; ``rank_cap``: the rank at the nominal design."""
    R = lin.R
    pf = R.shape[1]
    scale = column_scale(R, scaling)
    W, sigma, Vt = svd_of(R * scale)
    decision = decide_rank(sigma, rcond, rank_cap)
    rank = decision.rank
    rhs = np.zeros(pf)
    rhs[:rank] = -(W[:, :rank].T @ lin.qtf) / sigma[:rank]
    return StepSVD(scale, sigma, Vt.T, R, rank, rhs, decision.rule, decision.text)
