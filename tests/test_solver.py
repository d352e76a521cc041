"""Gauss-Newton/SVD solver against exact linear-algebra answers.

For mechanisms linear in ``d`` one Gauss-Newton step is the least-squares
solution, so the result must equal numpy's to rounding, and the standard
errors must equal ``sqrt(diag(s^2 (X^T X)^-1))`` with ``s^2 = rss / (N - p)``.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import mechcal
from mechcal.core.data import from_arrays
from mechcal.core.design import Design
from mechcal.mechanisms.symbolic import SymbolicMechanism

RTOL = 1e-10


class Quadratic(SymbolicMechanism):
    """v = a + b s + c s^2."""

    name = "test_quadratic"
    parameters = {"a": "length", "b": "length", "c": "length"}
    inputs = {"s": "length"}
    outputs = {"v": "length"}
    constraints = {"v": "length"}

    def forward_expressions(self, d, s):
        return [d["a"] + d["b"] * s["s"] + d["c"] * s["s"] ** 2]


class TwoChannel(SymbolicMechanism):
    """x = a + b s, y = c + b t: b is shared, so channel weights matter."""

    name = "test_two_channel"
    parameters = {"a": "length", "b": "length", "c": "length"}
    inputs = {"s": "length", "t": "length"}
    outputs = {"x": "length", "y": "length"}
    constraints = {"x": "length", "y": "length"}

    def forward_expressions(self, d, s):
        return [d["a"] + d["b"] * s["s"], d["c"] + d["b"] * s["t"]]


class TwoChannelImplicit(TwoChannel):
    """The same model written as implicit constraints 2 (x - a - b s) = 0, ..."""

    name = "test_two_channel_implicit"

    def forward_expressions(self, d, s):
        return None

    def constraint_expressions(self, d, s, v):
        return [2 * (v["x"] - d["a"] - d["b"] * s["s"]), 2 * (v["y"] - d["c"] - d["b"] * s["t"])]


def build(cls, nominal):
    return cls(Design(nominal=nominal, units={"length": "mm", "angle": "rad"},
                      options={}, extras={}, source="<test>"))


# --------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def quad():
    return build(Quadratic, dict(a=1.0, b=-1.0, c=0.2))


@pytest.fixture(scope="module")
def quad_data(quad):
    rng = np.random.default_rng(1)
    s = np.linspace(-2.0, 3.0, 41)
    v = 3.0 - 2.0 * s + 0.7 * s**2 + rng.normal(0.0, 0.05, s.size)
    return s, v, from_arrays(quad, s[:, None], v[:, None])


@pytest.fixture(scope="module")
def two():
    return build(TwoChannel, dict(a=0.0, b=1.0, c=0.0))


@pytest.fixture(scope="module")
def two_data(two):
    rng = np.random.default_rng(2)
    n = 30
    S = np.column_stack([np.linspace(-5.0, 5.0, n), rng.uniform(0.0, 10.0, n)])
    x = 1.0 + 2.5 * S[:, 0] + rng.normal(0.0, 0.01, n)
    y = -3.0 + 2.5 * S[:, 1] + rng.normal(0.0, 0.2, n)
    return S, np.column_stack([x, y]), from_arrays(two, S, np.column_stack([x, y]))


def design_matrix(s):
    return np.column_stack([np.ones_like(s), s, s**2])


def two_channel_system(S, V, wx=1.0, wy=1.0):
    """Stacked (x rows, then y rows) design matrix and observations, weighted."""
    n = len(S)
    X = np.zeros((2 * n, 3))
    X[:n, 0], X[:n, 1] = 1.0, S[:, 0]
    X[n:, 2], X[n:, 1] = 1.0, S[:, 1]
    w = np.concatenate([np.full(n, wx), np.full(n, wy)])
    return X * w[:, None], np.concatenate([V[:, 0], V[:, 1]]) * w


def lstsq_with_errors(X, y):
    d = np.linalg.lstsq(X, y, rcond=None)[0]
    res = y - X @ d
    s2 = res @ res / (X.shape[0] - X.shape[1])
    cov = s2 * np.linalg.inv(X.T @ X)
    return d, cov, s2


# --------------------------------------------------------------------------- linear exact
def test_linear_model_equals_lstsq_in_one_step(quad, quad_data):
    s, v, data = quad_data
    d_ls, cov, s2 = lstsq_with_errors(design_matrix(s), v)
    r = mechcal.calibrate(quad, data)
    assert r.success, r.message
    assert r.n_iterations in (1, 2) and r.nfev <= 3       # one step, then a stop
    np.testing.assert_allclose(r.d_history[1], d_ls, rtol=RTOL)
    np.testing.assert_allclose(r.d, d_ls, rtol=RTOL)
    assert np.abs(r.d_nominal - d_ls).min() > 0.4          # the start was far away
    # Standard errors, covariance, correlation.
    np.testing.assert_allclose(r.std_error, np.sqrt(np.diag(cov)), rtol=RTOL)
    np.testing.assert_allclose(r.covariance, cov, rtol=1e-9, atol=0)
    np.testing.assert_allclose(r.correlation, cov / np.outer(*(2 * [np.sqrt(np.diag(cov))])),
                               rtol=1e-9, atol=1e-12)
    assert r.sigma_hat == pytest.approx(np.sqrt(s2), rel=RTOL)
    assert r.dof == s.size - 3
    np.testing.assert_allclose(r.residual[:, 0], v - design_matrix(s) @ d_ls, rtol=0, atol=1e-12)
    assert r.residual_rms[-1] == pytest.approx(np.sqrt(np.mean((v - design_matrix(s) @ d_ls) ** 2)),
                                               rel=RTOL)


@pytest.mark.parametrize("scaling", ["columns", "none"])
def test_scaling_does_not_change_full_rank_solution(quad, quad_data, scaling):
    s, v, data = quad_data
    d_ls, cov, _ = lstsq_with_errors(design_matrix(s), v)
    r = mechcal.calibrate(quad, data, scaling=scaling)
    np.testing.assert_allclose(r.d, d_ls, rtol=RTOL)
    np.testing.assert_allclose(r.std_error, np.sqrt(np.diag(cov)), rtol=RTOL)


def test_uniform_sigma_keeps_estimates_and_scales_sigma_hat(quad, quad_data):
    s, v, data = quad_data
    r1 = mechcal.calibrate(quad, data)
    for sigma in (0.05, 2.0):
        r = mechcal.calibrate(quad, data, sigma={"v": sigma})
        np.testing.assert_allclose(r.d, r1.d, rtol=RTOL)
        # std_error uses the a-posteriori s^2 of the whitened residuals: unchanged.
        np.testing.assert_allclose(r.std_error, r1.std_error, rtol=1e-9)
        assert r.sigma_hat == pytest.approx(r1.sigma_hat / sigma, rel=1e-9)
        # residuals stay in data units
        np.testing.assert_allclose(r.residual, r1.residual, rtol=0, atol=1e-12)


def test_channel_sigma_gives_weighted_least_squares(two, two_data):
    S, V, data = two_data
    sx, sy = 0.01, 0.2
    X, y = two_channel_system(S, V, 1 / sx, 1 / sy)
    d_w, cov_w, s2_w = lstsq_with_errors(X, y)
    d_u = lstsq_with_errors(*two_channel_system(S, V))[0]
    assert abs(d_w[1] - d_u[1]) > 1e-4                    # the weights make a difference
    r = mechcal.calibrate(two, data, sigma={"x": sx, "y": sy})
    np.testing.assert_allclose(r.d, d_w, rtol=RTOL)
    np.testing.assert_allclose(r.std_error, np.sqrt(np.diag(cov_w)), rtol=1e-9)
    assert r.sigma_hat == pytest.approx(np.sqrt(s2_w), rel=1e-9)
    r_u = mechcal.calibrate(two, data)
    np.testing.assert_allclose(r_u.d, d_u, rtol=RTOL)
    # Only the ratio of the sigmas matters for d (and, a posteriori, for std_error).
    r_k = mechcal.calibrate(two, data, sigma={"x": 10 * sx, "y": 10 * sy})
    np.testing.assert_allclose(r_k.d, r.d, rtol=RTOL)
    np.testing.assert_allclose(r_k.std_error, r.std_error, rtol=1e-9)


def test_implicit_form_is_whitened_like_explicit(two, two_data):
    """2 (x - a - b s) = 0 with sigma_x is whitened by its covariance 4 sigma_x^2."""
    S, V, data = two_data
    imp = build(TwoChannelImplicit, dict(a=0.0, b=1.0, c=0.0))
    assert not imp.explicit and two.explicit
    data_i = from_arrays(imp, S, V)
    for sigma in (None, {"x": 0.01, "y": 0.2}):
        r_e = mechcal.calibrate(two, data, sigma=sigma)
        r_i = mechcal.calibrate(imp, data_i, sigma=sigma)
        np.testing.assert_allclose(r_i.d, r_e.d, rtol=RTOL)
        np.testing.assert_allclose(r_i.std_error, r_e.std_error, rtol=1e-9)


def test_input_sigma_gives_effective_variance_weights(two, two_data):
    """sigma on an input: cov(f_x) = sigma_x^2 + b^2 sigma_s^2, evaluated at the solution."""
    S, V, data = two_data
    sx, sy, ss, st = 0.01, 0.2, 0.004, 0.0
    r = mechcal.calibrate(two, data, sigma={"x": sx, "y": sy, "s": ss, "t": st},
                          ftol=0.0, xtol=1e-15, max_iterations=50)
    b = r.d[1]
    wx = 1.0 / np.sqrt(sx**2 + b**2 * ss**2)
    wy = 1.0 / np.sqrt(sy**2 + b**2 * st**2)
    d_w, cov_w, _ = lstsq_with_errors(*two_channel_system(S, V, wx, wy))
    np.testing.assert_allclose(r.d, d_w, rtol=1e-9)
    np.testing.assert_allclose(r.std_error, np.sqrt(np.diag(cov_w)), rtol=1e-8)
    r_plain = mechcal.calibrate(two, data, sigma={"x": sx, "y": sy})
    assert abs(r_plain.d[1] - r.d[1]) > 1e-6              # the input noise did change the weights


# --------------------------------------------------------------------------- subsets
def test_fixed_and_free_subsets(quad, quad_data):
    s, v, data = quad_data
    a0, b0, c0 = quad.nominal
    # fix c: fit a, b to v - c0 s^2
    X = design_matrix(s)
    d_ab, cov_ab, _ = lstsq_with_errors(X[:, :2], v - c0 * s**2)
    for kw in ({"fixed": ["c"]}, {"free": ["a", "b"]}, {"free": ["a", "b", "c"], "fixed": ["c"]}):
        r = mechcal.calibrate(quad, data, **kw)
        assert list(r.free) == [True, True, False]
        np.testing.assert_allclose(r.d[:2], d_ab, rtol=RTOL)
        assert r.d[2] == c0
        np.testing.assert_allclose(r.std_error[:2], np.sqrt(np.diag(cov_ab)), rtol=RTOL)
        assert r.std_error[2] == 0 and r.std_error_note[2] == "fixed"
        assert r.rank == 2 and r.dof == s.size - 2
        assert (r.covariance[2] == 0).all() and (r.covariance[:, 2] == 0).all()
    # only c free
    d_c, cov_c, _ = lstsq_with_errors(X[:, 2:], v - a0 - b0 * s)
    r = mechcal.calibrate(quad, data, free=["c"])
    assert r.d[0] == a0 and r.d[1] == b0
    assert r.d[2] == pytest.approx(d_c[0], rel=RTOL)
    assert r.std_error[2] == pytest.approx(np.sqrt(cov_c[0, 0]), rel=RTOL)


def test_bad_subsets_are_user_errors(quad, quad_data):
    data = quad_data[2]
    with pytest.raises(mechcal.UserError, match="unknown parameter 'd'"):
        mechcal.calibrate(quad, data, fixed=["d"])
    with pytest.raises(mechcal.UserError, match="no parameter is free"):
        mechcal.calibrate(quad, data, fixed=["a", "b", "c"])


# --------------------------------------------------------------------------- chunking
def _same_result(r1, r2, scale, rtol_se=1e-12):
    """Identical to 1e-12 of ``scale`` (the size of the coordinates), ranks and stops equal."""
    atol = 1e-12 * scale
    np.testing.assert_allclose(r2.d, r1.d, rtol=0, atol=atol)
    np.testing.assert_allclose(r2.residual, r1.residual, rtol=0, atol=atol)
    np.testing.assert_allclose(r2.residual_rms, r1.residual_rms, rtol=0, atol=atol)
    np.testing.assert_allclose(r2.std_error, r1.std_error, rtol=rtol_se, atol=0)
    np.testing.assert_allclose(r2.covariance, r1.covariance, rtol=0,
                               atol=rtol_se * np.abs(r1.covariance).max())
    assert r2.rank == r1.rank and r2.n_iterations == r1.n_iterations and r2.status == r1.status


def test_chunking_is_exact_linear(quad, quad_data):
    data = quad_data[2]
    one = mechcal.calibrate(quad, data)
    for k in (7, 1, 40):
        _same_result(one, mechcal.calibrate(quad, data, chunk_size=k), scale=10.0)


def test_chunking_is_exact_trijoint(trijoint, plate):
    """99 poses in 14 chunks of 7 and one of 1 give the one-chunk result.

    d, residuals and their RMS agree to 1e-12 of the coordinates (2100 mm:
    2e-9 mm; the residuals, ~2 um, are differences of ~1000 mm numbers, so
    1e-12 of themselves is below rounding).  The standard errors of the two
    weak combinations are 1/sigma_min of the scaled J (cond 1.6e3): a QR
    accumulated in another order moves them by about cond * eps * (number of
    chunks), measured 2e-12, so they are held to 1e-10.
    """
    sim = mechcal.simulate(trijoint, plate, noise=0.002, machine_seed=3, seed=4)
    one = mechcal.calibrate(trijoint, sim.data)
    for k in (7, 1, 98):
        _same_result(one, mechcal.calibrate(trijoint, sim.data, chunk_size=k),
                     scale=np.abs(one.d).max(), rtol_se=1e-10)


# --------------------------------------------------------------------------- Trijoint
@pytest.mark.parametrize("machine_seed", [1, 2, 3])
def test_trijoint_converges_from_nominal(trijoint, plate, machine_seed):
    sim = mechcal.simulate(trijoint, plate, noise=0.002, machine_seed=machine_seed, seed=9)
    with warnings.catch_warnings():
        warnings.simplefilter("error", mechcal.RankDeficiencyWarning)
        r = mechcal.calibrate(trijoint, sim.data)
    assert r.success, r.message
    assert r.n_iterations <= 5
    assert r.residual_rms[0] > 0.2                        # nominal is off by ~mm
    assert r.residual_rms[-1] == pytest.approx(0.002, rel=0.15)
    assert np.all(np.diff(r.residual_rms) <= 0)           # accepted steps never increase it
    assert r.rank == 10


def test_trijoint_noise_free_recovers_truth(trijoint, plate):
    sim = mechcal.simulate(trijoint, plate, noise=0.0, machine_seed=5)
    r = mechcal.calibrate(trijoint, sim.data)
    assert r.success
    err = r.d - sim.d_true
    kinds = np.array(trijoint.parameter_kinds)
    assert np.abs(err[kinds == "length"]).max() < 1e-7     # mm
    assert np.abs(err[kinds == "angle"]).max() < 1e-10     # rad
    assert r.residual_rms[-1] < 1e-9


def test_trijoint_calibrability_matches_design_notes(trijoint, plate):
    """docs/method.md, "Calibrability": cond(J^T J) ~2e6 in m, ~4e11 in mm, ~2.5e6 with normalised columns."""
    sim = mechcal.simulate(trijoint, plate, noise=0.002, machine_seed=1, seed=2)
    c = mechcal.calibrate(trijoint, sim.data).calibrability
    assert 1e6 < c["si"] < 4e6
    assert 2e11 < c["own_units"] < 8e11
    assert 1.25e6 < c["scaled"] < 5e6


def test_a_restricted_linearisation_keeps_a_robust_cost():
    """restrict() of a robust linearisation: its cost is the loss's, not the rss put back."""
    from mechcal.core.linearization import Linearization, restrict

    R = np.triu(np.arange(1.0, 10.0).reshape(3, 3)) + 3 * np.eye(3)
    lin = Linearization(R, np.array([1.0, 2.0, 3.0]), rss=14.0, rms=0.5, max_abs=1.0, cost=9.5)
    sub = restrict(lin, [0, 2])
    assert sub.cost == 9.5 and sub.rss == 14.0
    assert restrict(Linearization(R, lin.qtf, 14.0, 0.5, 1.0), [1]).cost == 14.0   # least squares
