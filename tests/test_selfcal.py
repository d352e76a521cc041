"""Redundant self-calibration: unmeasured outputs estimated per pose by variable projection.

* Variable projection gives the same ``d`` (1e-9 relative) as a Gauss-Newton
  over ``d`` and every pose's outputs stacked (dense, independent code).
* The hexapod with a seventh leg self-calibrates from its legs alone: 12 gauge
  motions found and named, the gauge-invariant quantities within 4 standard
  errors of the truth, the same data give bitwise the same results.
* Mixed calibration (a few externally measured poses) fixes the gauge.
* A file with no redundant information is one clear error.
"""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pytest

import mechcal
from mechcal.core.poses import POSE_TOL
from mechcal.errors import RankDeficiencyWarning, UserError

GAUGE_HOLD = ["b1_x", "b1_y", "b1_z", "b2_x", "b2_z", "b3_z",   # b1 -> b2 runs along y
              "a1_x", "a1_y", "a1_z", "a2_x", "a2_z", "a3_z"]
SIGMA = {f"s{i}": 1e-3 for i in range(1, 8)}


@pytest.fixture(scope="module")
def hexapod7(mechcal_cache_dir):
    return mechcal.load_mechanism("hexapod", legs=7)


def poses(n, tilt=0.3, seed=0):
    rng = np.random.default_rng(seed)
    lo = np.array([-100, -100, 650, -tilt, -tilt, -tilt])
    hi = np.array([100, 100, 800, tilt, tilt, tilt])
    return lo + (hi - lo) * rng.uniform(size=(n, 6))


def self_data(sim, mech):
    """The simulated legs alone: every output unmeasured."""
    return replace(sim.data, V=np.full_like(sim.data.V, np.nan), unmeasured=tuple(mech.output_names))


def quiet(fn, *args, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RankDeficiencyWarning)
        warnings.simplefilter("ignore", mechcal.FitWarning)
        return fn(*args, **kw)


def stacked_gauss_newton(mech, S, V0, d0, free, iterations=30):
    """Gauss-Newton on all unknowns at once: the free parameters and every pose's outputs (dense)."""
    n, q = V0.shape
    m = mech.shape["m"]
    idx = np.flatnonzero(free)
    d, V = d0.copy(), V0.copy()
    for _ in range(iterations):
        f, Jd, _, Jv = mech.derivatives(d, S, V)
        J = np.zeros((n * m, idx.size + n * q))
        J[:, :idx.size] = Jd[:, :, idx].reshape(n * m, -1)
        for j in range(n):
            J[j * m:(j + 1) * m, idx.size + j * q: idx.size + (j + 1) * q] = Jv[j]
        step = np.linalg.lstsq(J, -f.ravel(), rcond=None)[0]
        d[idx] += step[:idx.size]
        V += step[idx.size:].reshape(n, q)
        if np.abs(step[:idx.size]).max() < 1e-13 * max(1.0, np.abs(d).max()):
            break
    return d, V


def test_variable_projection_equals_the_stacked_solve(hexapod7):
    mech = hexapod7
    targets = poses(60, seed=3)
    sim = mechcal.simulate(mech, targets, encoder_noise=1e-3, machine_seed=4, seed=5)
    data = self_data(sim, mech)
    # Converged to the last digit, so that the comparison is of the solutions, not of two stops.
    r = mechcal.calibrate(mech, data, fixed=GAUGE_HOLD, ftol=1e-15, xtol=1e-15, max_iterations=50)
    assert r.rank == 37 and r.success and not r.null_space
    free = ~np.isin(mech.parameter_names, GAUGE_HOLD)
    d, V = stacked_gauss_newton(mech, data.S, mech.forward(mech.nominal, data.S), mech.nominal, free)
    # Both stop where the next step gains under 1e-15 of the cost; where that happens moves with the
    # rounding of the linear algebra (the BLAS's threads, its summation order) by a few 1e-9 of d.
    np.testing.assert_allclose(r.d, d, rtol=1e-8, atol=1e-8 * np.abs(d).max())
    # The poses agree as d does (each is solved to POSE_TOL = 1e-10 relative besides).
    np.testing.assert_allclose(r.outputs.value, V, rtol=1e-8, atol=1e-8 * np.abs(V).max())
    assert POSE_TOL <= 1e-10
    # Equations: one per pose (7 legs - 6 unknowns); the degrees of freedom follow.
    assert r.n_equations == 60 and r.dof == 60 - 37


@pytest.fixture(scope="module")
def hexapod_self(hexapod7):
    mech = hexapod7
    sim = mechcal.simulate(mech, poses(400, seed=1), encoder_noise=1e-3, machine_seed=1, seed=2)
    return sim, self_data(sim, mech)


def test_hexapod_self_calibration_gauge_and_invariants(hexapod7, hexapod_self):
    mech = hexapod7
    sim, data = hexapod_self
    with pytest.warns(RankDeficiencyWarning, match=r"the gauge \(12 motions: base translation x"):
        r = mechcal.calibrate(mech, data, sigma=SIGMA)
    assert r.rank == 37 and r.success and r.verdict.code == "explains"
    assert [nd.text for nd in r.null_space] == [
        f"gauge: {frame} {what} {axis}" for frame in ("base", "platform")
        for what in ("translation", "rotation") for axis in "xyz"]
    assert np.isnan(r.std_error[0]) and "moves with the gauge" in r.std_error_note[0]
    inv = r.invariants
    truth = mech.invariants(sim.d_true)
    assert len(inv.names) == 21 + 21 + 7 and not any(inv.notes)
    z = np.array([(v - truth[n][0]) / se for n, v, se in zip(inv.names, inv.values, inv.std_error)])
    assert np.abs(z).max() < 4.0, z
    # The leg offsets are identifiable parameters themselves: same value and error as invariants.
    k = mech.parameter_names.index("l0_1")
    assert inv.values[inv.names.index("l0_1")] == r.d[k]
    np.testing.assert_allclose(inv.std_error[inv.names.index("l0_1")], r.std_error[k], rtol=1e-4)
    # The estimated poses: close to the truth (the gauge aside, the frames are the nominal's).
    est = r.outputs.value
    assert est.shape == (400, 6) and np.isfinite(est).all() and (r.outputs.std_error > 0).all()
    ds = r.dataset
    assert ds["v_estimated"].dims == ("pose", "coordinate")
    assert list(ds["coordinate"].values) == list(mech.output_names)
    assert ds["invariant_value"].sizes["invariant"] == 49


def test_default_gauge_is_reproducible(hexapod7, hexapod_self):
    _, data = hexapod_self
    a = quiet(mechcal.calibrate, hexapod7, data, sigma=SIGMA)
    b = quiet(mechcal.calibrate, hexapod7, data, sigma=SIGMA)
    assert np.array_equal(a.d, b.d) and np.array_equal(a.outputs.value, b.outputs.value)
    assert np.array_equal(a.invariants.std_error, b.invariants.std_error, equal_nan=True)


def test_mixed_calibration_fixes_the_gauge(hexapod7, hexapod_self):
    mech = hexapod7
    sim, data = hexapod_self
    ext = mechcal.simulate(mech, poses(12, seed=9), noise=1e-3, encoder_noise=1e-3, machine_seed=1,
                           seed=3).data
    ext = replace(ext, pose=ext.pose + 10_000)
    sigma = {**SIGMA, **dict.fromkeys(mech.output_names, 1e-3)}
    r = quiet(mechcal.calibrate, mech, [ext, data], sigma=sigma)
    assert r.rank == 49 and not r.null_space and r.verdict.code == "explains", r.verdict.reasons
    assert np.isfinite(r.std_error).all()
    assert np.isnan(r.outputs.value[:12]).all() and np.isfinite(r.outputs.value[12:]).all()
    assert r.n_equations == 12 * 7 + 400
    with pytest.raises(UserError, match="are given twice"):
        mechcal.calibrate(mech, [data, data], sigma=SIGMA)


def test_no_redundant_sensor_is_a_clear_error(mechcal_cache_dir):
    mech = mechcal.load_mechanism("hexapod")
    sim = mechcal.simulate(mech, poses(50), encoder_noise=1e-3, machine_seed=1, seed=2)
    with pytest.raises(UserError, match=r"6 unmeasured output\(s\) and 6 constraint\(s\) per pose: "
                                        r"these poses say nothing about the parameters"):
        mechcal.calibrate(mech, self_data(sim, mech))


def test_gauge_held_by_name(hexapod7, hexapod_self):
    """Holding one parameter per gauge motion gives full rank and the same invariants."""
    _, data = hexapod_self
    default = quiet(mechcal.calibrate, hexapod7, data, sigma=SIGMA)
    held = mechcal.calibrate(hexapod7, data, sigma=SIGMA, gauge=GAUGE_HOLD)
    assert held.rank == 37 and not held.null_space and int(held.free.sum()) == 37
    # Two points of the same gauge orbit, each converged to ftol: equal far within their errors.
    assert np.all(np.abs(held.invariants.values - default.invariants.values)
                  <= 1e-3 * default.invariants.std_error)
    np.testing.assert_allclose(held.invariants.std_error, default.invariants.std_error, rtol=1e-3)
    with pytest.raises(UserError, match=r"gauge.hold: holding .* fixes more than the gauge: the rank "
                                        r"drops from 37 to 36"):
        mechcal.calibrate(hexapod7, data, sigma=SIGMA, gauge=GAUGE_HOLD + ["l0_1"])



def test_the_subspace_stage_refuses_self_calibration_data(hexapod7, hexapod_self):
    """The weak-subspace search evaluates designs at measured outputs: self-calibration data are refused
    by the API with the reason (a pipeline refuses them by the stage's declared requirements)."""
    _, data = hexapod_self
    r = mechcal.calibrate(hexapod7, data, sigma=SIGMA, gauge=GAUGE_HOLD)
    with pytest.raises(UserError, match=r"subspace: .*every output measured .*self-calibration"):
        mechcal.modified_calibration(hexapod7, data, r, sigma=SIGMA, objectives=[("rms", 1.0)],
                                     evaluations=80, population=8)
