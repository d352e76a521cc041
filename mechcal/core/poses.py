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
"""

from __future__ import annotations

import numpy as np

from ..errors import DomainError, describe_rows

#: A pose's Gauss-Newton stops when every step is below this relative size ...
POSE_TOL = 1e-10
#: ... or after this many iterations (then the pose is reported).
POSE_ITERATIONS = 60
#: A trial no worse than this (relative) is no worse: the cost's rounding near the optimum.
JITTER = 1e-8
#: A pose whose ``A`` has a singular value below this (relative) does not determine its unknowns.
POSE_RCOND = 1e-10


def covariance(sigma_v, sigma_s, measured_v, Jv, Js):
    """``Σ_j`` of the constraints from the measured channels ``(n, m, m)``; None for unit weights."""
    if sigma_v is None:
        return None
    sv = np.where(measured_v, sigma_v, 0.0)
    cov = (Jv * sv**2) @ Jv.transpose(0, 2, 1)
    if np.any(sigma_s):
        cov = cov + (Js * sigma_s**2) @ Js.transpose(0, 2, 1)
    return cov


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


def solve_outputs(mechanism, d, S, V, unknown, sigma_v=None, sigma_s=None, *, what=""):
    """``V`` with the ``unknown`` columns solved per pose for ``d`` (least squares, whitened).

    ``V[:, unknown]`` holds the start values.  Each pose's Gauss-Newton step is
    halved until the whitened constraint norm decreases (at most 30 times);
    poses that do not converge in ``POSE_ITERATIONS`` raise a DomainError.
    """
    V = np.array(V, dtype=float, copy=True)
    measured = np.ones(V.shape[1], bool)
    measured[unknown] = False
    active = np.arange(V.shape[0])
    for _ in range(POSE_ITERATIONS):
        f, Js, Jv = mechanism.evaluate_poses(d, S[active], V[active])
        A = Jv[:, :, unknown]
        Linv = _inverse(whitener(covariance(sigma_v, sigma_s, measured, Jv, Js), A))
        fw, Aw = _whiten(Linv, f), _whiten(Linv, A)
        Q, R = _reduced_qr(Aw, what)
        step = -np.linalg.solve(R, np.einsum("nmu,nm->nu", Q, fw)[..., None])[..., 0]
        before = np.einsum("nm,nm->n", fw, fw)
        x = V[active][:, unknown]
        t = np.ones(len(active))
        for _ in range(30):                    # backtracking, pose by pose
            trial = V[active].copy()
            trial[:, unknown] = x + t[:, None] * step
            with np.errstate(all="ignore"):
                ft = mechanism.evaluate_f(d, S[active], trial)[0]
            ftw = _whiten(Linv, ft)
            after = np.einsum("nm,nm->n", ftw, ftw)
            worse = ~(after <= before * (1 + JITTER) + 1e-300)
            if not worse.any():
                break
            t[worse] *= 0.5
        V[active[~worse]] = trial[~worse]
        # Converged: the full Gauss-Newton step is below the tolerance (the cost then only
        # jitters by rounding, so a "worse" trial there is no reason to go on).
        small = (np.abs(step) <= POSE_TOL * (1.0 + np.abs(x))).all(axis=1)
        done = small | ((after >= before * (1 - 1e-15)) & ~worse)
        active = active[~done]
        if active.size == 0:
            return V
    raise DomainError(f"{len(active)} pose(s): their unmeasured outputs did not converge for "
                      f"{what or 'these parameters'}: poses {describe_rows(active)}", active)


def project(f, Jd, Js, Jv, unknown, sigma_v=None, sigma_s=None, *, what="", whitened=False):
    """Reduced whitened residuals ``(n, m-u)`` and Jacobian ``(n, m-u, p)`` at solved poses.

    With ``whitened`` also ``(Aw, Jw, fw)``, for the pose uncertainties (else None: the
    iterations need only ``Q2ᵀ L⁻¹``, applied to ``df/dd`` once, ``m - u`` rows instead of ``m``).
    """
    measured = np.ones(Jv.shape[2], bool)
    measured[unknown] = False
    u = len(unknown)
    A = Jv[:, :, unknown]
    Linv = _inverse(whitener(covariance(sigma_v, sigma_s, measured, Jv, Js), A))
    Aw = _whiten(Linv, A)
    Q, R = np.linalg.qr(Aw, mode="complete")
    _check_rank(R[:, :u, :], what)
    P = Q[:, :, u:].transpose(0, 2, 1)                       # Q2ᵀ (n, m-u, m)
    if Linv is not None:
        P = P @ Linv                                         # Q2ᵀ L⁻¹
    r, J = np.einsum("nkm,nm->nk", P, f), P @ Jd
    if not whitened:
        return r, J, None
    return r, J, (Aw, _whiten(Linv, Jd), _whiten(Linv, f))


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
