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


def median(a) -> float:
    """The median of ``a`` (flattened), as :func:`numpy.median` gives it (NaN if any value is NaN).

    One partition: ``numpy.median``'s argument handling costs ten times the work for the
    hundred-odd values of a calibration's checks and verdict, which every Monte Carlo draw,
    study case and fold pays several times.
    """
    a = np.asarray(a, dtype=float).ravel()
    n = a.size
    if n == 0 or np.isnan(a).any():
        return float("nan")
    k = n // 2
    if n % 2:
        return float(np.partition(a, k)[k])
    part = np.partition(a, (k - 1, k))
    return float((part[k - 1] + part[k]) / 2.0)


def rows_all(a) -> np.ndarray:
    """``a.all(axis=-1)`` of a boolean ``a (..., k)`` whose last axis is short, column by column.

    numpy's reduction over an axis of a few elements costs about 13 ns per row (54 µs for the 4,000
    poses of a 41-design population), ten times the ``k`` elementwise ANDs: the domain and finiteness
    masks of every population evaluation (Monte Carlo, the subspace stage) pay it.
    """
    a = np.asarray(a, dtype=bool)
    k = a.shape[-1]
    if not 0 < k <= 8:
        return a.all(axis=-1)
    out = a[..., 0].copy()
    for j in range(1, k):
        out &= a[..., j]
    return out


def rows_within(values, low, high) -> np.ndarray:
    """Whether every value of each row of ``values (..., k)`` lies in ``[low_j, high_j]`` (NaN: no), as
    ``((values >= low) & (values <= high)).all(axis=-1)``, column by column for a short last axis
    (a comparison broadcast over it costs per row as the reduction does: :func:`rows_all`)."""
    values = np.asarray(values)
    k = values.shape[-1]
    if not 0 < k <= 8:
        return ((values >= low) & (values <= high)).all(axis=-1)
    low, high = np.asarray(low, dtype=float), np.asarray(high, dtype=float)
    if low.shape != (k,) or high.shape != (k,):
        low, high = np.broadcast_to(low, (k,)), np.broadcast_to(high, (k,))
    ok = (values[..., 0] >= low[0]) & (values[..., 0] <= high[0])
    for j in range(1, k):
        ok &= values[..., j] >= low[j]
        ok &= values[..., j] <= high[j]
    return ok


def svd_of(A):
    """``W, sigma, Vt`` of ``A`` by LAPACK: divide and conquer, the QR-iteration driver as fallback."""
    if not np.isfinite(A).all():        # (LAPACK's QR-iteration driver does not return on a NaN)
        raise np.linalg.LinAlgError("SVD of a matrix with non-finite entries")
    W, sigma, Vt, info = lapack().dgesdd(A)
    if info != 0:   # divide and conquer did not converge: the slower, robust QR-iteration driver
        W, sigma, Vt, info = lapack().dgesvd(A)
        if info != 0:
            raise np.linalg.LinAlgError(f"SVD did not converge (LAPACK info {info})")
    return W, sigma, Vt


def upper_solve(R, b):
    """``x`` with ``R x = b`` for each of a stack: ``R (n, u, u)`` upper triangular, ``b (n, u)``.

    Back substitution over the whole stack at once: for the small systems of many poses far
    cheaper than a LAPACK call per system."""
    x = np.empty(b.shape)
    for i in range(R.shape[1] - 1, -1, -1):
        x[:, i] = (b[:, i] - np.einsum("nj,nj->n", R[:, i, i + 1:], x[:, i + 1:])) / R[:, i, i]
    return x


def cholesky_last(N):
    """Lower Cholesky factors ``L (u, u, n)`` of a stack of symmetric ``N (u, u, n)`` stored poses-last.

    Column by column over every system at once (each operation runs along the contiguous last axis:
    several times faster than a LAPACK call per small system).  Where a system is not positive
    definite its factor has a NaN or zero on the diagonal (no exception): the caller checks."""
    u = N.shape[0]
    L = np.zeros_like(N)
    with np.errstate(invalid="ignore", divide="ignore"):
        for j in range(u):
            L[j, j] = np.sqrt(N[j, j] - np.einsum("kn,kn->n", L[j, :j], L[j, :j]))
            if j + 1 < u:
                L[j + 1:, j] = (N[j + 1:, j] - np.einsum("ikn,kn->in", L[j + 1:, :j], L[j, :j])) / L[j, j]
    return L


def cholesky_solve_last(L, b):
    """``x`` with ``L Lᵀ x = b`` for a stack stored poses-last: ``L (u, u, n)`` from
    :func:`cholesky_last`, ``b (u, n)``."""
    u = L.shape[0]
    y = np.empty(b.shape)
    for i in range(u):
        y[i] = (b[i] - np.einsum("kn,kn->n", L[i, :i], y[:i])) / L[i, i]
    x = np.empty(b.shape)
    for i in range(u - 1, -1, -1):
        x[i] = (y[i] - np.einsum("kn,kn->n", L[i + 1:, i], x[i + 1:])) / L[i, i]
    return x


def householder_last(A):
    """QR factors of a stack of tall ``A (m, u, n)`` stored poses-last: ``(Qᵀ (m, m, n), R (u, u, n))``.

    ``A = Q [R; 0]`` per system, by ``u`` Householder reflections applied to ``[A | I]`` over all
    systems at once (LAPACK's convention: ``R``'s diagonal has the sign opposite to the pivot's).
    A zero column leaves its reflection out (``R`` then has a zero on its diagonal: the caller's
    rank check)."""
    m, u, n = A.shape
    M = np.concatenate([A, np.broadcast_to(np.eye(m)[:, :, None], (m, m, n))], axis=1)
    for k in range(u):
        x = M[k:, k]
        alpha = np.sqrt(np.einsum("in,in->n", x, x))
        v = x.copy()
        v[0] += np.where(x[0] >= 0, alpha, -alpha)
        denom = alpha * (alpha + np.abs(x[0]))
        beta = np.divide(1.0, denom, out=np.zeros(n), where=denom > 0)
        w = np.einsum("in,icn->cn", v, M[k:, k:]) * beta
        M[k:, k:] -= v[:, None, :] * w[None]
    return M[:, u:], np.triu(M[:u, :u].transpose(2, 0, 1)).transpose(1, 2, 0)
