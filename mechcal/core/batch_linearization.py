"""Linearisations of many data sets of one problem at once (the batched solver's evaluation).

The data sets (noise draws: :mod:`mechcal.core.montecarlo`) share the
problem's poses, weights and free parameters and differ in their measured
values.  For an explicit mechanism with exact inputs ``f = v - g(d, s)``,
``f`` and ``df/dd`` of a population of designs come from one call of
:meth:`Mechanism.f_and_df_dd_batch` on the noise-free outputs, a data set's
residual is that plus its output noise, whitened by
:meth:`CalibrationProblem.whiten_batch` (as the subspace stage does); the
start values are common, so their Jacobian is evaluated once.  Otherwise
(implicit constraints, uncertain inputs: the contract has no population
evaluation with per-design inputs or outputs) each data set is linearised by
its own :class:`CalibrationProblem`, the single solver's whitening and QR.

A robust loss (:mod:`mechcal.core.robust`) weights each data set's poses by
its own scale, as iteratively reweighted least squares does in the single solver.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..errors import DomainError
from .rank import GAP, ROUNDING, WEAK, structure_cap
from .robust import Loss, pose_terms

#: Poses evaluated in one population call (designs per call = this // n): cache-sized arrays.
CHUNK_POSES = 4096


def decide_ranks(sigma, rcond: float, cap: int | None = None) -> np.ndarray:
    """:func:`mechcal.core.rank.decide_rank` for each row of ``sigma (P, k)`` (descending): ranks ``(P,)``."""
    sigma = np.asarray(sigma, dtype=float)
    P, k = sigma.shape
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = sigma / sigma[:, :1]
        rank = np.count_nonzero(rel > max(float(rcond), ROUNDING), axis=1)
        ratios = rel[:, :-1] / rel[:, 1:]
    if k > 1:
        last = rel[np.arange(P), np.maximum(rank - 1, 0)]
        hit = (rel[:, 1:] < WEAK) & (ratios >= GAP) & (np.arange(k - 1) < (rank - 1)[:, None])
        cut = (rank > 1) & (last < WEAK) & hit.any(axis=1)
        rank = np.where(cut, np.argmax(hit, axis=1) + 1, rank)
    return rank if cap is None else structure_cap(rel, rank, cap)


def batch_evaluator(problem, V, d0, free, pf, population, loss_name, dV, dS):
    """``(evaluate, start, whitened)``: ``evaluate(rows, D, c)`` linearises data sets ``rows`` at
    ``D (P, p)`` with the loss scales ``c (P,)`` (None: least squares); ``start(c)`` at the common
    start values; ``whitened(rows, D)`` their whitened residuals ``(P, N)`` (before any loss)."""
    mech, data = problem.mechanism, problem.data
    idx = None if free.all() else np.flatnonzero(free)
    m = mech.shape["m"]
    if population:
        step = max(1, CHUNK_POSES // max(data.n, 1))

        def whitened(f, Jd, D, c):
            fw, Jw = problem.whiten_batch(f, Jd, D)
            Jw = Jw if idx is None else Jw[..., idx]
            own = Jw is not Jd           # a copy of ours (whitened, or the free columns), not the mechanism's
            Jw, fw = Jw.reshape(len(Jw), -1, pf), fw.reshape(len(fw), -1)
            if c is None:
                return Jw, fw, None
            cost, w = pose_terms(loss_name, np.asarray(c, float)[:, None], fw.reshape(len(fw), -1, m))
            root = np.repeat(np.sqrt(w), m, axis=1)         # a pose's rows share its weight
            # In place where Jw is our own copy: a fresh MB-sized array costs its page faults.
            return np.multiply(Jw, root[..., None], out=Jw if own else None), fw * root, cost.sum(axis=1)

        def evaluate(rows, D, c=None):
            parts = []
            for a in range(0, len(D), step):
                sl = slice(a, a + step)
                f, Jd, bad = mech.f_and_df_dd_batch(D[sl], data.S, V)
                cs = None if c is None else np.asarray(c)[sl]
                parts.append((np.arange(a, a + len(Jd)), *whitened(f + dV[rows[sl]], Jd, D[sl], cs), bad))
            return BatchLinearisation(parts, len(D))

        def start(c=None):      # common start values: one evaluation, its Jacobian shared by all
            f, Jd, bad = mech.f_and_df_dd_batch(d0[None, :], data.S, V)
            if c is not None:      # each data set its own weights: no Jacobian to share
                return evaluate(np.arange(len(dV)), np.repeat(d0[None, :], len(dV), axis=0), c)
            J, F, _ = whitened(f + dV, Jd, d0[None, :], None)
            return BatchLinearisation([(np.arange(len(F)), J[0], F, None, np.repeat(bad, len(F)))], len(F))

        def residuals(rows, D):
            f = mech.f_batch(D, data.S, V)[0] + dV[rows]
            return problem.whiten_batch(f, None, D)[0].reshape(len(D), -1)
        return evaluate, start, residuals
    problems = []
    for k in range(len(dV)):
        ds = dataclasses.replace(data, S=data.S if dS is None else data.S + dS[k], V=V + dV[k])
        problems.append(type(problem)(mech, ds, free, problem.sigma, problem.chunk_size))

    def evaluate(rows, D, c=None):
        P = len(D)
        J, F, bad = np.zeros((P, pf + 1, pf)), np.zeros((P, pf + 1)), np.zeros(P, bool)
        cost = np.zeros(P)
        for i, (row, d) in enumerate(zip(rows, D)):
            prob = problems[row] if c is None else problems[row].with_loss(Loss(loss_name, float(c[i])))
            try:
                lin = prob.linearize(d)
            except DomainError:
                bad[i] = True
                continue
            J[i, :pf], F[i, :pf] = lin.R, lin.qtf       # [R | Qᵀf] and the rest of |F|: same JᵀJ, JᵀF
            F[i, pf] = np.sqrt(max(lin.rss - float(lin.qtf @ lin.qtf), 0.0))
            cost[i] = lin.cost
        return BatchLinearisation([(np.arange(P), J, F, None if c is None else cost, bad)], P)

    def residuals(rows, D):
        return np.stack([problems[row].whitened(d)[0].ravel() for row, d in zip(rows, D)])

    def start(c=None):
        return evaluate(np.arange(len(dV)), np.repeat(d0[None, :], len(dV), axis=0), c)
    return evaluate, start, residuals


class BatchLinearisation:
    """Whitened ``J (P, N, pf)`` and ``F (P, N)`` of ``P`` data sets, kept as the blocks they were
    evaluated in (no copy), with ``G = JᵀJ``, ``g = JᵀF``, ``rss = |F|²``, the ``cost`` (the robust
    loss's, else ``rss``) and ``bad`` per data set.

    ``parts``: ``(positions, J, F, cost or None, bad)``; a ``J (N, pf)`` of two dimensions is
    shared by its positions.
    """

    def __init__(self, parts, P):
        self.P, self.parts = P, []
        first = parts[0][1]
        self.shared = first.ndim == 2
        pf = first.shape[-1]
        self.G, self.g = np.empty((P, pf, pf)), np.empty((P, pf))
        self.rss, self.cost, self.bad = np.empty(P), np.empty(P), np.empty(P, bool)
        for pos, J, F, cost, bad in parts:
            if J.ndim == 2:
                # Row by row (a matrix product's rounding may depend on how many rows it has).
                self.G[pos], self.g[pos] = J.T @ J, np.matmul(F[:, None], J)[:, 0]
            else:
                self.G[pos], self.g[pos] = np.matmul(J.transpose(0, 2, 1), J), np.matmul(F[:, None], J)[:, 0]
            self.rss[pos] = np.einsum("pn,pn->p", F, F)
            self.cost[pos] = self.rss[pos] if cost is None else cost
            self.bad[pos] = bad
            self.parts.append((pos, J, F))
        # Non-finite values or derivatives (they reach G, g or rss): outside the domain, as in the solver.
        self.bad |= ~(np.isfinite(self.G).all(axis=(1, 2)) & np.isfinite(self.g).all(axis=1)
                      & np.isfinite(self.rss) & np.isfinite(self.cost))

    def replace(self, positions, other: "BatchLinearisation") -> None:
        """Take ``other``'s data sets (its position ``i`` is this one's ``positions[i]``)."""
        self.shared = False
        for name in ("G", "g", "rss", "cost", "bad"):
            getattr(self, name)[positions] = getattr(other, name)
        self.parts += [(positions[pos], J, F) for pos, J, F in other.parts]

    def jf(self, sel):
        """``J``, ``F`` of the data sets ``sel`` (indices), later parts overriding earlier ones."""
        J = F = None
        for pos, Jb, Fb in self.parts:
            loc = np.full(self.P, -1)
            loc[pos] = np.arange(len(pos))
            at = loc[sel]
            use = at >= 0
            if J is None:
                J, F = np.zeros((len(sel),) + Jb.shape[-2:]), np.zeros((len(sel), Fb.shape[-1]))
            J[use] = Jb if Jb.ndim == 2 else Jb[at[use]]
            F[use] = Fb[at[use]]
        return J, F
