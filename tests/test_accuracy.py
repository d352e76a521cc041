"""Statistical accuracy of Trijoint 900H calibration on simulated pin-plate data.

The simulated machine is the design plus manufacturing errors (0.2-1 mm,
0.2-0.5 mrad); the 99 pins are probed with 2 um (1 sigma) noise per axis.
The model is exact, so least squares must be unbiased, its reported standard
errors must describe the real scatter, and the calibrated model must position
the real machine to well under 1 um RMS.
"""

from __future__ import annotations

import numpy as np
import pytest

import mechcal
from mechcal.simulation import grid

NOISE = 0.002                 # mm
MACHINE_SEEDS = (1, 2, 3, 4, 5)


@pytest.fixture(scope="module")
def dense_targets(trijoint):
    """50 x 50 grid over the plate (1100 x 900 mm), shrunk by 1 %."""
    return grid(trijoint, (50, 50), (-544.5, 544.5), (-445.5, 445.5))


@pytest.fixture(scope="module")
def campaigns(trijoint, plate):
    """One simulated campaign and its calibration for each machine seed."""
    out = {}
    for ms in MACHINE_SEEDS:
        sim = mechcal.simulate(trijoint, plate, noise=NOISE, machine_seed=ms, seed=100 + ms)
        out[ms] = (sim, mechcal.calibrate(trijoint, sim.data))
    return out


@pytest.mark.parametrize("ms", MACHINE_SEEDS)
def test_parameters_within_four_standard_errors(campaigns, ms):
    sim, r = campaigns[ms]
    assert r.success, r.message
    assert r.rank == 10 and not r.null_space
    assert np.isfinite(r.std_error).all() and (r.std_error > 0).all()
    # The errors to find are much larger than the standard errors: the test has teeth.
    assert (np.abs(sim.d_true - r.d_nominal) > 4 * r.std_error).sum() >= 8
    z = (r.d - sim.d_true) / r.std_error
    worst = int(np.argmax(np.abs(z)))
    assert np.abs(z).max() < 4.0, (f"{r.parameter_names[worst]} is {z[worst]:+.1f} standard "
                                   f"errors from the truth")


@pytest.mark.parametrize("ms", MACHINE_SEEDS)
def test_residual_rms_matches_noise(campaigns, ms):
    _, r = campaigns[ms]
    n_eq = r.residual.size
    assert r.residual.shape == (99, 2)
    rms = float(np.sqrt(np.mean(r.residual**2)))
    assert rms == pytest.approx(r.residual_rms[-1], rel=1e-9)
    assert rms == pytest.approx(NOISE, rel=0.15)
    # sigma_hat is the unbiased estimate: RMS * sqrt(N / (N - p)).
    assert r.dof == n_eq - 10
    assert r.sigma_hat == pytest.approx(rms * np.sqrt(n_eq / r.dof), rel=1e-9)
    assert r.sigma_hat == pytest.approx(NOISE, rel=0.15)
    assert r.residual_rms[0] > 100 * NOISE          # the nominal model was far off


@pytest.mark.parametrize("ms", MACHINE_SEEDS)
def test_positioning_error_below_one_micron(trijoint, campaigns, dense_targets, ms):
    sim, r = campaigns[ms]
    S = trijoint.inverse(r.d, dense_targets)          # command the calibrated model
    reached = trijoint.forward(sim.d_true, S)         # the true machine goes there
    err = reached - dense_targets
    rms = float(np.sqrt(np.mean(err**2)))
    assert rms < 0.001, f"positioning RMS {rms * 1e3:.2f} um"
    # Without calibration the same machine is off by far more.
    S0 = trijoint.inverse(trijoint.nominal, dense_targets)
    rms0 = float(np.sqrt(np.mean((trijoint.forward(sim.d_true, S0) - dense_targets) ** 2)))
    assert rms0 > 0.1


@pytest.mark.slow
def test_monte_carlo_standard_errors(trijoint, plate):
    """One machine, 400 noise draws: the scatter of the estimates is what std_error says.

    With 400 draws the sample standard deviation is good to about 3.5 %
    (1 / sqrt(2 N)), so the 15 % tolerance is about 4 of its own sigmas.
    """
    n_draws = 400
    truth = mechcal.simulate(trijoint, plate, machine_seed=42).d_true
    est, se = [], []
    for k in range(n_draws):
        sim = mechcal.simulate(trijoint, plate, noise=NOISE, machine_seed=42, seed=1000 + k)
        np.testing.assert_array_equal(sim.d_true, truth)
        r = mechcal.calibrate(trijoint, sim.data)
        assert r.success
        est.append(r.d)
        se.append(r.std_error)
    est, se = np.array(est), np.array(se)
    empirical = est.std(axis=0, ddof=1)
    names = trijoint.parameter_names
    for label, reported in (("mean std_error", se.mean(axis=0)), ("first draw", se[0])):
        ratio = empirical / reported
        bad = np.flatnonzero(np.abs(ratio - 1) > 0.15)
        assert not bad.size, f"{label}: empirical/reported std " + ", ".join(
            f"{names[j]} {ratio[j]:.3f}" for j in bad)
    # Unbiased: the mean estimate is within 4 standard errors of the mean of the truth.
    z = (est.mean(axis=0) - truth) / (empirical / np.sqrt(n_draws))
    assert np.abs(z).max() < 4.0, dict(zip(names, np.round(z, 2)))
    # The reported correlations (some near +-1: the weak combinations) are real too:
    # Fisher's z = atanh(rho) of a sample correlation has standard error 1/sqrt(N - 3).
    off = ~np.eye(len(names), dtype=bool)
    z_emp = np.arctanh(np.corrcoef(est.T)[off])
    z_rep = np.arctanh(r.correlation[off])
    assert np.abs(z_emp - z_rep).max() < 4.0 / np.sqrt(n_draws - 3)
