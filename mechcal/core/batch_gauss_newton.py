"""The Gauss-Newton of :func:`mechcal.core.solver.gauss_newton`, vectorised over data sets of one problem.

The data sets (noise draws: :mod:`mechcal.core.montecarlo`) share the
problem's poses, weights and free parameters and differ in their measured
values (:mod:`mechcal.core.batch_linearization` evaluates them).  Every rule
of the single solver is applied per data set, from the one place it is
written (:mod:`mechcal.core.step_control`): the start values, the undamped
minimum-norm step first (halved while poses leave the domain), damped steps
(Levenberg-Marquardt or dogleg) only after it fails, the acceptance and
stopping rules (``ftol``, ``xtol``, ``ATOP``), the rank rules (rounding, gap,
the rank at the nominal design as a cap), a robust loss's reweighted passes
with each data set's own scale, and the covariance ``s² (JᵀJ)⁺``.  A data set
that has stopped stops moving.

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
of the scaled ``R`` and :func:`decide_ranks`.  Damped steps, rare and far from
the solution, come from the eigendecomposition of the scaled ``G`` (the
components beyond the rank left out, as in the single solver).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import checkpoint
from . import step_control as sc
from .batch_linearization import BatchLinearisation, batch_evaluator, decide_ranks
from .common import column_scale
from .rank import WEAK
from .robust import MAD_TO_SIGMA, ROBUST_PASSES, auto_loss_scale, scale_settled
from .solver import SolverOptions, Status, StepSVD
from .step_control import Damping
from .uncertainty import analyse

__all__ = ["BatchGaussNewton", "BatchSolution", "FAILED", "decide_ranks", "BatchLinearisation"]

#: Normal matrices whose condition bound is at most this are solved directly (module docstring).
FAST_CONDITION = 1e10
#: ``status`` of a data set whose steps all left the model's domain (no solution).
FAILED = -1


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
        The single solver's settings (``loss``, ``loss_scale`` and ``step_control`` among them).
    d0 : ndarray (p,)
        Start values.
    structure : StepSVD, optional
        The SVD at the nominal design: its rank caps every iterate's, and where a
        data set has that rank its null directions name the parameters without a
        standard error (as in the single solver).
    """

    def __init__(self, problem, V, options: SolverOptions, d0, structure: StepSVD | None = None):
        self.problem, self.V, self.o, self.d0 = problem, np.asarray(V, float), options, np.asarray(d0, float)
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

    # ------------------------------------------------------------------ decomposition
    def _decompose(self, lin):
        """Per data set: scaled step ``z``, predicted decrease ``pred``, ``rss``, ``cost``, ``rank``,
        ``scale``, ``var`` (diagonal of the scaled ``(JᵀJ)⁺``) and ``null`` (parameters on a null
        direction)."""
        P, pf = len(lin.G), self.pf
        G, g = lin.G, lin.g
        norms = np.sqrt(np.einsum("pii->pi", G))
        scale = np.ones((P, pf)) if self.o.scaling == "none" else 1.0 / np.where(norms > 0, norms, 1.0)
        out = {"rss": lin.rss.copy(), "cost": lin.cost.copy(), "rank": np.full(P, pf),
               "null": np.zeros((P, pf), bool), "scale": scale, "z": np.zeros((P, pf)),
               "pred": np.zeros(P), "var": np.zeros((P, pf))}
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

    @staticmethod
    def _rotated(lin, st, rows):
        """``(s, h, keep, Q)`` of data sets ``rows``: the eigendecomposition of their scaled ``G``."""
        scale = st["scale"][rows]
        Gs = lin.G[rows] * scale[:, :, None] * scale[:, None, :]
        lam, Q = np.linalg.eigh(Gs)
        lam, Q = lam[:, ::-1], Q[:, :, ::-1]                     # descending, as the SVD's
        h = np.einsum("pji,pj->pi", Q, lin.g[rows] * scale)
        keep = np.arange(lam.shape[1]) < st["rank"][rows][:, None]
        return np.maximum(lam, 0.0), h, keep, Q

    # ------------------------------------------------------------------ iterations
    def _step(self, evaluate, rows, d, delta, c, max_halvings=10):
        """``d + delta`` and its linearisation; ``delta`` halved for data sets leaving the domain."""
        trial = d.copy()
        trial[:, self.free] += delta
        lin = evaluate(rows, trial, c)
        todo = np.flatnonzero(lin.bad)
        for _ in range(max_halvings):
            if not todo.size:
                break
            delta = delta.copy()
            delta[todo] /= 2
            retry = d[todo].copy()
            retry[:, self.free] += delta[todo]
            again = evaluate(rows[todo], retry, None if c is None else c[todo])
            ok = ~again.bad
            trial[todo[ok]] = retry[ok]
            lin.replace(todo, again)
            todo = todo[~ok]
        return trial, lin, delta

    def _iterate(self, evaluate, d, lin, c, status, iters, damping):
        """Iterate the active data sets (``status`` MAX_ITERATIONS) from ``d``; update in place."""
        o, free = self.o, self.free
        st = self._decompose(lin)
        status[lin.bad & (status == int(Status.MAX_ITERATIONS))] = FAILED
        active = status == int(Status.MAX_ITERATIONS)
        for _ in range(o.max_iterations):
            a = np.flatnonzero(active)
            at_opt = sc.at_optimum(st["pred"][a], st["rss"][a], o.ftol, self.floor)
            status[a[at_opt]], active[a[at_opt]] = Status.DEVIATIONS_STALLED, False
            a = a[~at_opt]
            if not a.size:
                break
            checkpoint("solving")
            cost = st["cost"][a]
            # The undamped step first: Gauss-Newton (inside the trust radius, for the dogleg; its
            # length is the scaled minimum-norm step's, ``z``: no eigendecomposition needed for it).
            tried = (np.ones(a.size, bool) if damping.kind == "lm"
                     else sc.step_norm(st["z"][a]) <= damping.value[a])
            damp = a[~tried]
            t = np.flatnonzero(tried)
            if t.size:
                ca = None if c is None else c[a[t]]
                step = st["scale"][a[t]] * st["z"][a[t]]
                d_new, new_lin, delta = self._step(evaluate, a[t], d[a[t]], step, ca)
                new = self._decompose(new_lin)
                ok = sc.accepted(cost[t], new["cost"]) & ~new_lin.bad
                dof = self.n_eq - st["rank"][a[t]]
                done = ~ok & ~new_lin.bad & (sc.stalled(cost[t], new["cost"], o.ftol, self.floor)
                                             | sc.at_top(st["pred"][a[t]], cost[t], dof))
                status[a[t[done]]], active[a[t[done]]] = Status.DEVIATIONS_STALLED, False
                # Accepted undamped steps: convergence is decided on them.
                rows = a[t[ok]]
                d_s = d_new[ok][:, free] / st["scale"][rows]
                z = delta[ok] / st["scale"][rows]
                small = sc.small_step(np.sqrt((z * z).sum(axis=1)), np.sqrt((d_s * d_s).sum(axis=1)), o.xtol)
                stall = sc.stalled(cost[t[ok]], new["cost"][ok], o.ftol, self.floor)
                self._take(d, st, lin, rows, d_new[ok], new, new_lin, ok, iters)
                status[rows[small]] = Status.SMALL_STEP
                status[rows[stall & ~small]] = Status.DEVIATIONS_STALLED
                active[rows[small | stall]] = False
                failed = a[t[~ok & ~done]]
                sub = damping.take(failed)
                sf, hf, kf, _ = self._rotated(lin, st, failed)
                sub.engage(sf, hf, kf)
                damping.put(failed, sub)
                # Until a trial is evaluated inside the domain, every failure was the domain's.
                domain_only = np.zeros(len(lin.bad), bool)
                domain_only[damp] = True
                domain_only[failed] = new_lin.bad[~ok & ~done]
                damp = np.concatenate([damp, failed])
            else:
                domain_only = np.zeros(len(lin.bad), bool)
                domain_only[damp] = True
            if damp.size:
                self._damped(evaluate, d, st, lin, c, np.sort(damp), status, active, iters, damping,
                             domain_only)
        return d, st

    def _take(self, d, st, lin, rows, d_rows, new, new_lin, sel, iters):
        """Accept the trial points ``d_rows`` of data sets ``rows`` (``sel``: their places in ``new``)."""
        d[rows] = d_rows
        for key, value in new.items():
            st[key][rows] = value[sel]
        lin.G[rows], lin.g[rows] = new_lin.G[sel], new_lin.g[sel]
        iters[rows] += 1

    def _damped(self, evaluate, d, st, lin, c, rows, status, active, iters, damping, domain_only):
        """Damped trials for data sets ``rows`` until each takes a step or stops (step_control)."""
        o, free = self.o, self.free
        s, h, keep, Q = self._rotated(lin, st, rows)
        d_norm = np.linalg.norm(d[rows][:, free] / st["scale"][rows], axis=1)
        sub = damping.take(rows)
        left = np.ones(rows.size, bool)
        for _ in range(sc.MAX_TRIALS):
            i = np.flatnonzero(left)
            if not i.size:
                break
            part = sub.take(i)
            u = part.step(s[i], h[i], keep[i])
            pred, norm = sc.predicted_decrease(s[i], h[i], u), sc.step_norm(u)
            delta = st["scale"][rows[i]] * np.einsum("pij,pj->pi", Q[i], u)
            trial = d[rows[i]].copy()
            trial[:, free] += delta
            new_lin = evaluate(rows[i], trial, None if c is None else c[rows[i]])
            new = self._decompose(new_lin)
            cost = st["cost"][rows[i]]
            ok = sc.accepted(cost, new["cost"]) & ~new_lin.bad
            with np.errstate(divide="ignore", invalid="ignore"):
                rho = np.where(new_lin.bad, -np.inf, (cost - new["cost"]) / pred)
            domain_only[rows[i]] &= new_lin.bad
            part.update(ok, rho, norm)
            sub.put(i, part)
            self._take(d, st, lin, rows[i[ok]], trial[ok], new, new_lin, ok, iters)
            left[i[ok]] = False
            stuck = ~ok & (sc.small_step(norm, d_norm[i], o.xtol) | ~(pred > 0))
            limit = ~ok & ~stuck & part.at_limit(s[i], h[i], keep[i])
            for which, code in ((stuck, Status.NO_DESCENT), (limit, Status.DAMPING_LIMIT)):
                r = rows[i[which]]
                status[r] = np.where(domain_only[r], FAILED, int(code))
                active[r] = False
                left[i[which]] = False
        r = rows[left]
        status[r], active[r] = np.where(domain_only[r], FAILED, int(Status.DAMPING_LIMIT)), False
        damping.put(rows, sub)

    def solve(self, dV, dS=None) -> BatchSolution:
        """Calibrate the data sets of output noise ``dV (P, n, q)`` (and input noise ``dS (P, n, r)``)."""
        P = len(dV)
        evaluate, start, white = batch_evaluator(self.problem, self.V, self.d0, self.free, self.pf,
                                                 self.population, self.o.loss, np.asarray(dV, float), dS)
        d = np.repeat(self.d0[None, :], P, axis=0)
        status = np.full(P, int(Status.MAX_ITERATIONS))
        iters = np.zeros(P, int)
        damping = Damping.start(self.o.step_control, P)
        d, st = self._iterate(evaluate, d, start(None), None, status, iters, damping)
        if self.o.loss != "linear":
            d, st = self._robust(evaluate, white, d, st, status, iters, damping)
        return self._finish(d, st, status, iters)

    def _robust(self, evaluate, white, d, st, status, iters, damping):
        """The robust loss's passes per data set, each with its own scale (as the single solver)."""
        auto, name = self.o.loss_scale == "auto", self.o.loss
        c_prev = np.full(len(d), np.nan)
        todo = status != FAILED
        for _ in range(ROBUST_PASSES):
            rows = np.flatnonzero(todo)
            if not rows.size:
                break
            if auto:
                F = white(rows, d[rows])
                n_res = F.shape[1]
                dof = np.maximum(n_res - st["rank"][rows], 1)
                c = auto_loss_scale(name, MAD_TO_SIGMA * np.median(np.abs(F), axis=1), n_res, dof)
            else:
                c = np.full(rows.size, float(self.o.loss_scale))
            go = c > 0                  # an exact fit: nothing to reweight
            rows, c = rows[go], c[go]
            cs = np.full(len(d), np.nan)
            cs[rows] = c
            status[rows] = int(Status.MAX_ITERATIONS)
            sub_st = {k: v[rows].copy() for k, v in st.items()}
            sub_status, sub_iters = status[rows].copy(), iters[rows].copy()
            sub_damping = damping.take(rows)
            local = np.arange(rows.size)

            def ev(r, D, cc, rows=rows):
                return evaluate(rows[r], D, cc)

            dd, sub_st = self._iterate(ev, d[rows].copy(), ev(local, d[rows], c), c, sub_status, sub_iters,
                                       sub_damping)
            d[rows], status[rows], iters[rows] = dd, sub_status, sub_iters
            damping.put(rows, sub_damping)
            for k in st:
                st[k][rows] = sub_st[k]
            settled = scale_settled(c, c_prev[rows])
            todo = np.zeros(len(d), bool)
            if auto:
                todo[rows[~settled & (sub_status != FAILED)]] = True
            c_prev[rows] = c
        return d, st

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
