"""Step control: the undamped step first, damping only after it fails; failures named by their cause."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import mechcal
from mechcal.core import step_control as sc
from mechcal.core.data import from_arrays
from mechcal.core.problem import CalibrationProblem
from mechcal.core.solver import Status, gauss_newton
from mechcal.plugin import Mechanism, load_design


class Growth(Mechanism):
    """``x = a exp(b s)``: strongly nonlinear in ``b``; from ``b = 0.1`` toward 1.5 the first
    Gauss-Newton step raises the cost a thousandfold (the undamped solver stopped there)."""

    name = "growth_test"
    parameters = {"a": "length", "b": "angle"}
    inputs = {"s": "angle"}
    outputs = {"x": "length"}
    explicit = True
    wrong_jacobian = False

    @classmethod
    def default_design(cls):
        return load_design({"nominal": {"a": 1.0, "b": 0.1}}, cls)

    def evaluate(self, d, S, V):
        a, b = d[..., 0, None], d[..., 1, None]
        s = S[:, 0]
        e = np.exp(b * s)
        f = (V[:, 0] - a * e)[..., None]
        db = -a * s * e * (-1.0 if self.wrong_jacobian else 1.0)
        dd = np.stack([-e, db], axis=-1)[..., None, :]
        return f, dd, (-a * b * e)[..., None, None], np.ones(f.shape + (1,))


def growth_data(m, truth=(2.0, 1.5), n=30, seed=0):
    rng = np.random.default_rng(seed)
    S = np.linspace(0, 3, n)[:, None]
    V = truth[0] * np.exp(truth[1] * S) + rng.normal(0, 0.01, S.shape)
    return from_arrays(m, S, V)


@pytest.fixture(scope="module")
def trijoint_data(trijoint):
    from pathlib import Path

    return mechcal.read_measurements(Path(__file__).parent.parent / "examples/trijoint_900h/calibration.csv",
                                     trijoint)


@pytest.fixture(scope="module")
def growth():
    m = Growth(Growth.default_design())
    return m, growth_data(m)


def _quiet(fn, *args, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fn(*args, **kw)


@pytest.mark.parametrize("step_control", ["lm", "dogleg"])
def test_a_far_start_converges_where_the_first_step_raises_the_cost(growth, step_control):
    m, data = growth
    problem = CalibrationProblem(m, data, np.ones(2, bool), {"x": 0.01})
    lin = problem.linearize(m.nominal)
    trial = problem.linearize(m.nominal + _gauss_newton_step(problem, m.nominal))
    assert trial.cost > 100 * lin.cost            # undamped, the first step is far worse
    r = _quiet(mechcal.calibrate, m, data, sigma={"x": 0.01}, step_control=step_control)
    assert r.success and r.verdict.code == "explains"
    np.testing.assert_allclose(r.d, [2.0, 1.5], atol=5 * r.std_error.max())
    damping = np.array([it.damping for it in r.history])
    assert (damping[1:] > 0).any() and damping[0] == 0
    # Convergence is decided on undamped steps: the last step is Gauss-Newton's.
    assert damping[-1] == 0
    costs = [it.lin.cost for it in r.history]
    assert all(b <= a for a, b in zip(costs, costs[1:]))     # every accepted step lowers the cost
    assert r.dataset["damping"].values.tolist() == damping.tolist()


def _gauss_newton_step(problem, d):
    from mechcal.core.decomposition import decompose

    return decompose(problem.linearize(d), 1e-10).step()


def test_undamped_steps_that_lower_the_cost_are_taken_unchanged(trijoint, trijoint_data):
    """The Trijoint from its design: every Gauss-Newton step lowers the cost, so both step
    controls give identical iterates (no damping ever)."""
    a = mechcal.calibrate(trijoint, trijoint_data, sigma={"xV": 0.002, "yV": 0.002}, step_control="lm")
    b = mechcal.calibrate(trijoint, trijoint_data, sigma={"xV": 0.002, "yV": 0.002}, step_control="dogleg")
    assert all(it.damping == 0 for it in a.history)
    assert np.array_equal(a.d_history, b.d_history) and a.status == b.status


def test_undamped_iterates_match_plain_gauss_newton(trijoint, trijoint_data):
    """An independent plain Gauss-Newton (numpy lstsq on the whitened system) reaches the same iterates."""
    sigma = {"xV": 0.002, "yV": 0.002}
    r = mechcal.calibrate(trijoint, trijoint_data, sigma=sigma)
    d = trijoint.nominal.copy()
    for it in r.history[1:]:
        f, J = trijoint.f_and_df_dd(d, trijoint_data.S, trijoint_data.V)
        f, J = f.ravel() / 0.002, J.reshape(-1, d.size) / 0.002
        scale = 1 / np.linalg.norm(J, axis=0)
        d = d + scale * np.linalg.lstsq(J * scale, -f, rcond=None)[0]
        np.testing.assert_allclose(it.d, d, rtol=1e-9, atol=1e-9)


def test_a_wrong_jacobian_is_no_descent_not_a_data_problem():
    m = Growth(Growth.default_design())
    m.wrong_jacobian = True
    data = growth_data(m)
    r = _quiet(mechcal.calibrate, m, data, sigma={"x": 0.01})
    assert r.status == Status.NO_DESCENT and not r.success
    text = r.verdict.text()
    assert "did not converge from the design values" in text and "no descent found" in text
    assert "worst poses" not in text
    assert r.dataset.attrs["status"] == 5


def test_damping_limit_without_xtol():
    m = Growth(Growth.default_design())
    m.wrong_jacobian = True
    r = _quiet(mechcal.calibrate, m, growth_data(m), sigma={"x": 0.01}, xtol=0.0)
    assert r.status == Status.DAMPING_LIMIT
    assert "damping reached its limit" in r.verdict.text()


def test_iteration_limit_names_the_solver_and_says_what_to_try(growth):
    m, data = growth
    r = _quiet(mechcal.calibrate, m, data, sigma={"x": 0.01}, max_iterations=2)
    assert r.status == Status.MAX_ITERATIONS
    reason = r.verdict.reasons[0]
    assert reason.startswith("the solver did not converge from the design values")
    assert "the cost (whitened sum of squares) fell by" in reason and "fewer free parameters" in reason
    assert "worst poses" not in r.verdict.text()


def test_the_problem_never_changes_under_its_caller(growth):
    m, data = growth
    problem = CalibrationProblem(m, data, np.ones(2, bool), {"x": 0.01})
    before = {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in vars(problem).items()
              if k not in ("_work", "_rss_floor")}
    state = problem.new_state()
    gauss_newton(problem, m.nominal, state=state)
    fixed = problem.with_free(np.array([True, False]))
    for k, v in before.items():
        now = vars(problem)[k]
        assert (np.array_equal(now, v) if isinstance(v, np.ndarray) else now == v or now is v), k
    assert fixed.free.tolist() == [True, False] and problem.free.tolist() == [True, True]
    with pytest.raises(ValueError):
        problem.free[0] = False                       # read-only


def test_rules_are_array_functions_over_a_batch():
    s = np.array([[4.0, 1.0, 1e-3], [2.0, 0.5, 0.0]])
    h = np.array([[1.0, -2.0, 0.3], [0.5, 0.1, 0.0]])
    keep = np.array([[True, True, True], [True, True, False]])
    gn = sc.gauss_newton_step(s, h, keep)
    np.testing.assert_allclose(gn, [[-0.25, 2.0, -300.0], [-0.25, -0.2, 0.0]])
    # The predicted decrease of Gauss-Newton is h²/s summed; damping lowers it; the dogleg
    # inside a large radius is Gauss-Newton.
    pred = sc.predicted_decrease(s, h, gn)
    np.testing.assert_allclose(pred, (np.where(keep, h**2 / np.where(s > 0, s, 1), 0)).sum(axis=1))
    lm = sc.lm_step(s, h, keep, np.array([1.0, 1.0]))
    assert (sc.predicted_decrease(s, h, lm) < pred).all()
    np.testing.assert_allclose(sc.dogleg_step(s, h, keep, np.array([1e9, 1e9])), gn)
    short = sc.dogleg_step(s, h, keep, np.array([0.1, 0.1]))
    np.testing.assert_allclose(sc.step_norm(short), [0.1, 0.1])
    assert (sc.predicted_decrease(s, h, short) > 0).all()
    # A rejected trial multiplies λ by ν and doubles ν (Nielsen); an accepted one shrinks λ.
    damping = sc.Damping.start("lm", 2)
    damping.engage(s, h, keep)
    lam = damping.value.copy()
    damping.update(np.array([False, True]), np.array([-1.0, 1.0]), np.array([1.0, 1.0]))
    np.testing.assert_allclose(damping.value, [2 * lam[0], lam[1] / 3])
    np.testing.assert_array_equal(damping.nu, [4.0, 2.0])


def test_robust_loss_and_unmeasured_outputs_go_through_the_same_step_control(growth):
    m, data = growth
    r = _quiet(mechcal.calibrate, m, data, sigma={"x": 0.01}, loss="huber")
    assert r.success and any(it.damping > 0 for it in r.history)
    np.testing.assert_allclose(r.d, [2.0, 1.5], atol=5 * np.nanmax(r.std_error))
