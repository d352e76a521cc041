"""Newton's method for ``f(x) = 0``, solved for every pose at once; the true inputs of a machine
with unmodelled errors (:func:`solve_true_inputs`, used by :mod:`mechcal.simulation`)."""

from __future__ import annotations

import numpy as np

from ..errors import DomainError, describe_rows


def solve_per_pose(f_and_jac, x0, *, tol=1e-11, max_iter=30, what="kinematics"):
    """Solve a square system per pose, vectorised over the poses.

    Parameters
    ----------
    f_and_jac : callable
        ``x (n, k) -> (f (n, k), J (n, k, k))``.
    x0 : ndarray, shape (n, k)
        Starting values.
    tol : float
        Stop when every pose's Newton step is below ``tol * (1 + |x|)``.
    max_iter : int
        Iteration limit; poses that have not converged by then are reported.
    what : str
        Name of the problem for error messages.

    Raises
    ------
    DomainError
        Poses whose system is singular or did not converge, by row.
    """
    x = np.array(x0, dtype=float, copy=True)
    for _ in range(max_iter):
        f, J = f_and_jac(x)
        if f.shape[1] != x.shape[1]:
            raise ValueError(f"{what}: {f.shape[1]} equations for {x.shape[1]} unknowns per pose")
        try:
            dx = np.linalg.solve(J, -f[..., None])[..., 0]
        except np.linalg.LinAlgError:
            det = np.linalg.det(J)
            rows = np.flatnonzero(~np.isfinite(det) | (np.abs(det) < 1e-300))
            raise DomainError(f"{what}: singular Jacobian at rows {describe_rows(rows)}", rows) from None
        x += dx
        bad = ~np.isfinite(x).all(axis=1)
        if bad.any():
            rows = np.flatnonzero(bad)
            raise DomainError(f"{what}: no solution at rows {describe_rows(rows)}", rows)
        if (np.abs(dx) <= tol * (1.0 + np.abs(x))).all():
            return x
    rows = np.flatnonzero((np.abs(dx) > tol * (1.0 + np.abs(x))).any(axis=1))
    raise DomainError(f"{what}: Newton did not converge at rows {describe_rows(rows)}", rows)


def solve_true_inputs(mechanism, d, targets, machine, play=None, *, tol=1e-10, max_iter=30):
    """True inputs that bring the machine with unmodelled errors to ``targets``.

    Newton's method, vectorised over poses: starts from the model's inverse
    kinematics and corrects ``S`` with the model's Jacobian
    (``dV/dS = -(df/dv)^-1 df/ds``) until the true outputs
    ``mechanism.forward_unmodelled(d, S, machine, play)`` are within ``tol``
    (mechanism length units) of the targets.

    Raises
    ------
    DomainError
        Naming the targets the true machine does not reach.
    """
    targets = np.asarray(targets, float)
    # A NaN target (a derived reading) is no condition; rows of an explicit mechanism are its outputs.
    given = np.isfinite(targets)
    S = mechanism.inverse(d, targets)
    err = np.full(len(targets), np.inf)
    for _ in range(max_iter):
        V = mechanism.forward_unmodelled(d, S, machine, play)
        R = np.where(given, V - targets, 0.0)
        err = np.abs(R).max(axis=1) if R.size else np.zeros(0)
        todo = ~(err <= tol)                       # NaN stays to do
        if not todo.any():
            return S
        if not np.isfinite(R[todo]).all():
            break
        # The model's Jacobian (the unmodelled part changes it by ~1e-4 relatively).
        _, _, Js, Jv = mechanism.derivatives(d, S[todo], V[todo])
        rhs = np.einsum("nij,nj->ni", Jv, R[todo])     # df = Jv dV + Js dS = 0
        if not given.all():
            Js, rhs = Js * given[todo][:, :, None], rhs * given[todo]
        if Js.shape[1] == Js.shape[2]:
            step = np.linalg.solve(Js, rhs[..., None])[..., 0]
        else:
            step = np.einsum("nij,nj->ni", np.linalg.pinv(Js), rhs)
        S = S.copy()
        S[todo] += step
    rows = np.flatnonzero(~(err <= tol))
    raise DomainError(f"{len(rows)} target(s) not reached by the true machine with its unmodelled "
                      f"errors (Newton did not converge to {tol:g}): rows {describe_rows(rows)}", rows)
