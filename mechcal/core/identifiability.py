"""Identifiability: a maximal identifiable subset of the parameters, and why the rest is fixed.

``parameters: identifiable`` asks the engine to calibrate only parameters the data
determine.  :func:`identifiable_subset` linearises the problem at ``d`` (default:
the nominal design), scales the columns of the Jacobian to unit norm (so that
mm and rad compare) and

1. takes the numerical rank from the singular values of the scaled Jacobian
   by the solver's own rule (:func:`mechcal.core.rank.decide_rank`: rcond,
   rounding and gaps), so that the kept set is what the solver counts as full
   rank;
2. picks the parameters to keep by that pivoted QR (LAPACK ``geqp3``): at each
   step the column with the largest part not yet explained by the kept ones;
   ties (norms equal to about 1e-8, as for duplicated effects and the unit
   norms of the first step) go to the parameter that comes first in
   ``priority`` (default: the frames' parameters where the mechanism declares
   them, then the mechanism's parameter order), so the choice is
   deterministic; the first ``rank`` pivots are kept;
3. verifies that the kept columns have full rank by the same rule (and says
   how well conditioned they are), falling back to subset selection from the
   singular vectors (Golub-Klema-Stewart) should the pivoted QR miss, and then
   to a greedy choice in the pivots' order: a relative threshold can leave no
   subset of the full rank (a large ``rcond``), and then the largest subset
   found of full rank is kept and the note says so;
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

import numpy as np

from ..errors import RankDeficiencyWarning, UserError, warn
from .common import column_norms, lapack
from .identifiability_report import FixedParameter, IdentifiabilityReport, RankInfo
from .parameters import resolve_free, sigma_in_mechanism_units
from .problem import CalibrationProblem
from .rank import decide_rank

#: Remaining column norms equal to within about this (relative) are a tie in the pivoting.
TIE_TOLERANCE = 1e-8
#: A kept set whose scaled Jacobian is worse conditioned than this draws a warning.
WEAK_CONDITION = 1e6
#: Coefficients (in scaled coordinates) below this are printed as zero.
COEFFICIENT_TOLERANCE = 1e-8


def _scale(R):
    """Unit-norm columns of ``R`` (columns of no effect stay zero), the norms and the live mask."""
    norms = column_norms(R)
    top = norms.max(initial=0.0)
    live = norms > 1e-14 * top if top > 0 else np.zeros(norms.shape, bool)
    Rs = R / np.where(live, norms, np.inf)
    return Rs, norms, live


def _linearized(mechanism, data, mask, d, sigma, chunk_size):
    sigma_mech = sigma_in_mechanism_units(mechanism, sigma, data)
    problem = CalibrationProblem(mechanism, data, mask, sigma_mech, chunk_size)
    d = mechanism.nominal.copy() if d is None else np.asarray(d, dtype=float).copy()
    if d.shape != mechanism.nominal.shape or not np.isfinite(d).all():
        raise UserError(f"expected {mechanism.nominal.size} finite values", key="d")
    return problem.linearize(d), d


def scaled_rank(mechanism, data, free=None, *, fixed=None, d=None, rcond=1e-10, sigma=None,
                chunk_size=50_000) -> RankInfo:
    """Numerical rank of the column-scaled Jacobian of the ``free`` parameters at ``d``.

    A subset is a maximal identifiable one when its size equals its rank and that
    rank equals the rank of all candidates (fixing one more parameter than needed
    lowers the rank).
    """
    mask = resolve_free(mechanism, free, fixed)
    lin, _ = _linearized(mechanism, data, mask, d, sigma, chunk_size)
    sv = np.linalg.svd(_scale(lin.R)[0], compute_uv=False)
    rank = decide_rank(sv, rcond).rank
    cond = float(sv[0] / sv[rank - 1]) if rank else float("inf")
    if rank < sv.size:
        cond = float("inf")
    return RankInfo(rank, int(mask.sum()), sv, cond)


def _pivoted_qr(A, prio):
    """QR with column pivoting (LAPACK geqp3): the diagonal of R and the pivots (indices into A).

    Ties go to the column of lowest ``prio``: each column is scaled by
    ``1 + TIE_TOLERANCE (n - k)`` for its place ``k`` in the priority order,
    so that norms equal to within ``TIE_TOLERANCE`` (identical effects, the
    unit norms of the first step) are decided by priority, never by rounding.
    """
    n = A.shape[1]
    prio = np.asarray(prio)
    if n < 2 or (np.diff(prio) > 0).all():
        place = np.arange(n)                 # already in priority order
    else:
        place = np.empty(n)
        place[np.argsort(prio, kind="stable")] = np.arange(n)
    B = np.array(A * (1.0 + TIE_TOLERANCE * (n - place)), order="F")
    qr, jpvt, _, _, info = lapack().dgeqp3(B, overwrite_a=True)
    if info != 0:  # pragma: no cover - LAPACK reports only argument errors here
        raise RuntimeError(f"geqp3 failed with info={info}")
    return np.abs(np.diag(qr)), jpvt - 1


def analyse_linearization(mechanism, lin, mask, d, rcond, priority=None,
                          kept_sigma=None) -> IdentifiabilityReport:
    """A maximal identifiable subset of the candidates ``mask`` from the linearisation ``lin``.

    ``kept_sigma(keep)``, optional: the singular values of the kept columns
    (unit-norm scaled) where the caller computes them anyway (the solver's
    first decomposition of the restricted problem).
    """
    names = tuple(mechanism.parameter_names)
    p = len(names)
    idx = np.flatnonzero(mask)
    Rs, norms, live = _scale(lin.R)
    pf = idx.size
    if priority is None and mechanism.frames is not None:
        # Ties between equivalent parameters (a first joint's position and the base frame's) go to the
        # frames: what is kept then says where the machine stands.
        priority = mechanism.frames.parameter_names
    order = list(priority or ())
    unknown = [n for n in order if n not in names]
    if unknown:
        raise UserError(f"unknown parameter {unknown[0]!r}", key="priority")
    if order:
        rank_of = {n: k for k, n in enumerate(order)}
        prio = np.array([rank_of.get(names[j], len(order) + j) for j in idx])
    else:
        prio = idx                       # the parameter order

    # The size is the solver's rank of all candidates (its rule on their singular values), so
    # that what is kept is what the solver then counts as full rank; the pivoted QR picks them
    # (its diagonal falls like the singular values, within a factor of the size).
    diag, perm = _pivoted_qr(Rs, prio)
    diag_rel = diag / diag[0] if diag.size and diag[0] > 0 else diag
    all_sv = lapack().dgesdd(Rs, compute_uv=0)[1] if pf else np.zeros(0)
    sv_rel = all_sv / all_sv[0] if all_sv.size and all_sv[0] > 0 else all_sv
    decision = decide_rank(all_sv, rcond)
    rank = decision.rank
    notes = []
    method = "pivoted QR"
    keep_local = np.sort(perm[:rank])
    if not rank:
        kept_sv = np.zeros(0)
    elif kept_sigma is not None:
        kept_sv = np.asarray(kept_sigma(keep_local))
    else:
        kept_sv = lapack().dgesdd(Rs[:, keep_local], compute_uv=0)[1]
    if rank and decide_rank(kept_sv, rcond).rank < rank:
        # The pivoted QR missed (rare): choose from the leading right singular vectors, else
        # column by column in the pivots' order (a relative threshold may leave no subset of
        # the full rank: then the largest one found is kept, and said).
        keep_local, kept_sv, perm, method = _other_subset(Rs, perm, prio, rank, rcond)
        if kept_sv.size < rank:
            msg = (f"no {rank} of the candidates have full rank at rcond {rcond:g} (all of them do): "
                   f"{kept_sv.size} kept; a smaller rcond keeps more")
            notes.append(msg)
            warn(msg, RankDeficiencyWarning)
            rank = kept_sv.size
        if kept_sigma is not None:
            kept_sigma(keep_local)
    # Fixed ones in parameter order: the pivots among exact redundancies follow rounding.
    is_kept = np.zeros(pf, bool)
    is_kept[keep_local] = True
    fixed_local = np.flatnonzero(~is_kept)
    kept = np.zeros(p, bool)
    kept[idx[keep_local]] = True

    explain = _Explanations(Rs, norms, live, idx, keep_local, fixed_local, names)
    cond = float(kept_sv[0] / kept_sv[-1]) if rank and kept_sv[-1] > 0 else float("inf")
    cut = float(sv_rel[rank - 1] / sv_rel[rank]) if 0 < rank < pf and sv_rel[rank] > 0 \
        else float("inf")
    if rank and cond > WEAK_CONDITION:
        msg = (f"the kept parameters are nearly redundant (condition {cond:.3g} of their scaled "
               f"Jacobian, smallest singular value {kept_sv[-1] / kept_sv[0]:.2g} of the largest): "
               f"near, not exact, redundancies count as identifiable at rcond {rcond:g}; "
               f"linearise at the nominal design, where structural ones are exact, or raise rcond")
        notes.append(msg)
        warn(msg, RankDeficiencyWarning)
    if rank < pf and np.isfinite(cut) and cut < 1e3:
        msg = (f"the cut between identifiable and not is unclear (singular values {sv_rel[rank - 1]:.3g} "
               f"and {sv_rel[rank]:.3g} of the largest either side of the cut, rcond {rcond:g}); "
               f"linearise at the nominal design or adjust rcond")
        notes.append(msg)
        warn(msg, RankDeficiencyWarning)
    return IdentifiabilityReport(
        parameter_names=names, free=np.asarray(mask, bool).copy(), kept=kept, rank=rank,
        fixed=tuple(names[idx[j]] for j in fixed_local), explain=explain, scaled_R=Rs,
        pivots=idx[perm],
        pivot_diagonal=diag_rel, kept_singular_values=kept_sv, kept_condition=cond,
        rcond=float(rcond), d=np.asarray(d, float).copy(), method=method, notes=tuple(notes),
        rank_text=decision.text)


def _other_subset(Rs, perm, prio, rank, rcond):
    """``(kept columns, their singular values, pivot order, method)`` where the first ``rank`` pivots
    are not of full rank: the singular vectors' choice (Golub-Klema-Stewart), else a greedy one."""
    _, gks = _pivoted_qr(np.linalg.svd(Rs)[2][:rank], prio)
    keep = np.sort(gks[:rank])
    sv = np.linalg.svd(Rs[:, keep], compute_uv=False)
    order = np.concatenate([gks[:rank], [j for j in perm if j not in set(gks[:rank])]])
    if decide_rank(sv, rcond).rank == rank:
        return keep, sv, order, "singular vectors"
    chosen = []
    for j in perm:             # add a column where it raises the rank by the solver's rule
        trial = sorted(chosen + [int(j)])
        tsv = np.linalg.svd(Rs[:, trial], compute_uv=False)
        if decide_rank(tsv, rcond).rank == len(trial):
            chosen, sv = trial, tsv
            if len(chosen) == rank:
                break
    keep = np.array(chosen, dtype=int)
    order = np.concatenate([[j for j in perm if j in set(chosen)], [j for j in perm if j not in set(chosen)]])
    return keep, sv, order.astype(int), "greedy"


class _Explanations:
    """Each fixed column as a combination of the kept ones, solved when first asked for."""

    def __init__(self, Rs, norms, live, idx, keep_local, fixed_local, names):
        self.args = (Rs, norms, live, idx, keep_local, fixed_local, names)

    def __call__(self) -> tuple:
        Rs, norms, live, idx, keep_local, fixed_local, names = self.args
        if not fixed_local.size:
            return ()
        K = Rs[:, keep_local]
        X = np.linalg.lstsq(K, Rs[:, fixed_local], rcond=None)[0] if keep_local.size else \
            np.zeros((0, fixed_local.size))
        resid = np.linalg.norm(K @ X - Rs[:, fixed_local], axis=0)
        X[np.abs(X) < COEFFICIENT_TOLERANCE] = 0.0
        out = []
        for c, jl in enumerate(fixed_local):
            coef = np.zeros(len(names))
            if live[jl]:
                coef[idx[keep_local]] = X[:, c] * norms[jl] / norms[keep_local]   # J_j = sum c_k J_k
            out.append(FixedParameter(names[idx[jl]], coef, float(resid[c]), names, bool(live[jl])))
        return tuple(out)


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
        count as zero (with the gap rule of :mod:`mechcal.core.rank`).
    sigma : dict, optional
        Standard deviation per channel (data units), as for :func:`mechcal.calibrate`.
    priority : sequence of str, optional
        Among equivalent choices keep the parameter listed first (names not
        listed follow in parameter order).  Default: the frames' parameters
        (``Mechanism.frames``) first, then the parameter order.

    Returns
    -------
    IdentifiabilityReport
    """
    mask = resolve_free(mechanism, free, fixed)
    lin, d = _linearized(mechanism, data, mask, d, sigma, chunk_size)
    return analyse_linearization(mechanism, lin, mask, d, rcond, priority)


__all__ = ["identifiable_subset", "analyse_linearization", "scaled_rank", "IdentifiabilityReport",
           "FixedParameter", "RankInfo"]
