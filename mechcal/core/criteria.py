"""The selection criteria of :mod:`mechcal.core.selection`, for every candidate at once.

For the information ``M`` of a set and per-candidate blocks ``J_j`` (whitened,
column-scaled, reduced to the combinations the candidates determine), an
objective gives the criterion of ``M + J_jᵀJ_j`` for every candidate ``j``
(the greedy step) and of ``M - J_iᵀJ_i + J_jᵀJ_j`` (a swap of the exchange),
larger being better:

* ``d_optimal``: ``log det``; the matrix determinant lemma
  ``log det(M + J_jᵀJ_j) = log det M + log det(I + W_j)``,
  ``W_j = J_j M⁻¹ J_jᵀ``, with ``M⁻¹`` and every ``W_j`` updated by Woodbury
  when a pose is added or removed (:class:`DOptimal`);
* ``task``: ``-trace(A M⁻¹)``; Woodbury gives ``trace(A (M + J_jᵀJ_j)⁻¹)``
  for all candidates from one Cholesky factor of ``M``;
* ``o3``, ``o4``, ``condition``: from ``λ_min``, ``λ_max``; every candidate is
  first bounded by Rayleigh quotients with the extreme eigenvectors of ``M``,
  and the eigenvalues of ``M + M_j`` are computed (batched) in order of the
  bound only while it can still beat the best found: the same choice as
  computing them all.

Ties go to the candidate of the lowest index.
"""

from __future__ import annotations

import numpy as np

from .common import lapack

__all__ = ["CRITERIA", "Objective", "DOptimal", "objective_for"]

#: The criteria and what each maximises.
CRITERIA = {
    "d_optimal": "log det of the information (O1, D-optimality)",
    "o3": "the smallest singular value (O3)",
    "o4": "the noise amplification index (O4)",
    "condition": "minus the log of the condition number (minimises C)",
    "task": "minus the RMS positioning uncertainty over the task poses",
}
#: Candidates whose eigenvalues are computed at a time, in order of their bound.
_PRUNE_BATCH = 64
#: Bytes of the batched p x p matrices the eigenvalue criteria work on at a time.
_BATCH_BYTES = 1 << 26


def _cholesky(M):
    L, info = lapack().dpotrf(M, lower=1)
    if info != 0:
        raise np.linalg.LinAlgError("the regularised information is not positive definite")
    return np.tril(L)


def _logdet_small(W):
    """``log det(I + W)`` for a batch ``(n, m, m)`` of positive semi-definite ``W``."""
    m = W.shape[1]
    if m == 1:
        return np.log1p(W[:, 0, 0])
    if m == 2:        # the common planar case, without a batched LAPACK call
        det = (1 + W[:, 0, 0]) * (1 + W[:, 1, 1]) - W[:, 0, 1] * W[:, 1, 0]
        return np.log(det)
    return np.linalg.slogdet(np.eye(m) + W)[1]


class Objective:
    """The criterion of ``M + J_jᵀJ_j`` for every candidate ``j`` at once (larger is better)."""

    def __init__(self, criterion, blocks, A=None):
        self.criterion = criterion
        self.blocks = blocks                                   # (n_c, m, r)
        n, m, r = blocks.shape
        self.flat = blocks.reshape(n * m, r)
        self.A = A
        if criterion not in ("d_optimal", "task"):
            self.info = np.einsum("nkr,nks->nrs", blocks, blocks)   # M_j (n_c, r, r), once

    def of(self, M) -> float:
        """The objective of one ``M``."""
        if self.criterion == "d_optimal":
            return float(2.0 * np.log(np.diag(_cholesky(M))).sum())
        if self.criterion == "task":
            return float(-np.trace(np.linalg.solve(M, self.A)))
        return float(self._spectral(np.linalg.eigvalsh(M)[None])[0])

    def _spectral(self, lam):
        return self._spectral_of(lam[:, 0], lam[:, -1])

    def _spectral_of(self, low, top):
        low = np.maximum(low, 1e-300)
        if self.criterion == "o3":
            return np.log(low)
        if self.criterion == "o4":
            return np.log(low) - 0.5 * np.log(top)
        return np.log(low) - np.log(top)                        # condition

    def best(self, M, free):
        """``(j, objective)`` of the best candidate ``j`` among ``free`` to add to ``M`` (lowest index
        of equals); ``(-1, -inf)`` if none is free.

        The eigenvalue criteria are bounded first, for every candidate at once, by
        Rayleigh quotients with the extreme eigenvectors ``u_1, u_r`` of ``M``:
        ``λ_min(M + M_j) <= λ_1 + |J_j u_1|²`` and ``λ_max(M + M_j) >= λ_r + |J_j u_r|²``;
        the eigenvalues are then computed in order of the bound, only while the bound
        can still beat the best found (exact: the same choice as evaluating all).
        """
        if not free.any():
            return -1, -np.inf
        if self.criterion in ("d_optimal", "task"):
            gain = np.where(free, self.added(M), -np.inf)
            j = int(np.argmax(gain))
            return j, float(gain[j])
        lam, U = np.linalg.eigh(M)
        low = lam[0] + np.square(_times(self.blocks, U[:, :1].T)).sum(axis=(1, 2))
        top = lam[-1] + np.square(_times(self.blocks, U[:, -1:].T)).sum(axis=(1, 2))
        bound = np.where(free, self._spectral_of(low, top), -np.inf)
        order = np.argsort(-bound, kind="stable")
        best_j, best = -1, -np.inf
        for a in range(0, int(free.sum()), _PRUNE_BATCH):
            idx = order[a:a + _PRUNE_BATCH]
            slack = 1e-12 * max(1.0, abs(best))             # the eigenvalues' rounding
            idx = idx[free[idx] & (bound[idx] >= best - slack)]
            if idx.size == 0:
                break
            values = self._spectral(np.linalg.eigvalsh(M + self.info[idx]))
            top = float(values.max())
            first = int(idx[values == top].min())
            if top > best or (top == best and first < best_j):
                best_j, best = first, top
        return best_j, best

    def best_swap(self, M, i, free):
        """``(j, objective)`` of the best candidate to replace the chosen pose ``i`` of ``M``."""
        return self.best(M - self.blocks[i].T @ self.blocks[i], free)

    def moved(self, M, added=None) -> None:
        """``M`` is now the information of the set (``added``: the pose just added, if that is all)."""

    def added(self, M) -> np.ndarray:
        """The objective of ``M + M_j`` for every candidate ``(n_c,)``."""
        n, m, r = self.blocks.shape
        if self.criterion in ("d_optimal", "task"):
            L = _cholesky(M)
            Linv = lapack().dtrtri(L, lower=1)[0]
            Y = _times(self.blocks, Linv)                       # J_j L⁻ᵀ: W_j = Y_j Y_jᵀ = J_j M⁻¹ J_jᵀ
            W = _grams(Y)
            if self.criterion == "d_optimal":
                return 2.0 * np.log(np.diag(L)).sum() + _logdet_small(W)
            # trace(A (M + JᵀJ)⁻¹) = trace(A M⁻¹) - trace((I + W)⁻¹ J M⁻¹ A M⁻¹ Jᵀ)  (Woodbury),
            # and J M⁻¹ A M⁻¹ Jᵀ = Y C Yᵀ with C = L⁻¹ A L⁻ᵀ, trace(A M⁻¹) = trace(C).
            C = Linv @ self.A @ Linv.T
            corr = _trace_solve(W, _grams(_times(Y, C), Y))
            return -(np.trace(C) - corr)
        out = np.empty(n)
        step = max(1, _BATCH_BYTES // (8 * r * r))
        for a in range(0, n, step):
            lam = np.linalg.eigvalsh(M + self.info[a:a + step])
            out[a:a + step] = self._spectral(lam)
        return out


class DOptimal(Objective):
    """``log det``, with ``M⁻¹`` and every candidate's ``W_j = J_j M⁻¹ J_jᵀ`` kept up to date.

    Adding pose ``i`` (``S = I + W_i``, ``P = M⁻¹ J_iᵀ``, ``C_j = J_j P``):
    ``W_j -= C_j S⁻¹ C_jᵀ`` and ``log det M += log det S``; removing it for a swap
    (``T = I - W_i``): ``W_j += C_j T⁻¹ C_jᵀ``, ``log det M += log det T`` (Woodbury).
    Each costs one product of the stacked candidates with an ``r x m`` matrix, where
    refactoring ``M`` costs one with an ``r x r`` one.  After every swap (and before the
    exchange) the state is recomputed from ``M``, so rounding does not accumulate.
    """

    def __init__(self, blocks):
        super().__init__("d_optimal", blocks)
        self._M = None

    def _refresh(self, M):
        L = _cholesky(M)
        Linv = lapack().dtrtri(L, lower=1)[0]
        self.Minv = Linv.T @ Linv
        self.W = _grams(_times(self.blocks, Linv))
        self.logdet = float(2.0 * np.log(np.diag(L)).sum())
        self._M = M.copy()

    def _at(self, M):
        if self._M is None or not np.array_equal(self._M, M):
            self._refresh(M)

    def moved(self, M, added=None) -> None:
        if added is None or self._M is None:
            self._refresh(M)
            return
        J = self.blocks[added]
        P = self.Minv @ J.T
        C = _times(self.blocks, P.T)
        S = np.eye(J.shape[0]) + self.W[added]
        Sinv = np.linalg.inv(S)
        self.W = self.W - _grams(_times(C, Sinv), C)
        self.Minv = self.Minv - P @ Sinv @ P.T
        self.logdet += float(np.linalg.slogdet(S)[1])
        self._M = M.copy()

    def _pick(self, values, free):
        gain = np.where(free, values, -np.inf)
        j = int(np.argmax(gain))
        return j, float(gain[j])

    def best(self, M, free):
        if not free.any():
            return -1, -np.inf
        self._at(M)
        return self._pick(self.logdet + _logdet_small(self.W), free)

    def best_swap(self, M, i, free):
        if not free.any():
            return -1, -np.inf
        self._at(M)
        J = self.blocks[i]
        T = np.eye(J.shape[0]) - self.W[i]
        sign, logdet_T = np.linalg.slogdet(T)
        if not sign > 0:              # M without pose i is singular even with the ridge: refactor
            return super().best_swap(M, i, free)
        C = _times(self.blocks, (self.Minv @ J.T).T)
        W_minus = self.W + _grams(_times(C, np.linalg.inv(T)), C)
        return self._pick(self.logdet + logdet_T + _logdet_small(W_minus), free)


def _times(blocks, T):
    """``blocks (n, m, r) @ Tᵀ`` as one matrix product of the stacked rows."""
    n, m, r = blocks.shape
    return (blocks.reshape(n * m, r) @ T.T).reshape(n, m, T.shape[0])


def _grams(Y, Z=None):
    """``Y_j Z_jᵀ (n, m, m)`` for every candidate (``Z = Y`` by default): per pair of rows for a
    few rows (faster than a batched product of tiny matrices), a batched product otherwise."""
    Z = Y if Z is None else Z
    n, m, _ = Y.shape
    if m > 3:
        return Y @ Z.transpose(0, 2, 1)
    W = np.empty((n, m, m))
    for k in range(m):
        for k2 in range(m):
            W[:, k, k2] = np.einsum("nr,nr->n", Y[:, k], Z[:, k2])
    return W


def _trace_solve(W, B):
    """``trace((I + W_j)⁻¹ B_j)`` for every candidate: closed form for 1 x 1 and 2 x 2."""
    m = W.shape[1]
    if m == 1:
        return B[:, 0, 0] / (1.0 + W[:, 0, 0])
    if m == 2:
        a, b, c, d = 1.0 + W[:, 0, 0], W[:, 0, 1], W[:, 1, 0], 1.0 + W[:, 1, 1]
        return (d * B[:, 0, 0] - b * B[:, 1, 0] - c * B[:, 0, 1] + a * B[:, 1, 1]) / (a * d - b * c)
    return np.einsum("nkk->n", np.linalg.solve(np.eye(m) + W, B))


def objective_for(criterion, blocks, A=None) -> "Objective":
    """The objective of ``criterion`` on ``blocks (n_c, m, r)`` (``A``: the task's, for ``task``)."""
    return DOptimal(blocks) if criterion == "d_optimal" else Objective(criterion, blocks, A)
