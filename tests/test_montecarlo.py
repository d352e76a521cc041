"""Batched Monte Carlo (``mechcal.core.montecarlo``, ``mechcal.results.montecarlo``).

* Every draw's solution is the one ``mechcal.calibrate`` finds on the same
  noisy data (1e-9 relative), with the same standard errors, iterations,
  status and rank: the population route (explicit, exact inputs), the
  per-draw route (uncertain inputs, implicit constraints), fixed parameters,
  rank deficiency and steps that leave the domain.
* The same seed gives the same draws and results, whatever the chunking or the number of draws.
* On a model linear in the parameters the exact answer is known: the
  estimates are normal with covariance ``sigma² (XᵀX)⁻¹`` and the reported
  interval covers with probability ``P(|t_dof| <= 1.96)``.
* Bad input is a UserError naming the keyword.
"""

from __future__ import annotations

import io
import warnings

import numpy as np
import pytest
from scipy import stats
from scipy.special import gammaln

import mechcal
from mechcal.core import montecarlo as core_mc
from mechcal.core.batch_gauss_newton import FAILED, decide_ranks
from mechcal.core.data import from_arrays
from mechcal.core.design import Design
from mechcal.core.mechanism import Mechanism
from mechcal.core.rank import decide_rank
from mechcal.errors import UserError
from mechcal.results.montecarlo import monte_carlo

SIGMA = {"xV": 0.002, "yV": 0.002}


class Quadratic(Mechanism):
    """``v = a + b s + c s²``: linear in the parameters (the exact answer is known)."""

    name = "test_mc_quadratic"
    parameters = {"a": "length", "b": "length", "c": "length"}
    inputs = {"s": "length"}
    outputs = {"v": "length"}
    explicit = True

    def evaluate(self, d, S, V):
        a, b, c = (np.asarray(d, float)[..., k, None] for k in range(3))
        s = S[:, 0]
        f = (V[:, 0] - (a + b * s + c * s * s))[..., None]
        Jd = np.empty(f.shape + (3,))
        Jd[..., 0, 0], Jd[..., 0, 1], Jd[..., 0, 2] = -1.0, -s, -s * s
        Js = -(b + 2 * c * s)[..., None, None]
        return f, Jd, Js, np.ones(f.shape + (1,))


class ImplicitQuadratic(Quadratic):
    """The same model as an implicit constraint (the per-draw route, forward kinematics by Newton)."""

    name = "test_mc_quadratic_implicit"
    explicit = False


class Bounded(Quadratic):
    """Poses leave the domain where ``a > 1``: steps there are halved, or the fit fails."""

    name = "test_mc_bounded"

    def outside_domain(self, d, S, V):
        a = np.asarray(d, float)[..., 0, None]
        return np.broadcast_to(a > 1.0, np.broadcast_shapes(a.shape, (S.shape[0],)))


class SumOnly(Quadratic):
    """``v = (a + b) + c s``: only ``a + b`` is determined (rank 2 of 3)."""

    name = "test_mc_sum"

    def evaluate(self, d, S, V):
        a, b, c = (np.asarray(d, float)[..., k, None] for k in range(3))
        s = S[:, 0]
        f = (V[:, 0] - (a + b + c * s))[..., None]
        Jd = np.empty(f.shape + (3,))
        Jd[..., 0, 0], Jd[..., 0, 1], Jd[..., 0, 2] = -1.0, -1.0, -s
        return f, Jd, -(c + 0 * s)[..., None, None], np.ones(f.shape + (1,))


def toy(cls, n=8, truth=(0.3, -1.2, 0.8)):
    mech = cls(Design(nominal={"a": 0.5, "b": -1.0, "c": 1.0}))
    S = np.linspace(-1.0, 1.0, n)[:, None]
    a, b, c = truth
    return mech, from_arrays(mech, S, a + b * S + c * S**2)


def quiet(fn, *args, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")      # FitWarning of single draws, RankDeficiencyWarning
        return fn(*args, **kw)


def assert_same_as_calibrate(mech, mc, sigma, **kw):
    """Every draw as ``mechcal.calibrate`` of that draw's data: the same d, errors, status, rank."""
    free = [n for n, f in zip(mech.parameter_names, mc.reference.free) if f]
    for k in range(len(mc.d)):
        try:
            r = quiet(mechcal.calibrate, mech, mc.draws.measurements(k), sigma=sigma, free=free, **kw)
        except UserError:           # the single fit fails (a step left the domain): so does the draw
            assert mc.status[k] == FAILED and np.isnan(mc.d[k]).all()
            continue
        np.testing.assert_allclose(mc.d[k], r.d, rtol=1e-9, atol=0)
        np.testing.assert_array_equal(np.isnan(mc.std_error[k]), np.isnan(r.std_error))
        np.testing.assert_allclose(mc.std_error[k], r.std_error, rtol=1e-6, atol=0)
        assert (mc.status[k], mc.n_iterations[k], mc.rank[k]) == (int(r.status), r.n_iterations, r.rank)
        assert mc.sigma_hat[k] == pytest.approx(r.sigma_hat, rel=1e-9)


# ----------------------------------------------------------------------------- same as calibrate
@pytest.fixture(scope="module")
def example(trijoint):
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "examples" / "trijoint_900h" / "calibration.csv"
    return trijoint, mechcal.read_measurements(path, trijoint)


def test_population_route_matches_calibrate(example):
    mech, data = example
    mc = core_mc.monte_carlo(mech, data, 40, sigma=SIGMA, seed=3)
    assert (mc.status > 0).all() and not mc.rank_deficient.any()
    assert_same_as_calibrate(mech, mc, SIGMA)


@pytest.mark.parametrize("case", ["fixed", "input noise", "start values"])
def test_other_routes_match_calibrate(example, case):
    mech, data = example
    kw, sigma = {}, dict(SIGMA)
    if case == "fixed":
        kw["fixed"] = ["y4V", "beta5"]
    elif case == "input noise":          # uncertain inputs: every draw linearised by its own problem
        sigma.update(s12=0.001, s15=0.001)
    else:
        kw["d0"] = mech.nominal + 0.01
    mc = core_mc.monte_carlo(mech, data, 8, sigma=sigma, seed=5, **kw)
    if case == "input noise":
        assert not np.array_equal(mc.draws.measurements(0).S, data.S)
    assert_same_as_calibrate(mech, mc, sigma, **{k: v for k, v in kw.items() if k != "fixed"})


def test_implicit_route_matches_calibrate():
    mech, data = toy(ImplicitQuadratic)
    mc = core_mc.monte_carlo(mech, data, 15, sigma={"v": 0.05}, seed=2)
    assert_same_as_calibrate(mech, mc, {"v": 0.05})


def test_rank_deficient_matches_calibrate():
    mech, data = toy(SumOnly, truth=(0.3, -1.2, 0.8))
    mc = quiet(core_mc.monte_carlo, mech, data, 15, sigma={"v": 0.05}, seed=2)
    assert mc.reference.rank == 2 and (mc.rank == 2).all() and not mc.rank_deficient.any()
    assert np.isnan(mc.std_error[:, :2]).all() and np.isfinite(mc.std_error[:, 2]).all()
    assert_same_as_calibrate(mech, mc, {"v": 0.05})


def test_steps_leaving_the_domain_match_calibrate():
    """Truth just inside the bound: many draws' least-squares optimum lies outside it."""
    mech, data = toy(Bounded, truth=(0.99, -1.2, 0.8))
    mc = core_mc.monte_carlo(mech, data, 30, sigma={"v": 0.05}, seed=4)
    assert (np.nan_to_num(mc.d[:, 0]) <= 1.0).all()
    assert len(set(mc.status.tolist())) > 1          # some converge freely, some stop at the bound
    assert_same_as_calibrate(mech, mc, {"v": 0.05})


def test_decide_ranks_is_decide_rank():
    rng = np.random.default_rng(0)
    for _ in range(300):
        k = int(rng.integers(1, 7))
        sigma = np.sort(10.0 ** rng.uniform(-16, 0, k))[::-1]
        if k > 2 and rng.random() < 0.5:              # a gap of 1e6 and more below WEAK
            cut = int(rng.integers(1, k))
            sigma[cut:] *= 10.0 ** -rng.uniform(6, 12)
        if rng.random() < 0.1:
            sigma[:] = 0.0
        rcond = float(rng.choice([0.0, 1e-10, 1e-6]))
        cap = None if rng.random() < 0.5 else int(rng.integers(0, k + 1))
        assert decide_ranks(sigma[None], rcond, cap)[0] == decide_rank(sigma, rcond, cap).rank


# ----------------------------------------------------------------------------- seeds and chunks
def test_same_seed_same_draws_whatever_the_chunking(example):
    mech, data = example
    a = core_mc.monte_carlo(mech, data, 25, sigma=SIGMA, seed=11)
    b = core_mc.monte_carlo(mech, data, 25, sigma=SIGMA, seed=11, chunk_size=7)
    c = core_mc.monte_carlo(mech, data, 10, sigma=SIGMA, seed=11, chunk_size=3)
    other = core_mc.monte_carlo(mech, data, 10, sigma=SIGMA, seed=12)
    # Bitwise: every product is taken draw by draw (a matrix product's rounding may depend on its rows).
    np.testing.assert_array_equal(b.d, a.d)
    np.testing.assert_array_equal(b.std_error, a.std_error)
    np.testing.assert_array_equal(c.d, a.d[:10])                       # draw k is draw k
    np.testing.assert_array_equal(a.draws.measurements(4).V, c.draws.measurements(4).V)
    assert not np.allclose(other.d, a.d[:10], rtol=1e-9, atol=0)
    noise = a.draws.measurements(0).V - a.draws.V
    assert noise.std() == pytest.approx(0.002, rel=0.25)              # the stated sigma, in mm


# ----------------------------------------------------------------------------- the exact answer
def test_linear_model_exact_distribution_and_coverage():
    """Estimates ~ N(d_true, sigma² (XᵀX)⁻¹); |d - d_true| / se ~ |t_5| (8 poses, 3 parameters)."""
    truth = np.array([0.25, -1.1, 0.7])
    mech, data = toy(Quadratic, truth=(0.3, -1.2, 0.8))     # the data's values are not the truth
    draws, sigma = 4000, 0.1
    mc = core_mc.monte_carlo(mech, data, draws, sigma={"v": sigma}, seed=7, d_true=truth)
    s = data.S[:, 0]
    X = np.column_stack([np.ones_like(s), s, s * s])
    exact_sd = sigma * np.sqrt(np.diag(np.linalg.inv(X.T @ X)))
    dof = data.n - 3
    summary = mc.summary()
    assert mc.truth == "given" and (mc.status > 0).all()
    np.testing.assert_allclose(summary["spread"], exact_sd, rtol=0.05)
    assert (np.abs(summary["bias"]) < 4 * exact_sd / np.sqrt(draws)).all()
    c4 = np.sqrt(2.0 / dof) * np.exp(gammaln((dof + 1) / 2) - gammaln(dof / 2))   # E[s] / sigma
    np.testing.assert_allclose(summary["mean_std_error"], c4 * exact_sd, rtol=0.02)
    p = 2 * stats.t.cdf(core_mc.Z95, dof) - 1           # 0.893: not 0.95, s² is estimated
    tol = 4.5 * np.sqrt(p * (1 - p) / draws)
    assert (np.abs(summary["coverage"] - p) < tol).all(), (summary["coverage"], p)


# ----------------------------------------------------------------------------- the dataset
def test_dataset(example):
    mech, data = example
    ds = quiet(monte_carlo, mech, data, 12, sigma=SIGMA, seed=3)
    mc = core_mc.monte_carlo(mech, data, 12, sigma=SIGMA, seed=3)
    assert ds["d"].dims == ("draw", "parameter") and ds.sizes == {"draw": 12, "parameter": 10}
    np.testing.assert_array_equal(ds["d"].values, mc.d)
    np.testing.assert_array_equal(ds["d_reference"].values, mc.reference.d)
    np.testing.assert_array_equal(ds["d_true"].values, mc.reference.d)       # the default truth
    for name in ("mean", "spread", "bias", "mean_std_error", "coverage"):
        np.testing.assert_array_equal(ds[name].values, mc.summary()[name])
    assert ds.attrs["truth"] == "reference" and ds.attrs["draws"] == 12 and ds.attrs["seed"] == 3
    assert ds.attrs["coverage_mean"] == pytest.approx(np.mean(ds["coverage"].values))
    assert list(ds["unit"].values[:4]) == ["mm"] * 4 and ds["unit"].values[4] == "rad"
    back = io.BytesIO(ds.to_netcdf(engine="h5netcdf"))
    import xarray as xr

    np.testing.assert_array_equal(xr.open_dataset(back, engine="h5netcdf")["d"].values, mc.d)


# ----------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("kw, key", [
    ({"draws": 0}, "draws"), ({"draws": -3}, "draws"), ({"draws": core_mc.MAX_DRAWS + 1}, "draws"),
    ({"draws": 2.5}, "draws"), ({"draws": True}, "draws"),
    ({"free": ["l3", "l5"]}, "free"), ({"fixed": ["nope"]}, "fixed"),
    ({"sigma": None}, "sigma"), ({"sigma": {"xV": 0.002}}, "sigma"), ({"sigma": {"xV": 0.002, "yV": -1.0}},
                                                                      "sigma.yV"),
    ({"sigma": {**SIGMA, "zV": 1.0}}, "sigma.zV"), ({"seed": -1}, "seed"), ({"chunk_size": 0}, "chunk_size"),
    ({"d_true": [1.0, 2.0]}, "d_true"), ({"max_iterations": 0}, "max_iterations"),
    ({"scaling": "rows"}, "scaling"),
])
def test_bad_input(example, kw, key):
    mech, data = example
    args = {"draws": 5, "sigma": SIGMA, **kw}
    with pytest.raises(UserError) as exc:
        monte_carlo(mech, data, **args)
    assert exc.value.key == key, str(exc.value)


def test_self_calibration_data_refused(example):
    import dataclasses

    mech, data = example
    with pytest.raises(UserError, match="self-calibration"):
        monte_carlo(mech, dataclasses.replace(data, unmeasured=("xV",)), 5, sigma=SIGMA)


# ----------------------------------------------------------------------------- one set of rules
def test_robust_loss_matches_calibrate(example):
    """A robust loss in the batch: each draw's reweighted passes with its own scale, as calibrate's."""
    from mechcal.core.solver import SolverOptions

    mech, data = example
    mc = core_mc.monte_carlo(mech, data, 12, sigma=SIGMA, seed=5, options=SolverOptions(loss="huber"))
    assert (mc.status > 0).all()
    assert mc.reference.loss.name == "huber"
    assert_same_as_calibrate(mech, mc, SIGMA, loss="huber")


def test_damped_draws_match_calibrate():
    """Draws that need damped steps from a far start take the single solver's trials."""
    from test_step_control import Growth, growth_data

    mech = Growth(Growth.default_design())
    data = growth_data(mech)
    sigma = {"x": 0.01}
    mc = quiet(core_mc.monte_carlo, mech, data, 8, sigma=sigma, seed=2)
    assert (mc.status > 0).all() and (mc.n_iterations > 5).all()
    assert_same_as_calibrate(mech, mc, sigma)
