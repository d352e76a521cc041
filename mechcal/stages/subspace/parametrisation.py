"""The weak subspace of the Newton steps (docs/subspace.md), for a whole population at once.

In each of ``m_it`` Newton iterations from the design values, the components
``y_i`` of the step along the ``k`` lowest singular values become free: they
are offsets ``t`` from the least-squares (standard) values, the other
components are computed as usual, and every later iteration is linearised at
the ``d`` that the earlier modified steps reached.  :meth:`WeakSubspace.designs`
maps a population of offsets ``T (P, n_var)`` to designs ``D (P, p)`` with one
batched linearisation per iteration (no loop over individuals or poses).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...core.common import column_scale
from ...core.data import report_factors
from ...core.problem import CalibrationProblem
from ...core.solver import Iterate, decompose
from ...errors import UserError

FREED = ("all", "last")
#: Objective value given to a design that puts some pose outside the model's domain.
INFEASIBLE = 1e30
#: The largest whitened ``[J | f]`` of a block of the population linearised at once (bytes).
BLOCK_BYTES = 2**19


@dataclass(frozen=True)
class SubspaceSpec:
    """Settings of the weak-subspace parametrisation.

    Attributes
    ----------
    iterations : int
        ``m_it``: Newton iterations from the design values (>= 1).
    free_directions : int
        ``k``: lowest singular directions freed per iteration (1 .. free parameters).
    freed : {'all', 'last'}
        Free the directions of every iteration (the paper) or of the last only.
    bound_factor : float
        ``c``: a variable is bounded by ``± c σ / √s_k`` (σ the residual standard
        deviation, ``s_k`` the singular value of the scaled ``JᵀJ``).
    bounds : float, optional
        A fixed bound ``± bounds`` (in the scaled step coordinates) for every variable instead.
    """

    iterations: int = 3
    free_directions: int = 2
    freed: str = "all"
    bound_factor: float = 3.0
    bounds: float | None = None

    def check(self, n_free: int) -> None:
        """What needs the problem: ``free_directions`` at most the free parameters.

        The ranges of every field are checked where users give them
        (:class:`mechcal.stages.subspace.settings.SubspaceSettings`).
        """
        if self.free_directions > n_free:
            raise UserError(f"{self.free_directions} is more than the {n_free} free parameters",
                            key="free_directions")


class WeakSubspace:
    """Offsets of the weak step components -> calibrated designs, for a population.

    Parameters
    ----------
    problem : CalibrationProblem
    d0 : ndarray (p,)
        Design (start) values.
    spec : SubspaceSpec
    rcond, scaling
        As for the Gauss-Newton solver.

    Attributes
    ----------
    reference : list of Iterate
        The plain Gauss-Newton iterates ``d_0 .. d_{m_it}`` (all offsets zero).
    freed_iterations : tuple of int
    labels : tuple of str
        One per variable: ``"i<iteration>_c<component>"`` (1-based iteration,
        0-based component in descending singular value).
    lower, upper : ndarray (n_var,)
        Bounds of the variables (scaled step coordinates).
    sigma : float
        Residual standard deviation used for the bounds (whitened units).
    """

    def __init__(self, problem: CalibrationProblem, d0, spec: SubspaceSpec, *, rcond=1e-10,
                 scaling="columns"):
        self.problem, self.spec, self.rcond, self.scaling = problem, spec, rcond, scaling
        pf = int(problem.free.sum())
        spec.check(pf)
        self.d0 = np.asarray(d0, dtype=float)
        self._n_free, self._all_free = pf, bool(problem.free.all())
        self._w = None
        self.reference = self._reference_iterates()
        last = self.reference[-1]
        rank = last.svd.rank
        self.sigma = float(np.sqrt(last.lin.rss / max(problem.n_equations - rank, 1)))
        m_it, k = spec.iterations, spec.free_directions
        self.freed_iterations = tuple(range(m_it)) if spec.freed == "all" else (m_it - 1,)
        labels, lower, upper = [], [], []
        for i in self.freed_iterations:
            svd = self.reference[i].svd
            if svd.rank < k:
                raise UserError(f"subspace.free_directions: iteration {i + 1} has rank {svd.rank}, "
                                f"fewer than {k} directions to free")
            for c in range(svd.rank - k, svd.rank):
                labels.append(f"i{i + 1}_c{c}")
                b = spec.bounds if spec.bounds is not None else spec.bound_factor * self.sigma / svd.sigma[c]
                lower.append(-b)
                upper.append(b)
        self.labels = tuple(labels)
        self.lower, self.upper = np.array(lower), np.array(upper)

    @property
    def n_var(self) -> int:
        return len(self.labels)

    def _reference_iterates(self):
        d = self.d0.copy()
        lin = self.problem.linearize(d)
        svd = decompose(lin, self.rcond, self.scaling)
        out = [Iterate(d, lin, svd)]
        for _ in range(self.spec.iterations):
            d = d.copy()
            d[self.problem.free] += svd.step()
            lin = self.problem.linearize(d)
            svd = decompose(lin, self.rcond, self.scaling)
            out.append(Iterate(d, lin, svd))
        return out

    # ------------------------------------------------------------------ population
    def designs(self, T):
        """Designs ``D (P, p)`` reached with offsets ``T (P, n_var)``, and a mask of
        designs that left the model's domain on the way (``(P,)``)."""
        T = np.atleast_2d(np.asarray(T, dtype=float))
        if T.shape[1] != self.n_var:
            raise ValueError(f"T: expected shape (P, {self.n_var}), got {T.shape}")
        P = len(T)
        free = self.problem.free
        k = self.spec.free_directions
        D = np.repeat(self.d0[None, :], P, axis=0)
        outside = np.zeros(P, bool)
        col = 0
        for i in range(self.spec.iterations):
            ref = self.reference[i].svd
            if i == 0:       # every individual starts at d0: one shared linearisation
                scale = np.broadcast_to(ref.scale, (P, len(ref.scale)))
                V = np.broadcast_to(ref.V, (P,) + ref.V.shape)
                Y = np.repeat(ref.rhs[None, :], P, axis=0)
            else:
                # Up to the first freed iteration every individual is at the same design
                # (``freed: last``): one linearisation serves all, the row a batch gives.
                shared = i <= self.freed_iterations[0]
                scale, V, Y, bad = self._batched_svd(D[:1] if shared else D, ref)
                if shared:
                    scale, V, Y, bad = (_repeat(a, P) for a in (scale, V, Y, bad))
                outside |= bad
            if i in self.freed_iterations:
                Y[:, ref.rank - k:ref.rank] += T[:, col:col + k]
                col += k
            D[:, free] += scale * np.einsum("pij,pj->pi", V, Y)
        return D, outside

    def _weights(self, m):
        """Whitening factors ``(m,)`` of the outputs (ones for unit weights), as
        :meth:`CalibrationProblem.whiten_batch` applies them (its checks included)."""
        if self._w is None:
            w = self.problem.whiten_batch(np.ones((1, 1, m)), None, None)[0]
            self._w = np.ascontiguousarray(np.broadcast_to(w, (1, 1, m))[0, 0])
        return self._w

    def _batched_svd(self, D, ref):
        """Least-squares components of the step at every design of the population.

        In blocks of designs whose whitened ``[J | f]`` fit in :data:`BLOCK_BYTES` (or of one design):
        each design's numbers are its own whatever the block, and the work
        arrays stay cache-sized however many poses and designs there are
        (a population's arrays at once reach hundreds of MB on large data, and
        megabytes freed on every call are handed back to the system and faulted
        in again on the next).
        """
        data = self.problem.data
        per_design = 8 * data.S.shape[0] * len(self.problem.mechanism.constraint_names) * (self._n_free + 1)
        fit = max(1, BLOCK_BYTES // per_design)
        blocks = -(-len(D) // fit)              # as few as fit, of even sizes (none larger than fit)
        if blocks <= 1:
            return self._block_svd(D, ref)
        parts = [self._block_svd(part, ref) for part in np.array_split(D, blocks)]
        return tuple(np.concatenate(a) for a in zip(*parts))

    def _block_svd(self, D, ref):
        prob = self.problem
        mech, data = prob.mechanism, prob.data
        f, J, outside = mech.f_and_df_dd_batch(D, data.S, data.V)
        P, n, m = f.shape
        w = self._weights(m)
        pf = self._n_free
        # The whitened [J_free | f] written in place: the products whiten_batch forms, no copies.
        A4 = np.empty((P, n, m, pf + 1))
        np.multiply(J if self._all_free else J[..., prob.free], w[:, None], out=A4[..., :pf])
        np.multiply(f, w, out=A4[..., pf])
        A = A4.reshape(P, n * m, pf + 1)
        bad = outside | ~np.isfinite(A).all(axis=(1, 2))
        if bad.any():
            A[bad] = np.nan_to_num(A[bad], nan=0.0, posinf=0.0, neginf=0.0)
        R = np.linalg.qr(A, mode="r")
        Rj, qtf = R[:, :pf, :pf], R[:, :pf, pf]
        scale = column_scale(Rj, self.scaling)
        W, sig, Vt = np.linalg.svd(Rj * scale[:, None, :])
        V = Vt.transpose(0, 2, 1)
        # Singular vectors have arbitrary signs: align them with the plain iterate's, so
        # that an offset means the same direction for every individual.
        sign = np.sign(np.einsum("pij,ij->pj", V, ref.V))
        sign[sign == 0] = 1.0
        V = V * sign[:, None, :]
        W = W * sign[:, None, :]
        rank = ref.rank
        Y = np.zeros((P, pf))
        with np.errstate(divide="ignore", invalid="ignore"):
            Y[:, :rank] = -np.einsum("pij,pi->pj", W[:, :, :rank], qtf) / sig[:, :rank]
        Y[~np.isfinite(Y)] = 0.0
        return scale, V, Y, bad

    def errors(self, D, data=None):
        """Residuals ``(P, n, m)`` of designs ``D`` on ``data`` (default: the calibration
        data), measured minus computed, in the data's units, and a mask ``(P,)`` of
        infeasible designs (some pose outside the domain; their errors are set to 0)."""
        data = self.problem.data if data is None else data
        mech = self.problem.mechanism
        E, bad = mech.f_batch(D, data.S, data.V)
        E = E * report_factors(mech.constraint_kinds, mech, data.length_unit, data.angle_unit)
        bad = bad | ~np.isfinite(E).all(axis=(1, 2))
        E[bad] = 0.0
        return E, bad


def _repeat(a, n):
    """``a (1, ...)`` repeated ``n`` times along axis 0, in ``a``'s memory layout (a transposed
    product stays one: the sums over it run in the order the batch's would)."""
    out = np.empty_like(a, shape=(n,) + a.shape[1:])
    out[...] = a
    return out
