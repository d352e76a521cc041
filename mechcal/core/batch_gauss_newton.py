"""The Gauss-Newton of :func:`mechcal.core.solver.gauss_newton`, vectorised over data sets of one problem.

The data sets (noise draws: :mod:`mechcal.core.montecarlo`) share the
problem's poses, weights and free parameters and differ in their measured
values.  Every rule of the single solver is applied per data set: the start
values, the least-squares (minimum-norm) step halved while poses leave the
domain, the stopping rule (``ftol``, ``xtol``, the rejected step, ``ATOP``),
the rank rules (rounding, gap, the rank at the nominal design as a cap) and
the covariance ``s² (JᵀJ)⁺``.  A data set that has stopped stops moving.

**Evaluation.**  For an explicit mechanism with exact inputs ``f = v - g(d, s)``:
``f`` and ``df/dd`` of a population of designs come from one call of
:meth:`Mechanism.f_and_df_dd_batch` on the noise-free outputs, a data set's
residual is that plus its output noise, whitened by
:meth:`CalibrationProblem.whiten_batch` (as the subspace stage does); the
start values are common, so their Jacobian is evaluated once.  Otherwise
(implicit constraints, uncertain inputs: the contract has no population
evaluation with per-design inputs or outputs) each data set is linearised by
its own :class:`CalibrationProblem`, the single solver's whitening and QR.

**Linear algebra.**  The column-scaled normal matrix ``G = D JᵀJ D`` (unit
diagonal) and ``D Jᵀ F`` come from one batched product.  Where the bound
``cond(G) <= tr(G) ||G⁻¹||_F`` is at most ``FAST_CONDITION`` (1e10) the step is
``-G⁻¹ D Jᵀ F``: its relative error is about ``eps cond(G)``, at most 1e-6 (for
the Trijoint's 2.5e6, 3e-10); a step's error is corrected by the next step, and
the last steps are below 1e-4 of a standard error; the fixed point, where
``D Jᵀ F`` is rounding, is off by about ``eps N cond(J)`` standard errors
(1e-11 for the Trijoint) against ``eps N`` for QR.  Such a ``G`` has full rank
by every rule of :mod:`mechcal.core.rank` (the smallest relative singular
value of ``J`` exceeds 1e-5 > ``WEAK``).  Every other data set (near or exactly
rank deficient) takes the single solver's route: the QR of ``[J | F]``, the SVD
of the scaled ``R`` and :func:`decide_ranks`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..errors import DomainError, checkpoint
from .common import column_scale
from .rank import GAP, ROUNDING, WEAK
from .solver import ATOP, ATOP_STATISTICAL, SolverOptions, Status, StepSVD
from .uncertainty import analyse

#: Poses evaluated in one population call (designs per call = this // n): cache-sized arrays.
CHUNK_POSES = 4096
#: Normal matrices whose condition bound is at most this are solved directly (module docstring).
FAST_CONDITION = 1e10
#: ``status`` of a data set whose step left the model's domain even after halving (no solution).
FAILED = -1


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
    return rank if cap is None else np.minimum(rank, cap)


@dataclass(frozen=True)
class BatchSolution:
    """The solutions of ``P`` data sets.

    Attributes
    ----------
    d, std_error : ndarray (P, p)
        Solution and standard errors (0 fixed, NaN not identifiable; NaN rows where ``FAILED``).
    status, n_iterations, rank : ndarray of int (P,)
        :class:`~mechcal.core.solver.Status` (or ``FAILED``), accepted steps, final rank.
    sigma_hat : ndarray (P,)
        Residual standard deviation ``sqrt(RSS / (N - rank))`` (whitened units).
    """

    d: np.ndarray
    std_error: np.ndarray
    status: np.ndarray
    n_iterations: np.ndarray
    rank: np.ndarray
    sigma_hat: np.ndarray


class BatchGaussNewton:
    """Gauss-Newton for data sets ``(S + dS_k, V + dV_k)`` of ``problem``'s poses and weights.

    Parameters
    ----------
    problem : CalibrationProblem
        The problem of the base data (free parameters, weights, equations).
    V : ndarray (n, q)
        The outputs the noise is added to (mechanism units).
    options : SolverOptions
    d0 : ndarray (p,)
        Start values.
    structure : StepSVD, optional
        The SVD at the nominal design: its rank caps every iterate's, and where a
        data set has that rank its null directions name the parameters without a
        standard error (as in the single solver).
    """

    def __init__(self, problem, V, options: SolverOptions, d0, structure: StepSVD | None = None):
        self.problem, self.V, self.o, self.d0 = problem, np.asarray(V, float), options, d0
        self.structure = structure
        self.cap = None if structure is None else int(structure.rank)
        self.free = problem.free
        self.pf = int(self.free.sum())
        # The rounding floor of the base data serves every draw: it matters for exact fits only.
        self.n_eq, self.floor = problem.n_equations, problem.rss_floor
        inputs = any(problem.sigma.get(n, 0.0) > 0 for n in problem.mechanism.input_names) \
            if problem.sigma else False
        self.population = problem.mechanism.explicit and not problem.self_calibration and not inputs
        self._structure_null = None if structure is None else self._null(structure)

    def _null(self, svd: StepSVD) -> np.ndarray:
        """Free parameters on a null direction of ``svd`` by the single solver's rule (NaN standard error)."""
        free = np.ones(self.pf, bool)
        return np.isnan(analyse(svd, 1.0, self.n_eq, free, ("",) * self.pf, self.structure).std_error)

    # ------------------------------------------------------------------ linearisation
    def _evaluator(self, dV, dS):
        """``evaluate(rows, D)``: the linearisation of data sets ``rows`` at ``D (P, p)``; and the start's."""
        prob, pf, V = self.problem, self.pf, self.V
        mech, data = prob.mechanism, prob.data
        idx = None if self.free.all() else np.flatnonzero(self.free)
        if self.population:
            step = max(1, CHUNK_POSES // max(data.n, 1))

            def whitened(f, Jd, D):
                fw, Jw = prob.whiten_batch(f, Jd, D)
                Jw = Jw if idx is None else Jw[..., idx]
                return Jw.reshape(len(Jw), -1, pf), fw.reshape(len(fw), -1)

            def evaluate(rows, D):
                parts = []
                for a in range(0, len(D), step):
                    sl = slice(a, a + step)
                    f, Jd, bad = mech.f_and_df_dd_batch(D[sl], data.S, V)
                    parts.append((np.arange(a, a + len(Jd)), *whitened(f + dV[rows[sl]], Jd, D[sl]), bad))
                return _Linearisation(parts, len(D))

            def start():      # common start values: one evaluation, its Jacobian shared by all
                f, Jd, bad = mech.f_and_df_dd_batch(self.d0[None, :], data.S, V)
                J, F = whitened(f + dV, Jd, self.d0[None, :])
                return _Linearisation([(np.arange(len(F)), J[0], F, np.repeat(bad, len(F)))], len(F))
            return evaluate, start
        problems = []
        for k in range(len(dV)):
            ds = dataclasses.replace(data, S=data.S if dS is None else data.S + dS[k], V=V + dV[k])
            problems.append(type(prob)(mech, ds, self.free, prob.sigma, prob.chunk_size))

        def evaluate(rows, D):
            J, F, bad = np.zeros((len(D), pf + 1, pf)), np.zeros((len(D), pf + 1)), np.zeros(len(D), bool)
            for i, (row, d) in enumerate(zip(rows, D)):
                try:
                    lin = problems[row].linearize(d)
                except DomainError:
                    bad[i] = True
                    continue
                J[i, :pf], F[i, :pf] = lin.R, lin.qtf       # [R | Qᵀf] and the rest of |F|: same JᵀJ, JᵀF
                F[i, pf] = np.sqrt(max(lin.rss - float(lin.qtf @ lin.qtf), 0.0))
            return _Linearisation([(np.arange(len(D)), J, F, bad)], len(D))
        return evaluate, (lambda: evaluate(np.arange(len(dV)), np.repeat(self.d0[None, :], len(dV), axis=0)))

    # ------------------------------------------------------------------ decomposition
    def _decompose(self, lin):
        """Per data set: scaled step ``z``, predicted decrease ``pred``, ``rss``, ``rank``, ``scale``,
        ``var`` (diagonal of the scaled ``(JᵀJ)⁺``) and ``null`` (parameters on a null direction)."""
        P, pf = len(lin.G), self.pf
        G, g = lin.G, lin.g
        norms = np.sqrt(np.einsum("pii->pi", G))
        scale = np.ones((P, pf)) if self.o.scaling == "none" else 1.0 / np.where(norms > 0, norms, 1.0)
        out = {"rss": lin.rss.copy(), "rank": np.full(P, pf), "null": np.zeros((P, pf), bool),
               "scale": scale, "z": np.zeros((P, pf)), "pred": np.zeros(P), "var": np.zeros((P, pf))}
        fast = np.zeros(P, bool)
        if self.cap is None or self.cap >= pf:
            Gs = G * scale[:, :, None] * scale[:, None, :]
            gs = g * scale
            with np.errstate(all="ignore"):
                try:
                    Ginv = (np.broadcast_to(np.linalg.inv(Gs[:1]), Gs.shape) if lin.shared
                            else np.linalg.inv(np.where(lin.bad[:, None, None], np.eye(pf), Gs)))
                except np.linalg.LinAlgError:      # some matrix exactly singular: all take the SVD route
                    Ginv = None
                if Ginv is not None:
                    bound = np.einsum("pii->p", Gs) * np.sqrt(np.einsum("pij,pij->p", Ginv, Ginv))
                    limit = min(FAST_CONDITION, 1e-2 / max(self.o.rcond, WEAK) ** 2)
                    fast = np.isfinite(bound) & (bound <= limit)
                    z = -np.einsum("pij,pj->pi", Ginv, gs)
                    out.update(z=z, pred=-np.einsum("pi,pi->p", gs, z), var=np.einsum("pii->pi", Ginv).copy())
        slow = ~fast & ~lin.bad
        if slow.any():
            for key, value in self._svd(*lin.jf(np.flatnonzero(slow))).items():
                out[key][slow] = value
        return out

    def _svd(self, J, F):
        """The single solver's route (``linearize``, ``decompose``): QR of ``[J | F]``, SVD of scaled R."""
        pf = self.pf
        R = np.linalg.qr(np.concatenate([J, F[..., None]], axis=2), mode="r")
        Rj, qtf = R[:, :pf, :pf], R[:, :pf, pf]
        scale = column_scale(Rj, self.o.scaling)
        W, sig, Vt = np.linalg.svd(Rj * scale[:, None, :])
        rank = decide_ranks(sig, self.o.rcond, self.cap)
        keep = np.arange(pf) < rank[:, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            rhs = np.where(keep, -np.einsum("pij,pi->pj", W, qtf) / sig, 0.0)
            inv2 = np.where(keep, 1.0 / sig**2, 0.0)
        V = Vt.transpose(0, 2, 1)
        null = np.zeros((len(J), pf), bool)
        for i in np.flatnonzero(rank < pf):      # rank deficient: the single solver's rule, per data set
            null[i] = (self._structure_null if rank[i] == self.cap
                       else self._null(StepSVD(scale[i], sig[i], V[i], Rj[i], int(rank[i]), rhs[i])))
        return {"z": np.einsum("pij,pj->pi", V, rhs), "pred": ((rhs * sig) ** 2).sum(axis=1),
                "var": np.einsum("pij,pj->pi", V**2, inv2), "rank": rank, "scale": scale, "null": null}

    # ------------------------------------------------------------------ iterations
    def _step(self, evaluate, rows, d, delta, max_halvings=10):
        """``d + delta`` and its linearisation; ``delta`` halved for data sets leaving the domain."""
        trial = d.copy()
        trial[:, self.free] += delta
        lin = evaluate(rows, trial)
        todo = np.flatnonzero(lin.bad)
        for _ in range(max_halvings):
            if not todo.size:
                break
            delta = delta.copy()
            delta[todo] /= 2
            retry = d[todo].copy()
            retry[:, self.free] += delta[todo]
            again = evaluate(rows[todo], retry)
            ok = ~again.bad
            trial[todo[ok]] = retry[ok]
            lin.replace(todo, again)
            todo = todo[~ok]
        return trial, lin

    def solve(self, dV, dS=None) -> BatchSolution:
        """Calibrate the data sets of output noise ``dV (P, n, q)`` (and input noise ``dS (P, n, r)``)."""
        o, free, P = self.o, self.free, len(dV)
        evaluate, start = self._evaluator(np.asarray(dV, float), dS)
        rows = np.arange(P)
        d = np.repeat(self.d0[None, :], P, axis=0)
        lin = start()
        st = self._decompose(lin)
        status = np.where(lin.bad, FAILED, int(Status.MAX_ITERATIONS))
        iters = np.zeros(P, int)
        active = ~lin.bad
        for _ in range(o.max_iterations):
            a = np.flatnonzero(active)
            at_optimum = (st["pred"][a] <= o.ftol * st["rss"][a]) | (st["rss"][a] <= self.floor)
            status[a[at_optimum]] = Status.DEVIATIONS_STALLED
            active[a[at_optimum]] = False
            a = a[~at_optimum]
            if not a.size:
                break
            checkpoint("solving")
            z, scale = st["z"][a], st["scale"][a]
            d_new, lin = self._step(evaluate, rows[a], d[a], scale * z)
            failed = lin.bad
            status[a[failed]], active[a[failed]] = FAILED, False
            new = self._decompose(lin)
            cost, cost_new = st["rss"][a], new["rss"]
            stalled = ((np.abs(cost - cost_new) <= o.ftol * np.maximum(cost_new, 1e-300))
                       | (np.maximum(cost, cost_new) <= self.floor))
            worse = ~failed & (cost_new > cost)
            dof = np.maximum(self.n_eq - st["rank"][a], 1)
            at_top = st["pred"][a] <= np.maximum(ATOP, ATOP_STATISTICAL / dof) * cost
            status[a[worse]] = np.where((stalled | at_top)[worse], Status.DEVIATIONS_STALLED,
                                        Status.DEVIATIONS_INCREASED)
            active[a[worse]] = False
            ok = ~failed & ~worse
            d_s = d_new[:, free] / scale
            step_norm, d_norm = np.sqrt((z * z).sum(axis=1)), np.sqrt((d_s * d_s).sum(axis=1))
            small = ok & (step_norm <= o.xtol * (d_norm + o.xtol))
            d[a[ok]] = d_new[ok]
            for key, value in new.items():
                st[key][a[ok]] = value[ok]
            iters[a[ok]] += 1
            status[a[small]] = Status.SMALL_STEP
            status[a[ok & stalled & ~small]] = Status.DEVIATIONS_STALLED
            active[a[ok & (small | stalled)]] = False
        return self._finish(d, st, status, iters)

    def _finish(self, d, st, status, iters) -> BatchSolution:
        rank, failed = st["rank"], status == FAILED
        dof = self.n_eq - rank
        with np.errstate(invalid="ignore", divide="ignore"):
            s2 = np.where(dof > 0, st["rss"] / np.maximum(dof, 1), np.nan)
            se_free = st["scale"] * np.sqrt(np.maximum(s2[:, None] * st["var"], 0.0))
        se_free[st["null"]] = np.nan
        se = np.zeros(d.shape)
        se[:, self.free] = se_free
        d = d.copy()
        d[failed], se[failed], s2[failed] = np.nan, np.nan, np.nan
        return BatchSolution(d, se, status, iters, np.where(failed, 0, rank), np.sqrt(s2))


class _Linearisation:
    """Whitened ``J (P, N, pf)`` and ``F (P, N)`` of ``P`` data sets, kept as the blocks they were
    evaluated in (no copy), with ``G = JᵀJ``, ``g = JᵀF``, ``rss = |F|²`` and ``bad`` per data set.

    ``parts``: ``(positions, J, F, bad)``; a ``J (N, pf)`` of two dimensions is shared by its positions.
    """

    def __init__(self, parts, P):
        self.P, self.parts = P, []
        first = parts[0][1]
        self.shared = first.ndim == 2
        pf = first.shape[-1]
        self.G, self.g = np.empty((P, pf, pf)), np.empty((P, pf))
        self.rss, self.bad = np.empty(P), np.empty(P, bool)
        for pos, J, F, bad in parts:
            if J.ndim == 2:
                # Row by row (a matrix product's rounding may depend on how many rows it has).
                self.G[pos], self.g[pos] = J.T @ J, np.matmul(F[:, None], J)[:, 0]
            else:
                self.G[pos], self.g[pos] = np.matmul(J.transpose(0, 2, 1), J), np.matmul(F[:, None], J)[:, 0]
            self.rss[pos] = np.einsum("pn,pn->p", F, F)
            self.bad[pos] = bad
            self.parts.append((pos, J, F))
        # Non-finite values or derivatives (they reach G, g or rss): outside the domain, as in the solver.
        self.bad |= ~(np.isfinite(self.G).all(axis=(1, 2)) & np.isfinite(self.g).all(axis=1)
                      & np.isfinite(self.rss))

    def replace(self, positions, other: "_Linearisation") -> None:
        """Take ``other``'s data sets (its position ``i`` is this one's ``positions[i]``)."""
        self.shared = False
        for name in ("G", "g", "rss", "bad"):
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
