"""The independent numpy Gauss-Newton of benchmarks/selfcal_reference.py: its model and Jacobians.

The benchmark's reference must be right on its own: its legs against mechcal's
hexapod, its ``df/dd`` and ``df/dv`` against central differences, and its
solve against mechcal's fixed-gauge self-calibration (same cost and ``d``).
"""

from __future__ import annotations

import importlib.util
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import mechcal

PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "selfcal_reference.py"
GAUGE_HOLD = ["b1_x", "b1_y", "b1_z", "b2_x", "b2_z", "b3_z", "a1_x", "a1_y", "a1_z", "a2_x", "a2_z", "a3_z"]


@pytest.fixture(scope="module")
def ref():
    spec = importlib.util.spec_from_file_location("selfcal_reference", PATH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def mech():
    return mechcal.load_mechanism("hexapod", legs=7)


def _poses(n, seed=0):
    rng = np.random.default_rng(seed)
    lo, hi = np.array([-100, -100, 650, -0.3, -0.3, -0.3]), np.array([100, 100, 800, 0.3, 0.3, 0.3])
    return lo + (hi - lo) * rng.uniform(size=(n, 6))


def test_legs_and_jacobians(ref, mech):
    rng = np.random.default_rng(1)
    d = mech.nominal + rng.uniform(-0.5, 0.5, mech.nominal.size)
    V = _poses(40)
    S = mech.inverse(mech.nominal, V)
    np.testing.assert_allclose(ref.legs_model(d, S, V, False), mech.f(d, S, V), atol=1e-10, rtol=0)
    e_d, e_v = ref.jacobian_check(d, S, V)
    assert e_d < 1e-6 and e_v < 1e-6
    # and the forward kinematics (legs 1-6) inverts the legs
    np.testing.assert_allclose(ref.forward(mech.nominal, S), V, atol=1e-8)


def test_solve_matches_mechcal(ref, mech):
    sim = mechcal.simulate(mech, _poses(300), encoder_noise=1e-3, machine_seed=1, seed=2)
    data = replace(sim.data, V=np.full_like(sim.data.V, np.nan), unmeasured=tuple(mech.output_names))
    sigma = {f"s{i}": 1e-3 for i in range(1, 8)}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = mechcal.calibrate(mech, data, sigma=sigma, fixed=GAUGE_HOLD)
    free = ~np.isin(mech.parameter_names, GAUGE_HOLD)
    d, V, cost, _ = ref.solve(mech.nominal, data.S, 1e-3, free)
    cost_mc = ref.cost(r.d, data.S, r.outputs.value, 1e-3)
    assert abs(cost_mc - cost) <= 1e-9 * cost
    assert np.max(np.abs(d - r.d)[free] / r.std_error[free]) < 1e-4
