"""A calibration computes what is read: parts on first read, once, and nothing evaluated twice.

Each test counts the calls of the expensive part (a spy around it) and checks
the value against the same part computed the old way, independently of the
shortcut: the full ``derivatives`` evaluation for the predicted accuracy, a
fresh evaluation of the constraints for the data checks.
"""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pytest

import mechcal
import mechcal.core.accuracy as accuracy
import mechcal.core.calibrate as calibrate_module
import mechcal.core.result as result_module
import mechcal.stages.calibration.step as step


def _spy(monkeypatch, module, name):
    calls = []
    original = getattr(module, name)

    def spy(*args, **kwargs):
        calls.append(args)
        return original(*args, **kwargs)

    monkeypatch.setattr(module, name, spy)
    return calls


@pytest.fixture(scope="module")
def data(trijoint, plate):
    return mechcal.simulate(trijoint, plate, noise=0.002, machine_seed=1, seed=2).data


def test_uncertainty_analysed_once_per_calibration(monkeypatch, trijoint, data):
    """The verdict's copy and the returned result share one analysis (it was made twice)."""
    calls = _spy(monkeypatch, result_module, "analyse")
    r = mechcal.calibrate(trijoint, data)
    se, cov = r.std_error, r.covariance
    assert len(calls) == 1
    # A copy with the same fit reads the same analysis; one with another history makes its own.
    same = replace(r, d=r.d + 1e-3)
    assert same.std_error is se and len(calls) == 1
    other = replace(r, history=r.history[:-1])
    assert other.covariance is not cov and len(calls) == 2
    assert r.covariance is cov


def test_invariants_on_first_read(monkeypatch, trijoint, data):
    calls = _spy(monkeypatch, calibrate_module, "_invariants")
    r = mechcal.calibrate(trijoint, data)
    assert calls == []
    inv = r.invariants
    assert len(calls) == 1 and r.invariants is inv and len(calls) == 1
    # The value is that of the fit (at its d, whatever a copy's d).
    moved = replace(r, d=r.d + 1.0)
    expected = calibrate_module._invariants(trijoint, r.d, r)
    got = moved.invariants
    assert got is inv
    if expected is not None:
        np.testing.assert_array_equal(np.asarray(got.value), np.asarray(expected.value))


def test_data_checks_reuse_the_start_constraints(monkeypatch, trijoint, data):
    """No second evaluation of the constraints at the start for the calibration data; a held-out
    set is still evaluated (it has no linearisation)."""
    calls = _spy(monkeypatch, step, "check_domain")
    mechcal.calibrate(trijoint, data)
    assert calls == []
    held_out = data.subset(np.arange(20))
    mechcal.calibrate(trijoint, data, validation=held_out)
    assert len(calls) == 1 and calls[0][2].n == 20


def test_data_checks_get_the_constraints_of_the_start(monkeypatch, trijoint, data):
    """What the checks receive is the constraints at the start values, in the mechanism's units."""
    seen = []
    original = step.check_data

    def spy(mechanism, data_sets, start, options, residual=None):
        seen.append((start.d.copy(), residual))
        return original(mechanism, data_sets, start, options, residual)

    monkeypatch.setattr(step, "check_data", spy)
    mechcal.calibrate(trijoint, data)
    (d, residual), = seen
    assert residual is not None
    np.testing.assert_allclose(residual, trijoint.f(d, data.S, data.V), rtol=0, atol=1e-12)


def test_gross_error_still_refused(trijoint, data):
    """The reused constraints still refuse a gross error before the fit."""
    typical = np.median(np.abs(trijoint.f(trijoint.nominal, data.S, data.V)).max(axis=1))
    V = data.V.copy()
    V[5, 0] += 300 * typical              # 3 times the default limit, on one pose
    bad = replace(data, V=V)
    with pytest.raises(mechcal.errors.UserError, match=r"gross error: 1 pose\(s\)"):
        mechcal.calibrate(trijoint, bad)


def test_gross_error_refused_in_self_measured_poses():
    """A self-calibration pose whose redundant encoder is far off is refused before the fit, as a measured
    pose is (the solve's own check: the caller's data checks cover the measured poses only)."""
    te = mechcal.load_mechanism("trijoint_900h", encoder="O54")
    from mechcal.simulation import pin_plate

    s = mechcal.simulate(te, pin_plate(te), noise=0.002, encoder_noise=5e-6, machine_seed=3, seed=4,
                         unmeasured=["xV", "yV"])
    V = s.data.V.copy()
    V[17, 2] += 0.5                      # rad, on the redundant encoder of pose 17
    said_in_rad = r"gross error: 1 pose\(s\).* rad\) .*0\.49\d rad at pose 17"     # the encoder's residual
    with pytest.raises(mechcal.errors.UserError, match=said_in_rad):
        mechcal.calibrate(te, replace(s.data, V=V))


@pytest.mark.parametrize("sigma", [None, {"xV": 0.002, "yV": 0.002}])
def test_accuracy_from_the_last_linearisation(monkeypatch, trijoint, data, sigma):
    """The verdict's accuracy evaluates no pose again (df/dd from the last linearisation; df/dv from
    the whitening with sigma, the identity of an explicit mechanism without), and equals the full
    evaluation."""
    calls = _spy(monkeypatch, type(trijoint), "derivatives")
    poses = _spy(monkeypatch, type(trijoint), "evaluate_poses")
    r = mechcal.calibrate(trijoint, data, sigma=sigma)
    assert calls == []
    assert poses == []
    assert r.accuracy is not None
    full = accuracy.predicted_accuracy(trijoint, r.d, data.S, data.V, r.covariance, r.free)
    assert len(calls) == 1                 # the independent path does evaluate them
    # From the solve's RᵀR (outputs all lengths of one weight) against GᵀG summed pose by pose: equal to
    # the rounding of a system of condition ~1e11 in mm (measured 3e-12).
    assert r.accuracy.calibrated == pytest.approx(full.calibrated, rel=1e-10)
    assert r.accuracy.nominal == pytest.approx(full.nominal, rel=1e-10, nan_ok=True)


def test_self_calibration_outputs_on_first_read(monkeypatch):
    """Self-calibration's estimated poses are computed when read, once, from the fit."""
    from test_selfcal import SIGMA, poses, self_data

    mech = mechcal.load_mechanism("hexapod", legs=7)
    sim = mechcal.simulate(mech, poses(120, seed=3), encoder_noise=1e-3, machine_seed=1, seed=2)
    data = self_data(sim, mech)
    calls = _spy(monkeypatch, calibrate_module, "_estimated_outputs")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")          # the gauge: rank deficient by design
        r = mechcal.calibrate(mech, data, sigma=SIGMA)
    assert calls == []
    out = r.outputs
    assert len(calls) == 1 and r.outputs is out
    assert out.value.shape == sim.data.V.shape and np.isfinite(out.value).all()
    # The estimated poses reproduce the legs at the solution (their residuals are the fit's).
    legs = mech.f(r.d, data.S, out.value)
    np.testing.assert_allclose(legs, r.residual, atol=1e-9)


def test_result_pickles_with_its_deferred_parts(trijoint, data):
    """A result travels (a study's worker): the deferred parts are computed then, not their inputs."""
    import pickle

    r = mechcal.calibrate(trijoint, data)
    back = pickle.loads(pickle.dumps(r))
    assert not any(isinstance(v, result_module.Deferred) for v in back.deferred.values())
    np.testing.assert_array_equal(back.std_error, r.std_error)
    np.testing.assert_array_equal(back.d, r.d)
    assert (back.invariants is None) == (r.invariants is None)
