"""Newton's method for ``f(x) = 0``, solved for every pose at once."""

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
