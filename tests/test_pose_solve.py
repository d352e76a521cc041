"""Self-calibration's per-pose solve (mechcal/core/poses.py): diagonal weights, and its backtracking's cost.

* Where every pose's constraint covariance is diagonal (a hexapod's legs) it is
  its own whitener: the pose estimates and the reduced problem (``rᵀr``,
  ``JᵀJ``, ``Jᵀr``) are those of the general whitener ``chol(Σ + τ² A Aᵀ)``.
* The backtracking re-evaluates only the poses whose trial is still worse
  (it used to re-evaluate every active pose up to 30 times).
"""

from __future__ import annotations

import numpy as np
import pytest

import mechcal
from mechcal.core import poses


@pytest.fixture(scope="module")
def case():
    mech = mechcal.load_mechanism("hexapod", legs=7)
    rng = np.random.default_rng(0)
    lo, hi = np.array([-100, -100, 650, -0.3, -0.3, -0.3]), np.array([100, 100, 800, 0.3, 0.3, 0.3])
    V = lo + (hi - lo) * rng.uniform(size=(200, 6))
    S = mech.inverse(mech.nominal, V) + rng.normal(0, 1e-3, (200, 7))
    d = mech.nominal + rng.uniform(-0.3, 0.3, mech.nominal.size)
    return mech, d, S, mech.forward(mech.nominal, S)


SIGMA_V, SIGMA_S = np.zeros(6), np.full(7, 1e-3)
UNKNOWN = np.arange(6)


def _solve_and_project(mech, d, S, V0):
    V = poses.solve_outputs(mech, d, S, V0, UNKNOWN, SIGMA_V, SIGMA_S)
    f, Jd, Js, Jv = mech.evaluate(d, S, V)
    r, J, _ = poses.project(f, Jd, Js, Jv, UNKNOWN, SIGMA_V, SIGMA_S)
    J2, r2 = J.reshape(-1, J.shape[2]), r.ravel()
    return V, r2 @ r2, J2.T @ J2, J2.T @ r2


def test_diagonal_weights_as_the_general_whitener(case, monkeypatch):
    mech, d, S, V0 = case
    f, Jd, Js, Jv = mech.evaluate(d, S, V0)
    assert poses.diagonal_scale(poses.covariance(SIGMA_V, SIGMA_S, np.zeros(6, bool), Jv, Js)) is not None
    fast = _solve_and_project(mech, d, S, V0)
    monkeypatch.setattr(poses, "diagonal_scale", lambda cov: None)
    monkeypatch.setattr(poses, "_diagonal_root", lambda *a: None)
    general = _solve_and_project(mech, d, S, V0)
    np.testing.assert_allclose(fast[0], general[0], rtol=0, atol=1e-9)
    for a, b in zip(fast[1:], general[1:]):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9 * np.abs(b).max())


def test_backtracking_evaluates_only_the_worse_poses(case, monkeypatch):
    mech, d, S, V0 = case
    rows = []
    evaluate_f = type(mech).evaluate_f

    def counting(self, d, S, V):
        rows.append(len(S))
        return evaluate_f(self, d, S, V)

    monkeypatch.setattr(type(mech), "evaluate_f", counting)
    V1 = V0.copy()
    V1[:3, 3] += 1.0                   # three poses start 1 rad off: their first full steps overshoot
    V = poses.solve_outputs(mech, d, S, V1, UNKNOWN, SIGMA_V, SIGMA_S)
    np.testing.assert_allclose(V, poses.solve_outputs(mech, d, S, V0, UNKNOWN, SIGMA_V, SIGMA_S), atol=1e-8)
    # the first trial is every pose's, the halving after it only the overshooting poses'
    assert rows[0] == len(S) and rows[1] <= 3
