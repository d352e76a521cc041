"""Numerics shared by the solver, the identifiability analysis and the population stages.

One place for each rule: how columns are scaled, how LAPACK is reached, the
triangular mask of the QR accumulation.
"""

from __future__ import annotations

import functools

import numpy as np


@functools.cache
def lapack():
    """scipy's LAPACK wrappers, imported on first use (keeps ``import mechcal`` light)."""
    from scipy.linalg import lapack as _lapack

    return _lapack


def column_norms(R) -> np.ndarray:
    """Euclidean norms of the columns of ``R (..., k, p)``: ``(..., p)``."""
    R = np.asarray(R)
    return np.sqrt(np.einsum("...ij,...ij->...j", R, R))


def column_scale(R, scaling: str = "columns") -> np.ndarray:
    """The column scaling ``D`` of the solver: scaled parameter = parameter / D.

    ``'columns'`` gives unit-norm columns of ``J`` (so that mm and rad compare;
    a column of zeros stays unscaled); ``'none'`` leaves the parameters' own
    units.  Works on a single ``R (k, p)`` or a population ``(P, k, p)``.
    """
    R = np.asarray(R)
    if scaling == "none":
        return np.ones(R.shape[:-2] + R.shape[-1:])
    norms = column_norms(R)
    return 1.0 / np.where(norms > 0, norms, 1.0)


@functools.lru_cache(maxsize=64)
def upper_mask(k, n):
    """Upper-triangular mask ``(k, n)`` (cached: the QR accumulation uses it per chunk)."""
    return np.triu(np.ones((k, n)))


def svd_of(A):
    """``W, sigma, Vt`` of ``A`` by LAPACK: divide and conquer, the QR-iteration driver as fallback."""
    W, sigma, Vt, info = lapack().dgesdd(A)
    if info != 0:   # divide and conquer did not converge: the slower, robust QR-iteration driver
        W, sigma, Vt, info = lapack().dgesvd(A)
        if info != 0:
            raise np.linalg.LinAlgError(f"SVD did not converge (LAPACK info {info})")
    return W, sigma, Vt


def lower_solve(L, b):
    """``x`` with ``L x = b`` for each of a stack: ``L (n, u, u)`` lower triangular, ``b (n, u)``.

    Forward substitution over the whole stack at once: for the small systems of many poses far
    cheaper than a LAPACK call per system."""
    x = np.empty(b.shape)
    for i in range(L.shape[1]):
        x[:, i] = (b[:, i] - np.einsum("nj,nj->n", L[:, i, :i], x[:, :i])) / L[:, i, i]
    return x


def upper_solve(R, b):
    """``x`` with ``R x = b`` for each of a stack: ``R (n, u, u)`` upper triangular, ``b (n, u)``
    (back substitution, as :func:`lower_solve`)."""
    x = np.empty(b.shape)
    for i in range(R.shape[1] - 1, -1, -1):
        x[:, i] = (b[:, i] - np.einsum("nj,nj->n", R[:, i, i + 1:], x[:, i + 1:])) / R[:, i, i]
    return x
