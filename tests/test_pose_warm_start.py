"""Self-calibration's pose solves between linearisations: a first-order warm start, the same optimum.

* One Gauss-Newton step with the last linearisation's ``A`` predicts the solved
  poses at other parameters: to first order ``G δd``, ``G = -A⁺ J_d`` (against
  per-pose least squares), its error falling with the square of the parameter
  step (against poses solved from scratch).
* With it each linearisation after the first evaluates far fewer poses (counted
  by a spy on the mechanism): the last one, at the converged parameters, each
  pose once (it used to run two to four pose iterations there, then evaluate
  the Jacobians once more) -- and the calibration is the one without the
  prediction and with every converged pose evaluated afresh (``d``, cost and
  standard errors to 1e-9 relative).
* The batched numerics it uses (Householder QR and Cholesky with the poses on
  the last axis, diagonal weights from the channels' structure) against numpy's
  per-pose LAPACK and the covariance formed in full.
"""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pytest

import mechcal
from mechcal.core import pose_estimates, poses
from mechcal.core.common import cholesky_last, householder_last
from mechcal.core.pose_prediction import PosePrediction
from mechcal.errors import RankDeficiencyWarning

GAUGE_HOLD = ["b1_x", "b1_y", "b1_z", "b2_x", "b2_z", "b3_z",
              "a1_x", "a1_y", "a1_z", "a2_x", "a2_z", "a3_z"]
SIGMA = {f"s{i}": 1e-3 for i in range(1, 8)}
SIGMA_V, SIGMA_S, UNKNOWN = np.zeros(6), np.full(7, 1e-3), np.arange(6)


@pytest.fixture(scope="module")
def hexapod7(mechcal_cache_dir):
    return mechcal.load_mechanism("hexapod", legs=7)


@pytest.fixture(scope="module")
def data(hexapod7):
    rng = np.random.default_rng(0)
    lo, hi = np.array([-100, -100, 650, -0.3, -0.3, -0.3]), np.array([100, 100, 800, 0.3, 0.3, 0.3])
    sim = mechcal.simulate(hexapod7, lo + (hi - lo) * rng.uniform(size=(300, 6)), encoder_noise=1e-3,
                           machine_seed=1, seed=2)
    return replace(sim.data, V=np.full_like(sim.data.V, np.nan), unmeasured=tuple(hexapod7.output_names))


def _calibrate(mech, data):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RankDeficiencyWarning)
        warnings.simplefilter("ignore", mechcal.FitWarning)
        return mechcal.calibrate(mech, data, sigma=SIGMA, fixed=GAUGE_HOLD)


def test_prediction_error_is_second_order(hexapod7):
    mech, d0 = hexapod7, hexapod7.nominal
    rng = np.random.default_rng(3)
    lo, hi = np.array([-100, -100, 650, -0.3, -0.3, -0.3]), np.array([100, 100, 800, 0.3, 0.3, 0.3])
    V = lo + (hi - lo) * rng.uniform(size=(200, 6))
    S = mech.inverse(d0, V) + rng.normal(0, 1e-3, (200, 7))   # d0 fits: the Gauss-Newton G is the exact one
    V0 = poses.solve_outputs(mech, d0, S, V, UNKNOWN, SIGMA_V, SIGMA_S)
    f, Jd, Js, Jv = mech.evaluate(d0, S, V0)
    _, _, kept = poses.project(f, Jd, Js, Jv, UNKNOWN, SIGMA_V, SIGMA_S, prediction=True)
    prediction = PosePrediction(d0, *kept)
    direction = rng.uniform(-0.05, 0.05, d0.size)
    errors = []
    for h in (1.0, 0.1):
        d = d0 + h * direction
        solved = poses.solve_outputs(mech, d, S, V0, UNKNOWN, SIGMA_V, SIGMA_S)
        predicted = V0 + prediction.shift(mech.f(d, S, V0))
        errors.append(np.abs(predicted - solved).max() / np.abs(solved - V0).max())
    # relative to the motion: a first-order error would stay put, a second-order one falls tenfold
    assert errors[0] < 0.01 and errors[1] < errors[0] / 5
    # and to first order it is G (d - d0), G = -A⁺ J_d: against the stacked least squares
    G = np.stack([-np.linalg.lstsq(Jv[i] / 1e-3, Jd[i] / 1e-3, rcond=None)[0] for i in range(len(S))])
    d = d0 + 1e-4 * direction
    np.testing.assert_allclose(prediction.shift(mech.f(d, S, V0)), G @ (d - d0), rtol=0,
                               atol=1e-3 * np.abs(G @ (d - d0)).max())


def test_later_linearisations_evaluate_each_pose_about_once(hexapod7, data, monkeypatch):
    n = data.n
    rows = []                      # pose evaluations per linearisation (its solve and projection)
    linearize = pose_estimates.PoseEstimates.whitened_poses
    cls = type(hexapod7)
    evaluate, evaluate_poses = cls.evaluate, cls.evaluate_poses
    inside = [False]

    def spy(self, d, S, V):
        rows[-1] += len(S) if inside[0] else 0
        return evaluate(self, d, S, V)

    def spy_poses(self, d, S, V):
        rows[-1] += len(S) if inside[0] else 0
        return evaluate_poses(self, d, S, V)

    def counting(self, *args):
        rows.append(0)
        inside[0] = True
        try:
            return linearize(self, *args)
        finally:
            inside[0] = False

    monkeypatch.setattr(cls, "evaluate", spy)
    monkeypatch.setattr(cls, "evaluate_poses", spy_poses)
    monkeypatch.setattr(pose_estimates.PoseEstimates, "whitened_poses", counting)
    warm = _calibrate(hexapod7, data)
    counts = list(rows)
    assert len(counts) >= 3
    assert counts[-1] == n                                   # the converged d: one evaluation per pose
    assert all(c <= 4 * n for c in counts[1:])
    # Without the prediction, and every converged pose evaluated once more at its values:
    monkeypatch.setattr(pose_estimates.PoseEstimates, "_predicted",
                        lambda self, d, sl, unknown, state, V: (V, False))
    monkeypatch.setattr(poses, "FULL_BELOW", 0.0)
    rows.clear()
    cold = _calibrate(hexapod7, data)
    assert sum(rows[1:]) > sum(counts[1:]) + n
    for a, b in ((warm.d, cold.d), (warm.std_error, cold.std_error), (warm.residual, cold.residual)):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9 * np.abs(b).max())
    cost = [float(np.sum(r.whitened_residuals() ** 2)) if hasattr(r, "whitened_residuals") else
            float(np.sum((r.residual / 1e-3) ** 2)) for r in (warm, cold)]
    assert cost[0] == pytest.approx(cost[1], rel=1e-9)


def test_batched_factorisations_as_lapack():
    rng = np.random.default_rng(5)
    A = rng.standard_normal((40, 7, 6)) * np.logspace(0, 3, 6)
    Qt, R = (a.transpose(2, 0, 1) for a in householder_last(np.ascontiguousarray(A.transpose(1, 2, 0))))
    Q, R_ref = np.linalg.qr(A, mode="complete")
    np.testing.assert_allclose(R, R_ref[:, :6], atol=1e-12 * np.abs(R_ref).max())
    np.testing.assert_allclose(Qt, Q.transpose(0, 2, 1), atol=1e-12)
    N = A.transpose(0, 2, 1) @ A
    L = cholesky_last(np.ascontiguousarray(N.transpose(1, 2, 0))).transpose(2, 0, 1)
    np.testing.assert_allclose(L, np.linalg.cholesky(N), atol=1e-12 * np.abs(L).max())
    f = rng.standard_normal((40, 7))
    step = poses._pose_steps(A, f, "")
    np.testing.assert_allclose(step, -np.linalg.solve(N, (A.transpose(0, 2, 1) @ f[..., None]))[..., 0],
                               rtol=1e-9, atol=1e-12)


def test_diagonal_weights_from_the_structure():
    rng = np.random.default_rng(6)
    Jv, Js = rng.standard_normal((30, 7, 6)), np.zeros((30, 7, 7))
    Js[:, np.arange(7), np.arange(7)] = rng.uniform(0.5, 2.0, (30, 7))
    measured = np.zeros(6, bool)
    root = poses._diagonal_root(SIGMA_V, SIGMA_S, measured, Jv, Js)
    full = poses.diagonal_scale(poses.covariance(SIGMA_V, SIGMA_S, measured, Jv, Js))
    np.testing.assert_allclose(1.0 / root, full, rtol=1e-14)
    Js[3, 0, 1] = 0.1                                        # one pose's channel 2 enters constraint 1 too
    assert poses._diagonal_root(SIGMA_V, SIGMA_S, measured, Jv, Js) is None
    assert poses.diagonal_scale(poses.covariance(SIGMA_V, SIGMA_S, measured, Jv, Js)) is None
