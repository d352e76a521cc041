"""Identifiability: a maximal identifiable subset of the parameters, and why the rest is fixed.

``parameters: identifiable`` asks the engine to calibrate only parameters the data
determine.  :func:`identifiable_subset` linearises the problem at ``d`` (default:
the nominal design), scales the columns of the Jacobian to unit norm (so that
mm and rad compare) and

1. takes the numerical rank from the singular values of the scaled Jacobian
   (those above ``rcond`` times the largest count), and checks it against the
   diagonal of a QR factorisation with column pivoting;
2. picks the parameters to keep by that pivoted QR: at each step the column with
   the largest part not yet explained by the kept ones, ties (columns equal to
   rounding, as for duplicated effects) going to the parameter that comes first
   in ``priority`` (default: the mechanism's parameter order), so the choice is
   deterministic; the first ``rank`` pivots are kept;
3. verifies that the kept columns have full rank (and says how well conditioned
   they are), falling back to subset selection from the singular vectors
   (Golub-Klema-Stewart) should the pivoted QR miss;
4. explains each fixed parameter: its column as a combination of the kept ones
   (``R11 x = R12``), e.g. ``d3 ≡ d2`` (a change of d3 acts exactly as the same
   change of d2), the null direction it spans (``d2 - d3``), and for each kept
   parameter the combination it then estimates (``d2 + d3 + d4``).

It works on the triangular factor ``R`` of the Jacobian (``RᵀR = JᵀJ``) from
:meth:`mechcal.core.problem.CalibrationProblem.linearize`, so memory does not grow
with the number of poses.

Linearise at the nominal design: there exact redundancies of the model (parallel
joint axes of a serial arm, a base frame that coincides with the first joint) are
exact, and the scaled singular values fall from O(0.01-1) to rounding (1e-15), a
gap of many orders of magnitude.  At a perturbed design (e.g. the calibrated one)
the same redundancies are only nearly exact: the scaled singular values of the
UR10's nearly parallel axes are 1e-7 and 1e-9, above any rounding tolerance, but
far too small to be estimated from data; the report's ``gap`` says how clear the
cut is.
"""

from __future__ import annotations

import warnings

import numpy as np

from ..errors import RankDeficiencyWarning, UserError
from .common import column_norms
from .identifiability_report import FixedParameter, IdentifiabilityReport, RankInfo
from .parameters import resolve_free, sigma_in_mechanism_units
from .problem import CalibrationProblem
from .uncertainty import combination_text

#: Scaled columns whose norms agree to this relative tolerance are ties in the pivoting.
TIE_TOLERANCE = 1e-9
#: A kept set whose scaled Jacobian is worse conditioned than this draws a warning.
WEAK_CONDITION = 1e6
#: Coefficients (in scaled coordinates) below this are printed as zero.
COEFFICIENT_TOLERANCE = 1e-8


def _free_mask(mechanism, free, fixed):
    return resolve_free(mechanism, None if free is None else free, fixed)


def _scaled_R(mechanism, data, mask, d, sigma, chunk_size):
    sigma_mech = sigma_in_mechanism_units(mechanism, sigma, data)
    problem = CalibrationProblem(mechanism, data, mask, sigma_mech, chunk_size)
    d = mechanism.nominal.copy() if d is None else np.asarray(d, dtype=float).copy()
    if d.shape != mechanism.nominal.shape or not np.isfinite(d).all():
        raise UserError(f"d: expected {mechanism.nominal.size} finite values")
    R = problem.linearize(d).R
    norms = column_norms(R)
    top = norms.max(initial=0.0)
    live = norms > 1e-14 * top if top > 0 else np.zeros(norms.shape, bool)
    Rs = np.zeros_like(R)
    Rs[:, live] = R[:, live] / norms[live]
    return Rs, norms, live, d


def _svd_rank(sv, rcond):
    return int(np.count_nonzero(sv > rcond * sv[0])) if sv.size and sv[0] > 0 else 0


def scaled_rank(mechanism, data, free=None, *, fixed=None, d=None, rcond=1e-10, sigma=None,
                chunk_size=50_000) -> RankInfo:
    """Numerical rank of the column-scaled Jacobian of the ``free`` parameters at ``d``.

    A subset is a maximal identifiable one when its size equals its rank and that
    rank equals the rank of all candidates (fixing one more parameter than needed
    lowers the rank).
    """
    mask = _free_mask(mechanism, free, fixed)
    Rs, _, _, _ = _scaled_R(mechanism, data, mask, d, sigma, chunk_size)
    sv = np.linalg.svd(Rs, compute_uv=False)
    rank = _svd_rank(sv, rcond)
    cond = float(sv[0] / sv[rank - 1]) if rank else float("inf")
    if rank < sv.size:
        cond = float("inf")
    return RankInfo(rank, int(mask.sum()), sv, cond)


def _pivoted_qr(A, priority_rank, tie=TIE_TOLERANCE):
    """Householder QR with column pivoting: largest remaining column norm first, ties
    (within ``tie`` relative) to the lowest ``priority_rank``.  Returns ``R, perm``."""
    A = np.array(A, dtype=float, copy=True)
    m, n = A.shape
    perm = np.arange(n)
    for k in range(min(m, n)):
        norms = np.sqrt(np.einsum("ij,ij->j", A[k:, k:], A[k:, k:]))
        top = norms.max()
        cands = np.flatnonzero(norms >= (1 - tie) * top) if top > 0 else np.arange(norms.size)
        j = k + int(cands[np.argmin(priority_rank[perm[k + cands]])])
        if j != k:
            A[:, [k, j]] = A[:, [j, k]]
            perm[[k, j]] = perm[[j, k]]
        x = A[k:, k]
        alpha = np.sqrt(x @ x)
        if alpha == 0:
            continue
        v = x.copy()
        v[0] += np.copysign(alpha, x[0])
        v /= np.sqrt(v @ v)
        A[k:, k:] -= 2.0 * np.outer(v, v @ A[k:, k:])
        A[k + 1:, k] = 0.0
    return np.triu(A[:n]) if m >= n else np.triu(A), perm


def identifiable_subset(mechanism, data, free=None, *, fixed=None, d=None, rcond=1e-10, sigma=None,
                        priority=None, chunk_size=50_000) -> IdentifiabilityReport:
    """A maximal identifiable subset of the ``free`` parameters and why the others are fixed.

    Parameters
    ----------
    mechanism : Mechanism
    data : Measurements
        The calibration poses (only their inputs and outputs matter, not the fit).
    free : None, 'all', list of names or bool mask (p,), optional
        Candidates (default: all parameters).
    fixed : list of str, optional
        Parameters to leave out of the candidates.
    d : array_like (p,), optional
        Where to linearise (default: the nominal design, where structural
        redundancies are exact).
    rcond : float
        Singular values of the scaled Jacobian below ``rcond`` times the largest
        count as zero.
    sigma : dict, optional
        Standard deviation per channel (data units), as for :func:`mechcal.calibrate`.
    priority : sequence of str, optional
        Among equivalent choices keep the parameter listed first (names not
        listed follow in parameter order).  Default: the parameter order.

    Returns
    -------
    IdentifiabilityReport
    """
    names = tuple(mechanism.parameter_names)
    p = len(names)
    mask = _free_mask(mechanism, free, fixed)
    idx = np.flatnonzero(mask)
    Rs, norms, live, d = _scaled_R(mechanism, data, mask, d, sigma, chunk_size)
    pf = idx.size
    order = list(priority or ())
    unknown = [n for n in order if n not in names]
    if unknown:
        raise UserError(f"priority: unknown parameter {unknown[0]!r}")
    rank_of = {n: k for k, n in enumerate(order)}
    prio = np.array([rank_of.get(names[j], len(order) + j) for j in idx])

    sv = np.linalg.svd(Rs, compute_uv=False)
    rank = _svd_rank(sv, rcond)
    Rq, perm = _pivoted_qr(Rs, prio)
    diag = np.abs(np.diag(Rq))
    diag_rel = diag / diag[0] if diag.size and diag[0] > 0 else diag
    qr_rank = int(np.count_nonzero(diag_rel > rcond))
    notes = []
    if qr_rank != rank:
        notes.append(f"the pivoted QR's diagonal suggests rank {qr_rank}, the singular values "
                     f"rank {rank}; the singular values decide")
    method = "pivoted QR"
    keep_local = np.sort(perm[:rank])
    kept_sv = np.linalg.svd(Rs[:, keep_local], compute_uv=False) if rank else np.zeros(0)
    if rank and _svd_rank(kept_sv, rcond) < rank:
        # The pivoted QR missed (rare): choose from the leading right singular vectors.
        _, _, Vt = np.linalg.svd(Rs)
        _, gks = _pivoted_qr(Vt[:rank], prio)
        keep_local = np.sort(gks[:rank])
        kept_sv = np.linalg.svd(Rs[:, keep_local], compute_uv=False)
        method = "singular vectors"
        perm = np.concatenate([gks[:rank], [j for j in perm if j not in set(gks[:rank])]])
        if _svd_rank(kept_sv, rcond) < rank:
            raise RuntimeError("no full-rank subset of the identifiable size found")  # pragma: no cover
    # Fixed ones in parameter order: the pivots among exact redundancies follow rounding.
    fixed_local = sorted(j for j in perm if j not in set(keep_local))
    kept = np.zeros(p, bool)
    kept[idx[keep_local]] = True

    # Each fixed column as a combination of the kept ones (scaled): Rs_k x = Rs_j.
    details = []
    absorbed_terms = {int(idx[k]): {} for k in keep_local}
    K = Rs[:, keep_local]
    for jl in fixed_local:
        j = int(idx[jl])
        coef = np.zeros(p)
        if not live[jl]:
            details.append(FixedParameter(names[j], "no effect on the measurements", names[j],
                                          coef, 0.0))
            continue
        x, *_ = np.linalg.lstsq(K, Rs[:, jl], rcond=None)
        resid = float(np.linalg.norm(K @ x - Rs[:, jl]))
        x[np.abs(x) < COEFFICIENT_TOLERANCE] = 0.0
        own = x * norms[jl] / norms[keep_local]           # J_j = sum_k own_k J_k
        coef[idx[keep_local]] = own
        acts = f"{names[j]} ≡ {_terms(coef, names)}"
        null = -coef                                      # e_j - sum_k c_k e_k, own units,
        null[j] = 1.0                                     # largest coefficient 1, first positive
        null /= np.abs(null).max()
        null *= np.sign(null[np.flatnonzero(null)[0]])
        details.append(FixedParameter(names[j], acts, _terms(null, names), coef, resid))
        for kl, c in zip(keep_local, own):
            if c != 0:
                absorbed_terms[int(idx[kl])][j] = c
    absorbed = {}
    for k, terms in absorbed_terms.items():
        if terms:
            coef = np.zeros(p)
            coef[k] = 1.0
            for j, c in terms.items():
                coef[j] = c
            absorbed[names[k]] = _terms(coef, names)
    cond = float(kept_sv[0] / kept_sv[-1]) if rank and kept_sv[-1] > 0 else float("inf")
    gap = float(sv[rank - 1] / sv[rank]) if 0 < rank < pf and sv[rank] > 0 else float("inf")
    if rank and cond > WEAK_CONDITION:
        msg = (f"the kept parameters are nearly redundant (condition {cond:.3g} of their scaled "
               f"Jacobian, smallest singular value {kept_sv[-1] / sv[0]:.2g} of the largest): "
               f"near, not exact, redundancies count as identifiable at rcond {rcond:g}; "
               f"linearise at the nominal design, where structural ones are exact, or raise rcond")
        notes.append(msg)
        warnings.warn(msg, RankDeficiencyWarning, stacklevel=2)
    if rank < pf and np.isfinite(gap) and gap < 1e3:
        msg = (f"the cut between identifiable and not is unclear (singular values "
               f"{sv[rank - 1]:.3g} and {sv[rank]:.3g} relative to {sv[0]:.3g} either side of "
               f"rcond {rcond:g}); linearise at the nominal design or adjust rcond")
        notes.append(msg)
        warnings.warn(msg, RankDeficiencyWarning, stacklevel=2)
    return IdentifiabilityReport(
        parameter_names=names, free=mask, kept=kept, rank=rank,
        fixed=tuple(names[idx[j]] for j in fixed_local), details=tuple(details), absorbed=absorbed,
        singular_values=sv, pivot_order=tuple(names[idx[j]] for j in perm),
        pivot_diagonal=diag_rel, kept_singular_values=kept_sv, kept_condition=cond, gap=gap,
        rcond=float(rcond), d=d, method=method, notes=tuple(notes))


def _terms(coef, names) -> str:
    """``combination_text`` with magnitude-aware rounding (coefficients may mix units)."""
    c = np.where(np.abs(coef) > 0, coef, 0.0)
    return combination_text(c, names, tol=1e-300)


__all__ = ["identifiable_subset", "scaled_rank", "IdentifiabilityReport", "FixedParameter", "RankInfo"]
