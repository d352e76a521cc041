"""A calibration problem: mechanism + data + free parameters + weights + loss.

The problem linearises ``F(d, S, V)`` over all poses, chunk by chunk, and keeps
only the triangular factor of the (whitened) Jacobian: ``[J | F] = Q R``
(:class:`~mechcal.core.linearization.Linearization`).

A problem never changes once built: another free set or loss is another
problem (:meth:`CalibrationProblem.with_free`, :meth:`~CalibrationProblem.with_loss`,
sharing the data and weights), and what changes during one solve (the
estimates of unmeasured outputs, the last residuals) lives in a
:class:`SolveState` that the solve owns and passes in.
"""

from __future__ import annotations

import copy

import numpy as np

from ..errors import DomainError, UserError, describe_rows
from .common import lapack, upper_mask
from .data import Measurements, blank_lost, missing_outputs, report_factors
from .linearization import Linearization, restrict
from .parameters import sigma_in_mechanism_units, sigma_vectors
from .pose_estimates import PoseEstimates
from .priors import stack_prior_rows
from .robust import Loss
from .solve_state import SolveState

__all__ = ["CalibrationProblem", "SolveState", "Linearization", "restrict", "make_problem"]


class CalibrationProblem(PoseEstimates):
    """Everything the solver needs, checked once.

    Parameters
    ----------
    mechanism : Mechanism
    data : Measurements
    free : array of bool, shape (p,)
        Parameters to calibrate; the others stay at their start values.
    sigma : dict of str to float, optional
        Measurement standard deviation per channel (input or output name), in
        the mechanism's units.  Outputs default to 1, inputs to 0.  Without
        ``sigma`` every constraint has unit weight.
    chunk_size : int
        Poses per chunk when linearising.
    loss : Loss, optional
        The loss (default least squares).
    prior : ndarray (p,), optional
        Standard deviations of Gaussian priors on the corrections from the
        design (NaN: none; :mod:`mechcal.core.priors`): each free parameter's
        prior is one more equation ``(d_j - d_design_j) / σ_j``.

    Methods that evaluate the problem take the solve's ``state``; without
    one they work on a fresh state of their own (and estimate unmeasured
    outputs from the mechanism's start values).
    """

    def __init__(self, mechanism, data: Measurements, free, sigma=None, chunk_size=50_000,
                 loss: Loss | None = None, prior=None):
        self.loss = Loss() if loss is None else loss
        self.mechanism = mechanism
        self.data = data
        #: Standard deviations ``(p,)`` of Gaussian priors on the corrections (NaN: none), or None.
        self.prior = None if prior is None else np.asarray(prior, float).copy()
        self._set_free(free)       # also: no QR work array yet (it is reused by every linearisation)
        self.chunk_size = int(chunk_size)
        self._setup_blocks()
        self._report = report_factors(mechanism.constraint_kinds, mechanism,
                                      data.length_unit, data.angle_unit)
        self._m = len(mechanism.constraint_names)
        self._setup_weights(sigma)

    def _setup_blocks(self):
        """Per block of poses the columns of its unmeasured outputs; equations left per pose."""
        mech, m = self.mechanism, self.mechanism.shape["m"]
        self.blocks = self.data.parts
        self._unknown = []
        self.data_equations = 0
        for b in self.blocks:
            unknown = [mech.output_names.index(n) for n in b.unmeasured]
            if b.stop > b.start and len(unknown) >= m:
                raise UserError(f"{len(unknown)} unmeasured output(s) and {m} constraint(s) per pose: "
                                f"these poses say nothing about the parameters (self-calibration "
                                f"needs redundant sensors: more constraints than unmeasured outputs)",
                                b.source)
            self._unknown.append(np.array(unknown, dtype=int))
            self.data_equations += (m - len(unknown)) * (b.stop - b.start)
        self.self_calibration = any(len(u) for u in self._unknown)
        # Lost markers (NaN outputs a pose's block measures): zero residual, zero Jacobian, not counted.
        self._missing = missing_outputs(mech, self.data)
        self.n_missing = 0 if self._missing is None else int(self._missing.sum())
        self.data_equations -= self.n_missing

    @property
    def n_equations(self) -> int:
        """The data's equations (``m`` per pose, less the unmeasured outputs) and the priors'."""
        return self.data_equations + len(self._prior_local)

    def _set_free(self, free) -> None:
        self.free = np.asarray(free, dtype=bool).copy()
        self.free.setflags(write=False)
        self._all_free = bool(self.free.all())
        self._n_free = int(self.free.sum())
        self._free_idx = None if self._all_free else np.flatnonzero(self.free)
        self._work = None
        has = np.zeros(self.free.size, bool) if self.prior is None else np.isfinite(self.prior)
        #: Free parameters with a prior: their places among the free ones and in ``d``.
        self._prior_local = np.flatnonzero(has[self.free])
        self._prior_index = np.flatnonzero(self.free)[self._prior_local]

    def with_free(self, free) -> "CalibrationProblem":
        """The same problem (data, weights, loss) with other parameters free."""
        other = copy.copy(self)
        other._set_free(free)
        return other

    def with_loss(self, loss: Loss) -> "CalibrationProblem":
        """The same problem with another loss (its own work array)."""
        other = copy.copy(self)
        other.loss = loss
        other._work = None
        return other

    def new_state(self) -> SolveState:
        """A fresh per-solve state (outputs as measured; unmeasured ones not yet estimated)."""
        return SolveState(self)

    def _setup_weights(self, sigma):
        mech = self.mechanism
        self.sigma = None if sigma is None else dict(sigma)
        self._diag_weight = None
        self._sigma_v = self._sigma_s = None
        if sigma is None:
            return
        for b in self.blocks:
            sv, ss = sigma_vectors(mech, sigma, b.unmeasured)
        self._sigma_vectors = (sv, ss)
        if mech.explicit and not ss.any() and not self.self_calibration:
            self._diag_weight = 1.0 / sv             # f = v - g(d, s): cov(f) = diag(sigma_v^2)
        else:
            self._sigma_v, self._sigma_s = sv, ss

    @property
    def rss_floor(self) -> float:
        """Residual sum of squares that rounding alone produces: an exact fit cannot go lower.

        Each residual is a difference of values of size up to ``max(|S|, |V|)``
        and carries a rounding error of some ulps of that size; weights scale it.
        """
        if getattr(self, "_rss_floor", None) is None:
            size = max(1.0, float(np.nanmax(np.abs(self.data.V), initial=0.0)),
                       float(np.abs(self.data.S).max(initial=0.0)))
            w = 1.0 if self._diag_weight is None else float(np.max(self._diag_weight))
            if self._sigma_v is not None:
                pos = np.concatenate([self._sigma_v, self._sigma_s])
                pos = pos[pos > 0]
                w = 1.0 / float(pos.min()) if pos.size else 1.0
            self._rss_floor = self.n_equations * (64 * np.finfo(float).eps * size * w) ** 2
        return self._rss_floor

    # ------------------------------------------------------------------ evaluation
    def _chunks(self):
        """``(slice, unknown output columns)`` of at most ``chunk_size`` poses, within blocks."""
        for b, unknown in zip(self.blocks, self._unknown):
            for start in range(b.start, b.stop, self.chunk_size):
                yield slice(start, min(start + self.chunk_size, b.stop)), unknown

    def _sigma(self):
        return (None, None) if self.sigma is None else self._sigma_vectors

    def _whitened(self, d, sl, unknown, state):
        mech = self.mechanism
        if len(unknown):
            return self.whitened_poses(d, sl, unknown, state)
        S, V, miss = self.data.S[sl], self.data.V[sl], self._lost(sl)
        V = V if miss is None else np.where(miss, 0.0, V)     # (a lost marker's rows are blanked)
        if self._sigma_v is None:
            # Shapes were checked when the mechanism was built: call the implementation.
            f, Jd, outside = mech.evaluate_f_dd(d, S, V)
            if (outside is not None and np.any(outside)) or not np.isfinite(f).all():
                mech.raise_domain(mech.poses_outside(f, outside))
            state.keep_jacobian(d, sl, self.data.n, miss, Jd)      # the accuracy's, at the solution
            f, Jd = blank_lost(miss, f, Jd)
            if self._diag_weight is not None:
                w = self._diag_weight
                return f, f * w, Jd * w[None, :, None]
            return f, f, Jd
        # Implicit constraints: cov(f_j) = Jv Σv Jvᵀ + Js Σs Jsᵀ, whitened per pose.
        f, Jd, Js, Jv = mech.evaluate(d, S, V)
        mech.raise_domain(mech.poses_outside(f, mech.outside_domain(d, S, V)))
        state.keep_jacobian(d, sl, self.data.n, miss, Jd, Jv)
        f, Jd, Js, Jv = blank_lost(miss, f, Jd, Js, Jv)
        cov = ((Jv * self._sigma_v**2) @ Jv.transpose(0, 2, 1)
               + (Js * self._sigma_s**2) @ Js.transpose(0, 2, 1))
        if miss is not None:       # a lost row: unit variance, uncorrelated (its f and J are zero)
            pose, row = np.nonzero(miss)
            cov[pose, row, :], cov[pose, :, row], cov[pose, row, row] = 0.0, 0.0, 1.0
        try:
            L = np.linalg.cholesky(cov)
        except np.linalg.LinAlgError:
            raise UserError("sigma: the constraint covariance is singular for some poses; "
                            "give standard deviations for more channels") from None
        fw = np.linalg.solve(L, f[..., None])[..., 0]
        Jw = np.linalg.solve(L, Jd)
        return f, fw, Jw

    def _lost(self, sl):
        """The lost rows ``(n, m)`` of the poses ``sl`` (None: every output measured)."""
        miss = None if self._missing is None else self._missing[sl]
        return miss if miss is not None and miss.any() else None

    def whiten_batch(self, f, J, D):
        """Whiten ``f (P, n, m)`` and ``df/dd (P, n, m, p)`` of a population as :meth:`linearize` does."""
        if self.self_calibration:
            raise UserError("a population of designs is whitened only with every output measured "
                            "(these data have unmeasured outputs: self-calibration)")
        if self._sigma_v is not None:
            raise UserError("a population of designs is whitened only with unit weights or per-output "
                            "sigma of an explicit mechanism, not input sigma or implicit constraints")
        if self._diag_weight is None:
            return f, J
        w = self._diag_weight
        return f * w, (None if J is None else J * w[:, None])

    def _in_chunk(self, fn, d, sl):
        """Call ``fn(d, sl)``; a DomainError is re-raised naming poses by their labels."""
        try:
            return fn(d, sl)
        except DomainError as exc:
            rows = np.asarray(exc.poses, dtype=int) + sl.start
            labels = self.data.pose[rows]
            raise DomainError(f"{len(rows)} pose(s) leave the domain of {self.mechanism.name} "
                              f"during the calibration (unreachable or on another assembly "
                              f"branch): poses {describe_rows(labels)}", rows) from None

    def _raise_nonfinite(self, fw, Jw, sl):
        bad = ~(np.isfinite(fw).all(axis=1) & np.isfinite(Jw).all(axis=(1, 2)))
        rows = np.flatnonzero(bad) + sl.start
        raise DomainError(f"{self.mechanism.name} gives non-finite constraint values or "
                          f"derivatives at {len(rows)} pose(s): poses "
                          f"{describe_rows(self.data.pose[rows])}", rows)

    def whitened_rows(self, d, state: SolveState | None = None):
        """``(slice, raw f, whitened f, whitened df/dd)`` chunk by chunk: the rows of :meth:`linearize`.

        A chunk of poses with unmeasured outputs has ``m - u`` (projected) rows
        per pose; non-finite values raise naming the poses.
        """
        state = self.new_state() if state is None else state
        for sl, unknown in self._chunks():
            f, fw, Jw = self._in_chunk(lambda d, sl, u=unknown: self._whitened(d, sl, u, state), d, sl)
            # (fw is f where _whitened checked f already: unweighted explicit constraints)
            if not ((fw is f or np.isfinite(fw).all()) and np.isfinite(Jw).all()):
                self._raise_nonfinite(fw, Jw, sl)
            yield sl, f, fw, Jw

    def residuals(self, d, state: SolveState | None = None) -> np.ndarray:
        """Raw constraint values ``(n, m)`` at ``d``, in the data's units (measured - computed)."""
        state = self.new_state() if state is None else state
        key, cached = state.residuals or (None, None)
        if key == np.asarray(d, dtype=float).tobytes():
            return cached.copy()       # from the last linearisation at this very d
        out = np.empty((self.data.n, self.mechanism.shape["m"]))
        for sl, unknown in self._chunks():
            def f(d, sl, unknown=unknown):
                if len(unknown):
                    return self.mechanism.f(d, self.data.S[sl], self.estimate_outputs(d, sl, unknown, state))
                miss = self._lost(sl)
                V = self.data.V[sl] if miss is None else np.where(miss, 0.0, self.data.V[sl])
                return blank_lost(miss, self.mechanism.f(d, self.data.S[sl], V))[0]
            out[sl] = self._in_chunk(f, d, sl)
        return out * self._report

    def cost(self, d, state: SolveState | None = None) -> float:
        """The objective at ``d`` (as :meth:`linearize` has it), from the constraints alone where the
        whitening allows (explicit, per-output sigma, least squares), else by a linearisation."""
        if self.self_calibration or self._sigma_v is not None or not self.loss.linear:
            return self.linearize(d, state).cost
        f = self.residuals(d, state) / self._report
        if self._diag_weight is not None:
            f = f * self._diag_weight
        r = self.prior_residuals(d) if self._prior_local.size else np.zeros(0)
        return float(np.einsum("ij,ij->", f, f)) + float(r @ r)

    def linearize(self, d, state: SolveState | None = None) -> Linearization:
        """Linearise at ``d``: accumulate the triangular factor chunk by chunk.

        One Fortran-ordered work array is reused for every chunk: its first
        ``pf + 1`` rows hold ``R`` so far, the rest the chunk's ``[J | F]``, and
        LAPACK ``geqrf`` factors it in place (no ``vstack``, no copy to Fortran
        order, no fresh multi-MB allocation per chunk).
        """
        dgeqrf = lapack().dgeqrf
        pf, m = self._n_free, self._m
        k = pf + 1
        if self._work is None:
            self._work = np.zeros((k + min(self.chunk_size, self.data.n) * m, k), order="F")
        work = self._work
        work[:k] = 0.0
        free_idx, sq, mx, cost = self._free_idx, 0.0, 0.0, 0.0
        raw_all = np.empty((self.data.n, m))
        white_all = np.empty((self.data.n, m))     # a pose's m - u reduced residuals, then NaN
        weights = np.ones(self.data.n)
        state = self.new_state() if state is None else state
        for sl, f, fw, Jw in self.whitened_rows(d, state):
            white_all[sl, :fw.shape[1]] = fw
            white_all[sl, fw.shape[1]:] = np.nan
            if self._missing is not None:          # a lost marker's rows: no residual (NaN, as unused rows)
                white_all[sl][self._missing[sl]] = np.nan
            if not self.loss.linear:       # IRLS: each pose's rows scaled by the root of its weight
                # (least squares' cost is the rss of R, below)
                pose_cost, w = self.loss.pose_terms(fw)
                cost += float(pose_cost.sum())
                weights[sl] = w
                root = np.sqrt(w)
                fw, Jw = fw * root[:, None], Jw * root[:, None, None]
            nr = fw.size
            J2 = Jw.reshape(nr, -1)
            work[k:k + nr, :pf] = J2 if free_idx is None else J2[:, free_idx]
            work[k:k + nr, pf] = fw.ravel()
            # The last, shorter chunk is a strided view: f2py copies it (once).
            a = work if k + nr == work.shape[0] else work[:k + nr]
            qr, _, _, info = dgeqrf(a, overwrite_a=True)
            if info != 0:  # pragma: no cover - LAPACK reports only argument errors here
                raise RuntimeError(f"geqrf failed with info={info}")
            work[:k] = qr[:k] * upper_mask(k, k)   # leading zero rows change nothing
            raw = raw_all[sl] = f * self._report
            flat = raw.ravel()
            # einsum, not flat @ flat: a BLAS ddot wakes OpenBLAS's thread pool, whose
            # spinning threads then slow the next chunk's elementwise numpy code.
            sq += float(np.einsum("i,i->", flat, flat))
            mx = max(mx, float(np.abs(flat).max()))
        R = work[:k].copy()
        if self._prior_local.size:
            R, cost = self._with_priors(R, d, pf, cost)
        state.estimated = True
        rss = float(R[:, pf] @ R[:, pf])
        key = np.asarray(d, dtype=float).tobytes()
        state.residuals = (key, raw_all)
        state.white = (key, white_all, weights)
        return Linearization(R[:pf, :pf], R[:pf, pf].copy(), rss,
                             float(np.sqrt(sq / max(raw_all.size - self.n_missing, 1))) if raw_all.size
                             else 0.0, mx,
                             rss if self.loss.linear else cost)

    def sensitivity_normal(self, R) -> np.ndarray | None:
        """``Σ_j G_jᵀ G_j / n`` of the outputs' sensitivities to the free parameters from the triangular
        factor ``R`` of the whitened Jacobian, where it is that (explicit, every output a length of one
        weight, unit or stated, every output measured, no prior, least squares); else None."""
        mech = self.mechanism
        w = np.ones(1) if self._diag_weight is None else self._diag_weight      # (None: unit weights)
        if (not mech.explicit or self._sigma_v is not None or self.self_calibration
                or self._prior_local.size or not self.loss.linear
                or any(k != "length" for k in mech.output_kinds) or not np.all(w == w[0])
                or np.isnan(self.data.V).any()):
            return None
        return (R.T @ R) / (w[0] * w[0] * self.data.n)

    def prior_residuals(self, d) -> np.ndarray:
        """The priors' whitened residuals ``(d_j - d_design_j) / σ_j`` of the free parameters with one."""
        j = self._prior_index
        return (np.asarray(d, float)[j] - self.mechanism.nominal[j]) / self.prior[j]

    def _with_priors(self, R, d, pf, cost):
        """``R`` of ``[J | F]`` with the priors' rows below it, and the cost with their squares."""
        r = self.prior_residuals(d)
        weights = 1.0 / self.prior[self._prior_index]
        return stack_prior_rows(R, self._prior_local, weights, r), cost + float(r @ r)

    def whitened(self, d, state: SolveState | None = None):
        """``(residuals, pose weights)`` at ``d``: whitened ``(n, m)`` (before the loss) and ``(n,)``."""
        state = self.new_state() if state is None else state
        key, white, w = state.white or (None, None, None)
        if key != np.asarray(d, dtype=float).tobytes():
            self.linearize(np.asarray(d, dtype=float), state)
            _, white, w = state.white
        return white.copy(), w.copy()


def make_problem(mechanism, data, mask, sigma, chunk_size=50_000, count=True, prior=None):
    """The checked problem: weights usable for every block, more equations than free parameters.

    ``sigma`` in the data's units; ``count``: check the equations against ``mask``;
    ``prior``: the priors' standard deviations ``(p,)`` (:mod:`mechcal.core.priors`).
    """
    sigma_mech = sigma_in_mechanism_units(mechanism, sigma, data)
    try:
        problem = CalibrationProblem(mechanism, data, mask, sigma_mech, chunk_size, prior=prior)
    except UserError as exc:
        raise exc.located(data.source) from None
    pf = int(np.sum(mask))
    if count and problem.n_equations <= pf:
        unknowns = " (after the unmeasured outputs)" if problem.self_calibration else ""
        raise UserError(f"{data.n} poses give {problem.n_equations} equations{unknowns}, but {pf} "
                        f"parameters are free: need more than {pf} equations", data.source)
    return problem
