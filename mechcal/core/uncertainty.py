"""Standard errors, correlations, null spaces and calibrability of a solution."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import units as _units
from .gauge import split_null_space
from .solver import StepSVD


@dataclass(frozen=True)
class NullDirection:
    """A parameter combination the data do not determine.

    Attributes
    ----------
    coefficients : ndarray (p,)
        Direction in parameter space (own units), largest coefficient 1;
        moving ``d`` along it leaves every residual unchanged (to first order).
    text : str
        The direction as a named combination, e.g. ``"a - b"``.
    """

    coefficients: np.ndarray
    text: str


@dataclass(frozen=True)
class Uncertainty:
    """Linearised uncertainty of the free parameters (full length p; fixed ones 0)."""

    covariance: np.ndarray
    std_error: np.ndarray
    correlation: np.ndarray
    notes: tuple
    sigma_hat: float
    dof: int
    null_space: tuple


def combination_text(coefficients, names, tol=1e-3) -> str:
    """``[1, -1, 0.5]`` with names ``a, b, c`` -> ``'a - b + 0.5 c'``."""
    parts = []
    for c, n in zip(coefficients, names):
        if abs(c) < tol:
            continue
        mag = abs(c)
        term = n if abs(mag - 1) < 5e-4 else f"{mag:.3g} {n}"
        sign = "-" if c < 0 else "+"
        parts.append((sign, term))
    if not parts:
        return "0"
    first = ("-" if parts[0][0] == "-" else "") + parts[0][1]
    return " ".join([first] + [f"{s} {t}" for s, t in parts[1:]])


def null_space_text(null_space) -> str:
    """The null directions in words: the gauge motions together, then the other combinations."""
    gauge = [nd.text[len("gauge: "):] for nd in null_space if nd.text.startswith("gauge: ")]
    other = [nd.text for nd in null_space if not nd.text.startswith("gauge: ")]
    parts = [f"the gauge ({len(gauge)} motions: {', '.join(gauge)})"] if gauge else []
    return "; ".join(parts + other)


def _sparse_basis(N):
    """Rows of ``Nᵀ`` brought to reduced row-echelon form (column pivoting): a sparse basis."""
    A = N.T.copy()
    k, p = A.shape
    pivots = []
    for row in range(k):
        sub = np.abs(A[row:, :])
        sub[:, pivots] = 0
        # Ties (within rounding) go to the first parameter, so the text is deterministic.
        j = int(np.flatnonzero((sub >= (1 - 1e-9) * sub.max()).any(axis=0))[0])
        i = row + int(np.argmax(sub[:, j]))
        A[[row, i]] = A[[i, row]]
        A[row] /= A[row, j]
        for other in range(k):
            if other != row:
                A[other] -= A[other, j] * A[row]
        pivots.append(j)
    return A


def analyse(svd: StepSVD, rss: float, n_equations: int, free, names, structure: StepSVD | None = None,
            gauge=None) -> Uncertainty:
    """Covariance ``s² (JᵀJ)⁺`` with ``s² = rss / (N - rank)``, and what is not identifiable.

    ``structure``: the SVD at the nominal design; where it has the same rank,
    the null directions are named from it (there the model's redundancies are
    exact, so their coefficients are the structural ones, not perturbed by the
    iterate).  ``gauge``: ``{"structure": (names, G), "solution": (names, G)}``,
    the mechanism's named gauge motions ``G (p, g)`` at the nominal design and
    at the solution (:mod:`mechcal.core.gauge`); those in the null space are
    named as such.
    """
    p = len(free)
    pf = int(np.sum(free))
    rank = svd.rank
    dof = n_equations - rank
    s2 = rss / dof if dof > 0 else np.nan
    Vr = svd.V[:, :rank] / svd.sigma[:rank]
    cov_s = s2 * (Vr @ Vr.T)
    cov_f = cov_s * np.outer(svd.scale, svd.scale)
    idx = np.flatnonzero(free)
    if pf == p:
        cov = cov_f
    else:
        cov = np.zeros((p, p))
        cov[np.ix_(idx, idx)] = cov_f
    std = np.zeros(p)
    std[idx] = np.sqrt(np.maximum(np.diag(cov_f), 0.0))
    notes = ["" if f else "fixed" for f in free]
    nulls = []
    if rank < pf:
        use_structure = structure is not None and structure.rank == rank
        src = structure if use_structure else svd
        N = src.V[:, rank:] * src.scale[:, None]        # own units
        gauge_names, G = (), None
        motions = (gauge or {}).get("structure" if use_structure else "solution")
        if motions is not None:
            gauge_names, G, N = split_null_space(N, motions[1][idx], motions[0], src.scale)
        for name, g in zip(gauge_names, G.T if G is not None else ()):
            full = np.zeros(p)
            full[idx] = g / np.abs(g).max()
            nulls.append(NullDirection(full, f"gauge: {name}"))
        rows = []
        if N.shape[1]:
            basis = _sparse_basis(N / np.linalg.norm(N, axis=0))
            for row in basis:
                row = row / np.abs(row).max()
                row = row * np.sign(row[np.flatnonzero(np.abs(row) > 1e-8)[0]])  # 'a - b', not '-a + b'
                rows.append(row)
                full = np.zeros(p)
                full[idx] = row
                nulls.append(NullDirection(full, combination_text(full, names)))
        rows = np.array(rows).reshape(len(rows), pf)
        moving = [] if G is None else np.abs(G / np.abs(G).max(axis=0)) > 1e-6
        for jf, j in enumerate(idx):
            if len(moving) and moving[jf].any():
                std[j] = np.nan
                notes[j] = ("not identifiable alone: moves with the gauge ("
                            + ", ".join(n for n, m in zip(gauge_names, moving[jf]) if m)
                            + "): see the invariants")
                continue
            if not len(rows):
                continue
            k = int(np.argmax(np.abs(rows[:, jf])))
            if abs(rows[k, jf]) > 1e-6:          # the parameter moves along a null direction
                std[j] = np.nan
                along = nulls[len(gauge_names) + k].text
                notes[j] = f"not identifiable: moves along the null direction {along}"
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(std, std)
    corr[~np.isfinite(corr)] = np.nan
    known = np.flatnonzero(free & np.isfinite(std) & (std > 0))
    corr[known, known] = 1.0
    return Uncertainty(cov, std, corr, tuple(notes), float(np.sqrt(s2)) if dof > 0 else np.nan,
                       int(dof), tuple(nulls))


def calibrability(svd: StepSVD, kinds, units_own) -> dict:
    """``C = cond(JᵀJ)`` three ways: own units, SI units (m, rad), unit-norm columns.

    Parameters
    ----------
    kinds, units_own : sequences of str
        Kind and unit of each free parameter.

    Rank-deficient systems have ``C = inf`` (also where rounding leaves the
    null directions' singular values a little above 0).
    """
    if svd.rank < len(svd.sigma):
        return {"own_units": float("inf"), "si": float("inf"), "scaled": float("inf")}
    to_si = np.array([_units.factor(u, _units.SI[k]) for k, u in zip(kinds, units_own)])
    # Scaled R = W Σ Vᵀ, so R = W Σ Vᵀ / scale, and in SI (d_si = d * to_si) R / to_si;
    # W is orthogonal and drops out of the singular values.
    si = np.linalg.svd((svd.sigma[:, None] * svd.V.T) / (svd.scale * to_si)[None, :],
                       compute_uv=False)
    return {"own_units": _cond(svd.sigma_raw), "si": _cond(si), "scaled": _cond(svd.sigma)}


def _cond(sig) -> float:
    return float((sig[0] / sig[-1]) ** 2) if len(sig) and sig[-1] > 0 else float("inf")
