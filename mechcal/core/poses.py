"""Unmeasured outputs: per-pose unknowns, estimated with ``d`` and eliminated by variable projection.

In redundant self-calibration the outputs ``v_j`` of a pose are not measured:
they are ``u`` unknowns per pose besides the ``p`` parameters.  For the
current ``d`` each pose is solved for them (Gauss-Newton on its whitened
constraints, all poses of a chunk at once), and the pose's constraints are
then projected onto the orthogonal complement of the range of ``A_j``, the
whitened ``df_j/dv_U`` (Golub-Pereyra variable projection with Kaufman's
Jacobian)::

    A_j = Q_j [R_j; 0],   r_j = Q2_jᵀ L_j⁻¹ f_j,   J_j = Q2_jᵀ L_j⁻¹ df_j/dd

``Q2_j`` the last ``m - u`` columns of ``Q_j``.  The reduced problem in ``d``
alone has the same solution as the joint one over ``d`` and every pose (its
normal matrix is the Schur complement of the joint normal matrix), ``m - u``
equations per pose, whitened residuals that are standard normal for a model
that explains the data, and everything downstream (SVD, rank, standard
errors, the verdict) works on it unchanged.

Weights.  The covariance of ``f_j`` comes from the measured channels only.
Where it is singular along directions the unknowns absorb anyway (an explicit
mechanism's unmeasured rows), ``τ² A Aᵀ`` is added: for any ``C``,
``Σ + A C Aᵀ`` gives the same projected residuals and normal matrix (the
projection ``Z (ZᵀΣZ)⁻¹ Zᵀ`` with ``Zᵀ A = 0`` does not see it) and the same
pose estimates, so this only makes the Cholesky factor exist.

Diagonal weights.  Where every pose's ``Σ_j`` is diagonal and positive (each
constraint sees its own sensors, e.g. a hexapod's legs) it is its own
whitener: ``L⁻¹`` is a row scaling (no Cholesky, no inverse, no τ² term: by
the argument above the projected residuals, normal matrix and pose estimates
are the same), and each pose's Gauss-Newton step comes from the Cholesky
factor of ``AᵀA`` (6x6 for a pose) where that is well conditioned, else from
the QR of ``A`` as in the general case.
"""

from __future__ import annotations

import numpy as np

from ..errors import DomainError, describe_rows
from .common import cholesky_last, cholesky_solve_last, householder_last

#: A pose's Gauss-Newton stops when every step is below this relative size ...
POSE_TOL = 1e-10
#: ... or after this many iterations (then the pose is reported).
POSE_ITERATIONS = 60
#: A trial no worse than this (relative) is no worse: the cost's rounding near the optimum.
JITTER = 1e-8
#: A pose whose ``A`` has a singular value below this (relative) does not determine its unknowns.
POSE_RCOND = 1e-10


#: The Cholesky factor of ``AᵀA`` gives a pose's step only where its smallest relative diagonal entry
#: exceeds this (``cond(A)`` below about 1e6: the squared condition number then costs at most 1e-4 of
#: a step that the next iteration corrects); otherwise the QR of ``A``.
NORMAL_RCOND = 1e-6


def covariance(sigma_v, sigma_s, measured_v, Jv, Js):
    """``Σ_j`` of the constraints from the measured channels ``(n, m, m)``; None for unit weights."""
    if sigma_v is None:
        return None
    sv = np.where(measured_v, sigma_v, 0.0)
    if sv.any():
        cov = (Jv * sv**2) @ Jv.transpose(0, 2, 1)
    else:                                        # no measured output: only the inputs' term
        cov = np.zeros((Jv.shape[0], Jv.shape[1], Jv.shape[1]))
    if np.any(sigma_s):
        cov = cov + (Js * sigma_s**2) @ Js.transpose(0, 2, 1)
    return cov


def diagonal_scale(cov):
    """``1 / sqrt(diag Σ_j)`` ``(n, m)`` where every ``Σ_j`` is diagonal and positive (its own
    whitener, module docstring), else None."""
    if cov is None:
        return None
    diag = np.diagonal(cov, axis1=1, axis2=2)
    if not (diag > 0).all() or np.count_nonzero(cov) != diag.size:
        return None
    return 1.0 / np.sqrt(diag)


def _diagonal_root(sigma_v, sigma_s, measured, Jv, Js):
    """``sqrt(diag Σ_j)`` ``(n, m)`` where every ``Σ_j = B Bᵀ`` is diagonal by its structure (no column
    of ``B``, a channel with a standard deviation, enters more than one constraint of a pose:
    a hexapod's legs), without forming ``Σ_j``; else None."""
    sv = np.where(measured, sigma_v, 0.0)
    ss = np.asarray(sigma_s, dtype=float)
    parts = [(J * s) if (s > 0).all() else J[:, :, s > 0] * s[s > 0]
             for J, s in ((Jv, sv), (Js, ss)) if np.any(s > 0)]
    if not parts:
        return None
    B = parts[0] if len(parts) == 1 else np.concatenate(parts, axis=2)
    nonzero = B != 0
    # Where no channel enters two constraints of any pose (the poses' pattern together), none does
    # for one pose; only else the count pose by pose.
    if (np.count_nonzero(nonzero.any(axis=0), axis=0) > 1).any() and \
            np.count_nonzero(nonzero, axis=1).max(initial=0) > 1:
        return None
    return np.sqrt(np.einsum("nmc,nmc->nm", B, B))


def _weights(sigma_v, sigma_s, measured, Jv, Js, A):
    """``(row scale, None)`` for diagonal weights, else ``(None, L⁻¹ or None)``."""
    if sigma_v is None:
        return None, None
    root = _diagonal_root(sigma_v, sigma_s, measured, Jv, Js)
    if root is not None and (root > 0).all():
        return 1.0 / root, None
    cov = covariance(sigma_v, sigma_s, measured, Jv, Js)
    scale = diagonal_scale(cov)
    if scale is not None:
        return scale, None
    return None, _inverse(whitener(cov, A))


def _apply(scale, Linv, x):
    """``x`` whitened: rows scaled, or ``L⁻¹ x`` (:func:`_whiten`)."""
    if scale is None:
        return _whiten(Linv, x)
    return x * scale if x.ndim == 2 else x * scale[..., None]


def _pose_steps(Aw, fw, what):
    """Each pose's Gauss-Newton step ``-Aw⁺ fw`` ``(n, u)``: from the Cholesky factor of ``AwᵀAw`` where
    every pose's is well conditioned (:data:`NORMAL_RCOND`), else from the QR of ``Aw``.  The normal
    equations are formed and solved with the poses on the last axis (:func:`~.common.cholesky_last`)."""
    At = np.ascontiguousarray(Aw.transpose(1, 2, 0))           # (m, u, n)
    C = cholesky_last(np.einsum("min,mjn->ijn", At, At))
    diag = np.diagonal(C)                                       # (n, u)
    if (diag > NORMAL_RCOND * diag.max(axis=1, initial=0.0)[:, None]).all() and np.isfinite(diag).all():
        return -cholesky_solve_last(C, np.einsum("min,mn->in", At, np.ascontiguousarray(fw.T))).T
    Q, R = _reduced_qr(Aw, what)
    return -np.linalg.solve(R, np.einsum("nmu,nm->nu", Q, fw)[..., None])[..., 0]


def whitener(cov, A):
    """Cholesky factors ``L (n, m, m)`` of ``Σ + τ² A Aᵀ`` (``τ`` matches their sizes), or None."""
    if cov is None:
        return None
    AAt = A @ A.transpose(0, 2, 1)
    tr_c = np.trace(cov, axis1=1, axis2=2)
    tr_a = np.trace(AAt, axis1=1, axis2=2)
    tau2 = np.where(tr_c > 0, tr_c, 1.0) / np.where(tr_a > 0, tr_a, 1.0)
    try:
        return np.linalg.cholesky(cov + tau2[:, None, None] * AAt)
    except np.linalg.LinAlgError:
        raise DomainError("the constraint covariance is singular for some poses even with the "
                          "unmeasured outputs as unknowns: give standard deviations (sigma) for more "
                          "channels", np.arange(len(cov))) from None


def _inverse(L):
    """``L⁻¹`` per pose, or None for unit weights: one factorisation for every right-hand side
    (the whitening is applied to ``f``, ``df/dd``, ``A`` and each trial step's ``f``)."""
    return None if L is None else np.linalg.inv(L)


def _whiten(Linv, x):
    """``L⁻¹ x`` per pose: ``x (n, m)`` or ``(n, m, k)``."""
    if Linv is None:
        return x
    if x.ndim == 2:
        return np.einsum("nij,nj->ni", Linv, x)
    return Linv @ x


def _check_rank(R, what):
    """Poses whose ``R (n, ≥u, u)`` (of ``A``'s QR) is rank deficient raise a DomainError."""
    diag = np.abs(np.diagonal(R, axis1=1, axis2=2))
    size = np.maximum(diag.max(axis=1, initial=0.0), 1e-300)
    bad = ~(diag > POSE_RCOND * size[:, None]).all(axis=1) | ~np.isfinite(diag).all(axis=1)
    if bad.any():
        rows = np.flatnonzero(bad)
        raise DomainError(f"{len(rows)} pose(s) do not determine their unmeasured outputs "
                          f"({what}): poses {describe_rows(rows)}", rows)


def _reduced_qr(A, what):
    """``Q, R`` of every pose's ``A (n, m, u)``; poses whose ``A`` is rank deficient raise."""
    Q, R = np.linalg.qr(A)
    _check_rank(R, what)
    return Q, R


#: Where a caller wants the Jacobians at the solved poses, an iteration evaluates ``df/dd`` with the
#: rest once the last step was below this (relative) or the start was predicted: the next step is
#: then likely the last (below :data:`POSE_TOL`), and its evaluation is the one the projection needs.
FULL_BELOW = 1e-3
#: Poses per block where converged poses are evaluated afresh (bounds the temporary arrays
#: beside the kept Jacobians to a few MB).
BLOCK = 4096


def solve_outputs(mechanism, d, S, V, unknown, sigma_v=None, sigma_s=None, *, what="",
                  jacobians=False, warm=False):
    """``V`` with the ``unknown`` columns solved per pose for ``d`` (least squares, whitened).

    ``V[:, unknown]`` holds the start values.  Each pose's Gauss-Newton step is
    halved until the whitened constraint norm decreases (at most 30 times);
    poses that do not converge in ``POSE_ITERATIONS`` raise a DomainError.  A
    pose whose step is below :data:`POSE_TOL` has converged (the step is taken
    without a trial), as has one whose accepted trial brought no decrease (the
    cost's rounding floor).

    With ``jacobians`` returns ``(V, (f, df/dd, df/dS, df/dV))`` at the returned
    poses: from the iteration that found a pose converged where it evaluated
    ``df/dd`` (:data:`FULL_BELOW`, and only while every pose is active; ``warm``:
    the start values are a prediction, evaluate it from the first iteration), else
    evaluated once more at the end (in blocks of :data:`BLOCK`).
    """
    V = np.array(V, dtype=float, copy=True)
    measured = np.ones(V.shape[1], bool)
    measured[unknown] = False
    active = np.arange(V.shape[0])
    kept = [None]
    stale = np.zeros(V.shape[0], bool)          # converged poses without an evaluation at their V
    full = jacobians and warm
    Jd = None
    for _ in range(POSE_ITERATIONS):
        if full:
            f, Jd, Js, Jv = mechanism.evaluate(d, S[active], V[active])
        else:
            f, Js, Jv = mechanism.evaluate_poses(d, S[active], V[active])
        A = Jv[:, :, unknown]
        scale, Linv = _weights(sigma_v, sigma_s, measured, Jv, Js, A)
        fw, Aw = _apply(scale, Linv, f), _apply(scale, Linv, A)
        step = _pose_steps(Aw, fw, what)
        x = V[active][:, unknown]
        # Converged: the full Gauss-Newton step is below the tolerance (taken without a trial: the
        # cost there only jitters by rounding; the constraints follow it to first order, exact to
        # the square of the tolerance: this evaluation serves the returned pose), or an accepted
        # trial brought no decrease (the cost's rounding floor: the pose moved, evaluated at the end).
        small = (np.abs(step) <= POSE_TOL * (1.0 + np.abs(x))).all(axis=1)
        V[np.ix_(active[small], unknown)] = x[small] + step[small]
        done = small.copy()
        go = np.flatnonzero(~small)
        if go.size:
            done[go] = _backtrack(mechanism, d, S, V, unknown, active[go], x[go], step[go],
                                  np.einsum("nm,nm->n", fw[go], fw[go]),
                                  None if scale is None else scale[go], None if Linv is None else Linv[go])
            stale[active[go[done[go]]]] = True
        if jacobians and small.any():
            if full:
                f = f + np.einsum("nmu,nu->nm", A, np.where(small[:, None], step, 0.0))
                _keep(kept, V.shape[0], active[small], (f, Jd, Js, Jv) if small.all() else
                      [a[small] for a in (f, Jd, Js, Jv)], adopt=(f, Jd, Js, Jv))
            else:
                stale[active[small]] = True
        rel = np.abs(step[go]) / (1.0 + np.abs(x[go]))
        active = active[~done]
        if active.size == 0:
            break
        Jd = None                               # (not alive beside the next evaluation's)
        # df/dd with the rest only while every pose is active: then this evaluation is the store
        # (:func:`_keep`), never a second array of its size beside it.
        full = jacobians and active.size == V.shape[0] and float(rel.max(initial=0.0)) < FULL_BELOW
    else:
        raise DomainError(f"{len(active)} pose(s): their unmeasured outputs did not converge for "
                          f"{what or 'these parameters'}: poses {describe_rows(active)}", active)
    if not jacobians:
        return V
    rows = np.flatnonzero(stale)
    for start in range(0, rows.size, BLOCK):    # in blocks: small temporaries beside the store
        block = rows[start:start + BLOCK]
        _keep(kept, V.shape[0], block, mechanism.evaluate(d, S[block], V[block]))
    return V, kept[0]


def _keep(kept, n, rows, arrays, adopt=None):
    """Store ``arrays`` (each ``(len(rows), ...)``) at ``rows`` of ``kept[0]`` (allocated for ``n`` poses).

    ``adopt``: the same evaluation of all ``n`` poses; if nothing is kept yet it becomes the store
    (its ``rows`` are these values already; the other poses are overwritten when they converge): no
    second array of the Jacobians' size while the next iterations evaluate theirs."""
    if kept[0] is None and len(rows) == n:      # every pose at once (rows ascending): no copy
        kept[0] = tuple(arrays)
        return
    if kept[0] is None and adopt is not None:   # this evaluation of every pose becomes the store
        kept[0] = tuple(adopt)
        return
    if kept[0] is None:
        kept[0] = tuple(np.empty((n,) + a.shape[1:]) for a in arrays)
    for store, a in zip(kept[0], arrays):
        store[rows] = a


def _backtrack(mechanism, d, S, V, unknown, rows, x, step, before, scale, Linv):
    """Halve each pose's ``step`` (poses ``rows`` of ``V``) until its whitened cost is no worse than
    ``before`` (at most 30 times); accepted trials go into ``V``.  Returns which poses are done
    (accepted, and no decrease: the cost's rounding floor)."""
    t = np.ones(len(rows))
    trial = V[rows]
    after = np.empty(len(rows))
    worse = np.ones(len(rows), bool)
    for _ in range(30):                    # backtracking, pose by pose: only the poses still worse
        w = np.flatnonzero(worse)
        trial[np.ix_(w, unknown)] = x[w] + t[w, None] * step[w]
        with np.errstate(all="ignore"):
            ft = mechanism.evaluate_f(d, S[rows[w]], trial[w])[0]
        ftw = _apply(None if scale is None else scale[w], None if Linv is None else Linv[w], ft)
        after[w] = np.einsum("nm,nm->n", ftw, ftw)
        worse[w] = ~(after[w] <= before[w] * (1 + JITTER) + 1e-300)
        if not worse.any():
            break
        t[worse] *= 0.5
    V[rows[~worse]] = trial[~worse]
    return (after >= before * (1 - 1e-15)) & ~worse


def project(f, Jd, Js, Jv, unknown, sigma_v=None, sigma_s=None, *, what="", whitened=False,
            prediction=False):
    """Reduced whitened residuals ``(n, m-u)`` and Jacobian ``(n, m-u, p)`` at solved poses.

    With ``whitened`` also ``(Aw, Jw, fw)``, for the pose uncertainties (else None: the
    iterations need only ``Q2ᵀ L⁻¹``, applied to ``df/dd`` once, ``m - u`` rows instead of ``m``).
    With ``prediction`` instead ``(R1, Q1ᵀ L⁻¹, Q1ᵀ L⁻¹ f)``
    (:class:`~mechcal.core.pose_prediction.PosePrediction`: how the solved poses move with them).
    """
    measured = np.ones(Jv.shape[2], bool)
    measured[unknown] = False
    u = len(unknown)
    A = Jv[:, :, unknown]
    scale, Linv = _weights(sigma_v, sigma_s, measured, Jv, Js, A)
    Aw = _apply(scale, Linv, A)
    # Householder with the poses on the last axis (several times faster than LAPACK per pose).
    Qt, R = (a.transpose(2, 0, 1) for a in householder_last(np.ascontiguousarray(Aw.transpose(1, 2, 0))))
    _check_rank(R, what)
    # Qᵀ L⁻¹ (n, m, m): its last m - u rows (Q2ᵀ L⁻¹) give the reduced rows; the first u, with
    # ``prediction``, the prediction's.
    Qt = Qt if prediction else Qt[:, u:]
    if scale is not None:
        Qt = Qt * scale[:, None, :]                          # L⁻¹ a row scaling
    elif Linv is not None:
        Qt = Qt @ Linv
    k = u if prediction else 0
    r, J = np.einsum("nkm,nm->nk", Qt[:, k:], f), Qt[:, k:] @ Jd
    if prediction:
        Q1t = Qt[:, :u]
        return r, J, (R, Q1t, np.einsum("nkm,nm->nk", Q1t, f))
    if not whitened:
        return r, J, None
    return r, J, (Aw, _apply(scale, Linv, Jd), _apply(scale, Linv, f))


def output_covariance(Aw, Jw, free, cov_free, s2):
    """Covariance of the estimated outputs per pose ``(n, u, u)`` (mechanism units).

    ``s² (AᵀA)⁻¹`` (the pose given ``d``) plus ``G cov(d) Gᵀ`` with
    ``G = -A⁺ J_d`` (how the estimate moves with the parameters).
    """
    Q, R = np.linalg.qr(Aw)
    Rinv = np.linalg.inv(R)
    own = s2 * Rinv @ Rinv.transpose(0, 2, 1)
    G = -Rinv @ (Q.transpose(0, 2, 1) @ Jw[:, :, free])
    return own + G @ cov_free @ G.transpose(0, 2, 1)
