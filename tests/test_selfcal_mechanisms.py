"""Mechanisms for redundant self-calibration: the Trijoint 900H's joint encoder and the planar 4-RPR.

* ``encoder: none`` is the plain Trijoint (names, cache token, no gauge named);
  ``encoder: O54`` adds the output ``phi54`` and the parameter ``e54``, with
  Jacobians against finite differences and a closed-form inverse that checks
  a given reading.
* From ``s12, s15, phi54`` alone (xV, yV unmeasured) self-calibration has
  rank 6 of 11: the three planar rigid motions are named, ``x4V``, ``y4V``
  are the other null directions, and the invariants (arms, encoder offset,
  guide 2 relative to guide 5) lie within 4 standard errors of the truth.
* The planar 4-RPR: Jacobians, forward after inverse, and self-calibration
  from its four legs: exactly the six gauge motions, the 16 invariants
  within 4 standard errors; a platform similar to the base loses rank.
* ``mechcal plugins --check planar_4rpr`` passes.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import mechcal
from mechcal.core.data import Measurements
from mechcal.core.identifiability import scaled_rank
from mechcal.errors import DomainError, RankDeficiencyWarning
from mechcal.mechanisms.planar_4rpr import Planar4RPR
from mechcal.testing import jacobian_errors

ENCODER_SIGMA = 5e-6          # rad: a good angle encoder (about 1 arc second)
LEG_SIGMA = {f"s{i}": 1e-3 for i in range(1, 5)}


def quiet(fn, *args, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RankDeficiencyWarning)
        return fn(*args, **kw)


def z_scores(result, truth):
    inv = result.invariants
    assert not any(inv.notes), inv.notes
    return {n: (v - truth[n][0]) / se for n, v, se in zip(inv.names, inv.values, inv.std_error)}


# --------------------------------------------------------------------------- Trijoint with an encoder
@pytest.fixture(scope="module")
def encoder(mechcal_cache_dir):
    return mechcal.load_mechanism("trijoint_900h", encoder="O54")


def test_no_encoder_is_the_plain_machine(trijoint):
    assert trijoint.encoder == "none" and trijoint.cache_token() == "assembly_mode=1"
    assert trijoint.parameter_names[-1] == "y4V" and trijoint.output_names == ("xV", "yV")
    assert trijoint.derived_outputs == ()
    assert trijoint.gauge_directions(trijoint.nominal) == {} == trijoint.invariants(trijoint.nominal)


def test_encoder_kinematics(encoder):
    mech = encoder
    assert mech.parameter_names[-1] == "e54" and mech.output_names == ("xV", "yV", "phi54")
    assert mech.explicit and mech.derived_outputs == ("phi54",)
    targets = mechcal.simulation.pin_plate(mech)
    assert targets.shape == (99, 3) and np.isnan(targets[:, 2]).all()
    d = mech.nominal + np.r_[np.zeros(10), 3e-4]
    S = mech.inverse(d, targets)                    # the reading free: any
    V = mech.forward(d, S)
    np.testing.assert_allclose(V[:, :2], targets[:, :2], atol=1e-9)
    np.testing.assert_allclose(mech.inverse(d, V), S, atol=1e-9)       # the reading given: checked
    # theta - beta5 - e54: the carriage angle of arm 4, here within about +-22 deg (as the design says).
    assert np.abs(V[:, 2] + 3e-4).max() < np.radians(25)
    errors = jacobian_errors(mech, d, S[::20], V[::20])
    assert max(errors.values()) < 1e-7, errors
    wrong = V.copy()
    wrong[5, 2] += 1e-4
    with pytest.raises(DomainError, match="rows 5"):
        mech.inverse(d, wrong)


def test_gauge_motions_leave_the_encoder_reading_unchanged(encoder):
    mech = encoder
    size = np.where(np.array(mech.parameter_kinds) == "angle", 1e-3, 1.0)
    d = mech.nominal + np.random.default_rng(0).uniform(-0.5, 0.5, 11) * size
    S = mech.inverse(d, mechcal.simulation.pin_plate(mech))
    Jd = mech.df_dd(d, S, mech.forward(d, S))[:, 2, :]            # d phi54 / dd
    motions = mech.gauge_directions(d)
    assert list(motions) == ["translation x", "translation y", "rotation"]
    for name, g in motions.items():
        assert np.abs(Jd @ g).max() < 1e-10 * np.abs(Jd).max() * np.abs(g).max(), name
    # x4V, y4V: the encoder never sees the spindle.
    assert np.abs(Jd[:, 8:10]).max() == 0


@pytest.fixture(scope="module")
def encoder_self(encoder):
    mech = encoder
    sim = mechcal.simulate(mech, mechcal.simulation.pin_plate(mech), noise={"phi54": ENCODER_SIGMA},
                           machine_seed=1, seed=2, unmeasured=("xV", "yV"))
    return sim, quiet(mechcal.calibrate, mech, sim.data, sigma={"phi54": ENCODER_SIGMA})


def test_encoder_self_calibration(encoder, encoder_self):
    mech = encoder
    sim, r = encoder_self
    assert sim.data.unmeasured == ("xV", "yV") and np.isnan(sim.data.V[:, :2]).all()
    assert r.rank == 6 and r.success and r.verdict.code == "explains", r.verdict.reasons
    assert r.n_equations == 99                                  # one per pose: 3 outputs, 2 unknown
    assert [nd.text for nd in r.null_space] == [
        "gauge: translation x", "gauge: translation y", "gauge: rotation", "x4V", "y4V"]
    names = mech.parameter_names
    identified = [n for n, se in zip(names, r.std_error) if np.isfinite(se)]
    assert identified == ["l3", "l4", "e54"]
    assert "moves with the gauge" in r.std_error_note[names.index("beta2")]
    z = z_scores(r, mech.invariants(sim.d_true))
    assert list(z) == ["l3", "l4", "e54", "beta2 - beta5", "|P2-P5|", "P2-P5 along guide 5",
                       "P2-P5 across guide 5"]
    assert max(abs(v) for v in z.values()) < 4.0, z
    # The arms to about 0.1 mm, the angle between the guides to about 10 urad, from 99 poses.
    se = dict(zip(r.invariants.names, r.invariants.std_error))
    assert se["l4"] < 0.1 and se["l3"] < 0.3 and se["beta2 - beta5"] < 2e-5
    # The spindle positions are estimated (in the gauge of the solution) with their errors.
    assert np.isfinite(r.outputs.value[:, :2]).all() and np.isnan(r.outputs.value[:, 2]).all()


# --------------------------------------------------------------------------- planar 4-RPR
@pytest.fixture(scope="module")
def planar(mechcal_cache_dir):
    return Planar4RPR.from_design()


def test_planar_kinematics(planar):
    mech = planar
    assert mech.shape == {"p": 20, "r": 4, "q": 3, "m": 4}
    V = mech.random_poses(40, 0)
    lo, hi = mech.workspace[:, 0], mech.workspace[:, 1]
    assert ((V >= lo) & (V <= hi)).all()
    S = mech.inverse(mech.nominal, V)
    assert S.min() > 0, "the readings are extensions beyond l0"
    np.testing.assert_allclose(mech.forward(mech.nominal, S), V, atol=1e-9)
    np.testing.assert_allclose(mech.f(mech.nominal, S, V), 0.0, atol=1e-9)
    d = mech.nominal + np.random.default_rng(1).uniform(-0.5, 0.5, 20)
    errors = jacobian_errors(mech, d, mech.inverse(d, V[:6]), V[:6])
    assert max(errors.values()) < 1e-7, errors
    assert np.array_equal(mech.random_poses(5, 3), mech.random_poses(5, np.random.default_rng(3)))


def test_planar_self_calibration(planar):
    mech = planar
    sim = mechcal.simulate(mech, mech.random_poses(300, 1), encoder_noise=1e-3, machine_seed=1, seed=2,
                           unmeasured="outputs")
    with pytest.warns(RankDeficiencyWarning, match=r"the gauge \(6 motions: base translation x"):
        r = mechcal.calibrate(mech, sim.data, sigma=LEG_SIGMA)
    assert r.rank == 14 and r.success and r.verdict.code == "explains", r.verdict.reasons
    assert [nd.text for nd in r.null_space] == [
        f"gauge: {frame} {what}" for frame in ("base", "platform")
        for what in ("translation x", "translation y", "rotation")]
    z = z_scores(r, mech.invariants(sim.d_true))
    assert len(z) == 6 + 6 + 4
    assert max(abs(v) for v in z.values()) < 4.0, z


def test_a_platform_similar_to_the_base_loses_rank(planar):
    """Why the design's platform is a trapezoid: two squares leave 3 more null directions."""
    mech = planar
    square = np.array([[150.0, -150.0], [150.0, 150.0], [-150.0, 150.0], [-150.0, -150.0]])
    V = mech.random_poses(200, 4)
    for platform, rank in ((mech.nominal[8:16], 14), (square.ravel(), 11)):
        d = mech.nominal.copy()
        d[8:16] = platform
        data = Measurements(mech.inverse(d, V), np.full_like(V, np.nan), np.arange(len(V)),
                            unmeasured=mech.output_names)
        assert scaled_rank(mech, data, d=d, sigma=LEG_SIGMA).rank == rank


def test_plugin_check_passes(cli, tmp_path):
    proc = cli("plugins", "--check", "planar_4rpr", cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "planar_4rpr: OK" in proc.stdout and "FAILED" not in proc.stdout


def test_encoder_self_poses_with_a_few_external_ones(encoder):
    """Mixed data: the pre-fit gross-error check compares each file's poses among themselves (the
    encoder's residual in rad is no yardstick for a measured position's in mm); six external poses
    fix what the encoder cannot see, and the calibrability of the self poses alone is inf."""
    from dataclasses import replace

    from mechcal.simulation import random_targets

    rng = np.random.default_rng(5)
    plate = encoder.design.extras["pin_plate"]
    noise = {"xV": 0.002, "yV": 0.002, "phi54": 5e-6}
    self_data = mechcal.simulate(encoder, random_targets(encoder, 99, plate["x"], plate["y"], rng),
                                 noise=noise, unmeasured=["xV", "yV"], machine_seed=3, seed=4)
    external = mechcal.simulate(encoder, random_targets(encoder, 6, plate["x"], plate["y"], rng),
                                noise=noise, machine_seed=3, seed=5).data
    external = replace(external, pose=external.pose + 1000)
    alone = quiet(mechcal.calibrate, encoder, self_data.data, sigma={"phi54": 5e-6})
    assert alone.rank == 6 and set(alone.calibrability.values()) == {float("inf")}
    mixed = quiet(mechcal.calibrate, encoder, [self_data.data, external], sigma=noise)
    assert mixed.rank == 11 and mixed.success and np.isfinite(mixed.calibrability["scaled"])
    assert np.all(np.abs(mixed.d - self_data.d_true) / mixed.std_error < 4.5)
