"""Inverse kinematics of serial chains: local, by Newton's method from a start (zeros by default)."""

from __future__ import annotations

import numpy as np

from ...errors import DomainError, describe_rows


class ChainKinematics:
    """Mixin of a serial chain's :class:`~mechcal.mechanisms.symbolic.SymbolicMechanism`.

    Square systems (a 6-joint arm measured in pose) use the engine's Newton;
    redundant ones (more joints than measured coordinates, e.g. 6 joints
    measured in position) take minimum-norm least-squares Newton steps, which
    converge to *a* nearby solution of the redundant set.
    """

    def initial_inputs(self, d, V):
        """All joints at zero: Newton's method finds the solution nearest to it (a local one)."""
        return np.zeros((len(V), self.shape["r"]))

    def inverse(self, d, V, S0=None, *, tol=1e-11, max_iter=50) -> np.ndarray:
        """Joint values ``S`` that bring the chain to ``V`` (local: from ``S0`` or zeros)."""
        m, r = self.shape["m"], self.shape["r"]
        if m == r:
            return super().inverse(d, V, S0)
        d, _, V = self._check(d, None, V)
        S = np.zeros((len(V), r)) if S0 is None else np.array(S0, dtype=float, copy=True)
        if S.shape != (len(V), r):
            raise ValueError(f"S0: expected shape ({len(V)}, {r}), got {S.shape}")
        for _ in range(max_iter):
            f, Js = self._code.f_ds(d, S, V)
            step = -np.einsum("nij,nj->ni", np.linalg.pinv(Js), f)
            S += step
            if (np.abs(step) <= tol * (1.0 + np.abs(S))).all():
                break
        f = self._code.f(d, S, V)
        bad = ~(np.abs(f).max(axis=1) <= 1e-8 * (1.0 + np.abs(V).max(axis=1)))
        if bad.any():
            rows = np.flatnonzero(bad)
            raise DomainError(f"inverse kinematics of {self.name}: no solution near the start at "
                              f"rows {describe_rows(rows)}", rows)
        return S
