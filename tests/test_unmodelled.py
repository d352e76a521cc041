"""Simulated errors the calibration model lacks, and straight-line targets.

The true machine may have guide straightness errors (bow, waviness), a
periodic drive error and joint play (``mechcal.simulation.UnmodelledErrors``,
geometry in the Trijoint plugin).  Off, the simulation is bit for bit the
plain one; on, the true inputs reach the targets exactly through the true
machine, the errors have the stated shape and size, are reproducible from the
seeds, and leave plain Gauss-Newton a systematic error of several um on
held-out poses.  ``--targets lines`` writes labelled straight lines.
"""

from __future__ import annotations

import numpy as np
import pytest
import yaml

import mechcal
from mechcal.core.design import Design
from mechcal.mechanisms.symbolic import SymbolicMechanism
from mechcal.simulation import UnmodelledErrors, grid, lines, simulate

NOISE = 0.002                                # mm
SUGGESTED = UnmodelledErrors.suggested()     # bow 8 um, wave 1.5 um @ 200 mm, drive 1 um @ 25 mm
ALL = UnmodelledErrors(guide_bow=0.008, guide_wave=0.0015, guide_wave_pitch=200.0,
                       drive_error=0.001, drive_pitch=25.0, joint_play=0.0005)


def _same(a, b):
    return np.array_equal(a, b) and a.dtype == b.dtype


@pytest.fixture(scope="module")
def held_out(trijoint):
    """50 x 50 grid over the plate, shrunk by 1 %."""
    return grid(trijoint, (50, 50), (-544.5, 544.5), (-445.5, 445.5))


# --------------------------------------------------------------------------- off = plain
@pytest.mark.parametrize("off", [None, UnmodelledErrors(),
                                 UnmodelledErrors(guide_wave_pitch=50.0, drive_pitch=40.0)])
def test_zero_unmodelled_errors_give_the_plain_simulation(trijoint, plate, off):
    plain = simulate(trijoint, plate, noise=NOISE, encoder_noise=0.0005, machine_seed=4, seed=9)
    sim = simulate(trijoint, plate, noise=NOISE, encoder_noise=0.0005, machine_seed=4, seed=9,
                   unmodelled=off)
    for a, b in ((plain.data.S, sim.data.S), (plain.data.V, sim.data.V),
                 (plain.S_true, sim.S_true), (plain.d_true, sim.d_true)):
        assert _same(a, b)
    assert sim.truth == plain.truth and "unmodelled" not in sim.truth
    assert sim.unmodelled is None and sim.play is None and sim.data.line is None


def test_unmodelled_errors_keep_machine_and_noise_of_the_seeds(trijoint, plate):
    plain = simulate(trijoint, plate, noise=NOISE, machine_seed=4, seed=9)
    sim = simulate(trijoint, plate, noise=NOISE, machine_seed=4, seed=9, unmodelled=ALL)
    assert _same(sim.d_true, plain.d_true)                 # the same manufacturing errors
    assert _same(sim.data.V - sim.targets, plain.data.V - plain.targets)   # the same noise
    assert not np.array_equal(sim.S_true, plain.S_true)


# --------------------------------------------------------------------------- Newton solve
def test_true_inputs_reach_the_targets(trijoint, held_out):
    sim = simulate(trijoint, held_out, machine_seed=2, seed=3, unmodelled=ALL)
    V = trijoint.forward_unmodelled(sim.d_true, sim.S_true, sim.unmodelled, sim.play)
    assert np.abs(V - held_out).max() < 1e-9
    # The unmodelled errors matter: the ideal inverse is microns off.
    S_ideal = trijoint.inverse(sim.d_true, held_out)
    moved = np.abs(sim.S_true - S_ideal).max()
    assert 1e-3 < moved < 0.1, moved
    # Large errors converge too (quasi-Newton on the model's Jacobian).
    big = UnmodelledErrors(guide_bow=0.05, guide_wave=0.01, guide_wave_pitch=20.0,
                           drive_error=0.01, joint_play=0.01)
    sim = simulate(trijoint, held_out, machine_seed=2, seed=3, unmodelled=big)
    V = trijoint.forward_unmodelled(sim.d_true, sim.S_true, sim.unmodelled, sim.play)
    assert np.abs(V - held_out).max() < 1e-9


def test_forward_unmodelled_without_errors_is_the_model(trijoint, plate):
    sim = simulate(trijoint, plate, machine_seed=1)
    machine = trijoint.draw_unmodelled(UnmodelledErrors(), np.random.default_rng(0))
    V = trijoint.forward_unmodelled(sim.d_true, sim.S_true, machine)
    assert np.abs(V - trijoint.forward(sim.d_true, sim.S_true)).max() < 1e-10


# --------------------------------------------------------------------------- geometry
def test_guide_bow_is_a_lateral_half_sine_of_the_stated_amplitude(trijoint, plate):
    bow = 0.008
    sim = simulate(trijoint, plate, machine_seed=5, unmodelled=UnmodelledErrors(guide_bow=bow))
    machine = sim.unmodelled
    travel = machine["bow_travel"]
    # The travel is that of the carriages over the pin plate (nominal design).
    S_plate = trijoint.inverse(trijoint.nominal, plate)
    for j, name in enumerate(trijoint.input_names):
        assert travel[name] == pytest.approx([S_plate[:, j].min(), S_plate[:, j].max()], abs=1e-12)
    lo = np.array([travel[n][0] for n in trijoint.input_names])
    hi = np.array([travel[n][1] for n in trijoint.input_names])
    sign = np.array([machine["bow_sign"][n] for n in trijoint.input_names])
    u = np.linspace(0.0, 1.0, 201)[:, None]
    dev = trijoint.guide_deviation(lo + u * (hi - lo), machine)
    assert np.abs(dev[[0, -1]]).max() < 1e-15                # zero at the ends of the travel
    assert dev[100] == pytest.approx(sign * bow, rel=1e-12)   # the amplitude in the middle
    assert np.abs(dev).max() == pytest.approx(bow, rel=1e-12)
    assert dev == pytest.approx(sign * bow * np.sin(np.pi * u), abs=1e-15)

    # Independently: a bowed guide moves the carriage point perpendicular to the
    # guide, which is the model with the guide's start shifted by that much.
    d = sim.d_true
    beta = {"s12": d[4], "s15": d[5]}
    start = {"s12": slice(0, 2), "s15": slice(2, 4)}
    S = sim.S_true[::7]
    V = trijoint.forward_unmodelled(d, S, machine)
    for i in range(len(S)):
        dd = d.copy()
        for j, name in enumerate(trijoint.input_names):
            delta = sign[j] * bow * np.sin(np.pi * (S[i, j] - lo[j]) / (hi[j] - lo[j]))
            dd[start[name]] += delta * np.array([-np.sin(beta[name]), np.cos(beta[name])])
        assert np.abs(trijoint.forward(dd, S[i:i + 1])[0] - V[i]).max() < 1e-10
    # The spindle is off by microns (not nanometres, not millimetres).
    off = np.abs(V - trijoint.forward(d, S)).max()
    assert 0.002 < off < 0.05, off


def test_guide_waviness_is_a_sine_of_the_stated_pitch(trijoint, plate):
    u = UnmodelledErrors(guide_wave=0.0015, guide_wave_pitch=200.0)
    sim = simulate(trijoint, plate, machine_seed=6, unmodelled=u)
    phase = np.array([sim.unmodelled["wave_phase"][n] for n in trijoint.input_names])
    S = np.linspace(100.0, 1700.0, 801)[:, None] * np.ones(2)
    dev = trijoint.guide_deviation(S, sim.unmodelled)
    assert dev == pytest.approx(0.0015 * np.sin(2 * np.pi * S / 200.0 + phase), abs=1e-15)
    assert np.abs(dev).max() == pytest.approx(0.0015, rel=1e-3)


def test_drive_error_is_the_stated_sine_between_true_and_measured_inputs(trijoint, held_out):
    E, pitch = 0.001, 30.0
    sim = simulate(trijoint, held_out, noise=NOISE, machine_seed=3, seed=1,
                   unmodelled=UnmodelledErrors(drive_error=E, drive_pitch=pitch))
    info = sim.truth["unmodelled"]
    assert (info["drive_error"], info["drive_pitch"]) == (E, pitch)
    phase = np.array([info["drive_phase"][n] for n in trijoint.input_names])
    diff = sim.S_true - sim.data.S                  # no encoder noise: true minus reading
    assert diff == pytest.approx(E * np.sin(2 * np.pi * sim.S_true / pitch + phase), abs=1e-12)
    assert np.abs(diff).max() == pytest.approx(E, rel=1e-3)
    # A drive error alone does not move the carriages: they reach the targets as modelled.
    assert np.abs(sim.S_true - trijoint.inverse(sim.d_true, held_out)).max() < 1e-9


def test_joint_play_lies_in_the_disc_and_changes_with_the_noise_seed(trijoint, held_out):
    R = 0.0005
    a = simulate(trijoint, held_out, machine_seed=3, seed=1, unmodelled=UnmodelledErrors(joint_play=R))
    b = simulate(trijoint, held_out, machine_seed=3, seed=2, unmodelled=UnmodelledErrors(joint_play=R))
    r = np.hypot(*a.play.T)
    assert r.max() <= R and r.max() > 0.99 * R
    assert np.mean(r < R / np.sqrt(2)) == pytest.approx(0.5, abs=0.05)   # uniform in area
    assert not np.array_equal(a.play, b.play)
    assert a.unmodelled == b.unmodelled


# --------------------------------------------------------------------------- seeds
def test_same_seeds_same_machine_other_machine_seed_other_phases(trijoint, plate):
    a = simulate(trijoint, plate, noise=NOISE, machine_seed=7, seed=1, unmodelled=ALL)
    b = simulate(trijoint, plate, noise=NOISE, machine_seed=7, seed=1, unmodelled=ALL)
    assert _same(a.data.S, b.data.S) and _same(a.data.V, b.data.V) and _same(a.play, b.play)
    assert a.truth == b.truth
    # Another noise seed: the same machine.
    c = simulate(trijoint, plate, noise=NOISE, machine_seed=7, seed=2, unmodelled=ALL)
    assert c.truth["unmodelled"] == a.truth["unmodelled"] and _same(c.d_true, a.d_true)
    # Switching one error off leaves the draws of the others.
    d = simulate(trijoint, plate, machine_seed=7, unmodelled=UnmodelledErrors(drive_error=0.001))
    assert d.unmodelled["drive_phase"] == a.unmodelled["drive_phase"]
    assert d.unmodelled["wave_phase"] == a.unmodelled["wave_phase"]
    # Another machine seed: other phases (and another machine).
    e = simulate(trijoint, plate, noise=NOISE, machine_seed=8, seed=1, unmodelled=ALL)
    for key in ("wave_phase", "drive_phase"):
        for name in trijoint.input_names:
            assert e.unmodelled[key][name] != a.unmodelled[key][name]
    assert not np.array_equal(e.d_true, a.d_true)
    signs = {tuple(simulate(trijoint, plate, machine_seed=ms, unmodelled=ALL).unmodelled["bow_sign"].values())
             for ms in range(8)}
    assert len(signs) > 1


# --------------------------------------------------------------------------- calibration
def _held_out_error(trijoint, plate, held_out, ms, unmodelled):
    """Plain calibration on the pin plate; model error on noise-free held-out poses (mm)."""
    cal = simulate(trijoint, plate, noise=NOISE, machine_seed=ms, seed=100 + ms, unmodelled=unmodelled)
    r = mechcal.calibrate(trijoint, cal.data)
    assert r.success, r.message
    val = simulate(trijoint, held_out, machine_seed=ms, seed=200 + ms, unmodelled=unmodelled)
    e = val.data.V - trijoint.forward(r.d, val.data.S)
    return np.abs(e).max(), np.sqrt(np.mean(e**2)), np.sqrt(np.mean(r.residual**2))


@pytest.mark.parametrize("ms", [1, 2, 3])
def test_plain_calibration_leaves_a_systematic_error(trijoint, plate, held_out, ms):
    # Measured (machine seeds 1-10): 7.9-9.4 um max, 1.9-2.2 um RMS with the
    # suggested levels; 1.0-1.9 um max, 0.3-0.5 um RMS without.
    mx, rms, cal_rms = _held_out_error(trijoint, plate, held_out, ms, SUGGESTED)
    assert 0.005 < mx < 0.013, f"held-out max {mx * 1e3:.2f} um"
    assert 0.0015 < rms < 0.003, f"held-out RMS {rms * 1e3:.2f} um"
    assert cal_rms > 1.2 * NOISE                      # the fit no longer reaches the noise
    mx0, rms0, cal_rms0 = _held_out_error(trijoint, plate, held_out, ms, None)
    assert mx0 < 0.0025 and rms0 < 0.0007, (mx0, rms0)
    assert cal_rms0 == pytest.approx(NOISE, rel=0.15)


# --------------------------------------------------------------------------- lines
def test_lines_targets_and_labels(trijoint):
    T, labels = lines(trijoint, 2, 3, 7, (-550.0, 550.0), (-450.0, 450.0))
    assert T.shape == (35, 2) and labels.shape == (35,)
    assert list(labels) == [f"h{i}" for i in range(2) for _ in range(7)] + \
        [f"v{i}" for i in range(3) for _ in range(7)]
    for i, y in enumerate((-225.0, 225.0)):
        pts = T[labels == f"h{i}"]
        assert np.all(pts[:, 1] == y)                                # collinear, horizontal
        assert pts[:, 0] == pytest.approx(np.linspace(-550.0, 550.0, 7))
    for i, x in enumerate((-550.0 + 1100 / 6, 0.0, 550.0 - 1100 / 6)):
        pts = T[labels == f"v{i}"]
        assert pts[:, 0] == pytest.approx(np.full(7, x), abs=1e-12)
        assert np.ptp(pts[:, 0]) == 0                                # collinear, vertical
        assert pts[:, 1] == pytest.approx(np.linspace(-450.0, 450.0, 7))
    sim = simulate(trijoint, T, noise=NOISE, machine_seed=1, unmodelled=SUGGESTED, line=labels)
    assert list(sim.data.line) == list(labels)
    assert np.abs(sim.data.V - T).max() < 6 * NOISE
    assert list(sim.data.subset(np.arange(3)).line) == ["h0"] * 3
    with pytest.raises(mechcal.UserError, match="labels"):
        simulate(trijoint, T, line=labels[:-1])
    with pytest.raises(mechcal.UserError, match="at least 2 points"):
        lines(trijoint, 1, 1, 1, (-1, 1), (-1, 1))


def test_cli_lines_round_trip(cli, tmp_path, trijoint):
    args = ["simulate", "-m", "trijoint_900h", "--targets", "lines", "--lines-h", "2", "--lines-v", "3",
            "--line-points", "7", "--guide-bow", "8um", "--guide-wave", "1.5um",
            "--guide-wave-pitch", "200mm", "--drive-error", "0.001mm", "--drive-pitch", "25mm",
            "--joint-play", "0.5um", "--machine-seed", "4", "--seed", "2", "-o", "x.csv"]
    proc = cli(*args, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    header = next(ln for ln in (tmp_path / "x.csv").read_text().splitlines() if not ln.startswith("#"))
    assert header.split(",")[-1] == "line"
    data = mechcal.read_measurements(tmp_path / "x.csv", trijoint)
    T, labels = lines(trijoint, 2, 3, 7, (-550.0, 550.0), (-450.0, 450.0))
    assert data.n == 35 and list(data.line) == list(labels)
    truth = yaml.safe_load((tmp_path / "x.truth.yaml").read_text())
    um = truth["unmodelled"]
    got = [um[k] for k in ("guide_bow", "guide_wave", "guide_wave_pitch", "drive_error", "drive_pitch",
                           "joint_play")]
    assert got == pytest.approx([0.008, 0.0015, 200.0, 0.001, 25.0, 0.0005])
    assert set(um["bow_sign"]) == {"s12", "s15"} and set(um["drive_phase"]) == {"s12", "s15"}
    assert truth["targets"]["kind"] == "lines"
    # The API with the same settings gives the same file content.
    sim = simulate(trijoint, T, noise=NOISE, machine_seed=4, seed=2, line=labels,
                   unmodelled=UnmodelledErrors(guide_bow=0.008, guide_wave=0.0015, drive_error=0.001,
                                               joint_play=0.0005))
    assert np.abs(data.S - sim.data.S).max() < 1e-9 and np.abs(data.V - sim.data.V).max() < 1e-9
    assert um["wave_phase"] == sim.truth["unmodelled"]["wave_phase"]


def test_cli_rejects_bad_unmodelled_flags(cli, tmp_path):
    base = ["simulate", "-m", "trijoint_900h", "-o", "x.csv"]
    for extra, needle in ((["--guide-bow", "5"], "--guide-bow"),
                          (["--drive-pitch", "0mm"], "--drive-pitch"),
                          (["--joint-play", "-1um"], "--joint-play"),
                          (["--guide-wave", "1deg"], "--guide-wave")):
        proc = cli(*base, *extra, cwd=tmp_path)
        assert proc.returncode == 2, proc.stderr
        assert "Traceback" not in proc.stderr
        assert needle in proc.stderr.splitlines()[-1]
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------- contract
class _Slider(SymbolicMechanism):
    """v = a + s: a mechanism without guides."""

    name = "test_slider"
    parameters = {"a": "length"}
    inputs = {"s": "length"}
    outputs = {"v": "length"}
    constraints = {"v": "length"}

    def forward_expressions(self, d, s):
        return [d["a"] + s["s"]]

    def initial_inputs(self, d, V):
        return V - d[0]


def test_unsupported_unmodelled_error_is_named():
    mech = _Slider(Design(nominal={"a": 1.0}, units={"length": "mm", "angle": "rad"},
                          options={}, extras={}, source="<test>"))
    T = np.linspace(0.0, 10.0, 5)[:, None]
    plain = simulate(mech, T, d_true=[1.5], unmodelled=UnmodelledErrors())
    assert plain.S_true[:, 0] == pytest.approx(T[:, 0] - 1.5)
    for name in UnmodelledErrors.AMPLITUDES:
        with pytest.raises(mechcal.UserError, match=f"'{name}'.*supports: none"):
            simulate(mech, T, d_true=[1.5], unmodelled=UnmodelledErrors(**{name: 0.001}))


def test_unmodelled_errors_check_their_values():
    for bad in ({"guide_bow": -1e-3}, {"drive_error": float("nan")}, {"guide_wave_pitch": 0.0},
                {"drive_pitch": -5.0}, {"joint_play": True}, {"guide_wave": "1um"}):
        with pytest.raises(mechcal.UserError, match=next(iter(bad))):
            UnmodelledErrors(**bad)
    assert UnmodelledErrors().active == ()
    assert SUGGESTED.active == ("guide_bow", "guide_wave", "drive_error")
    assert UnmodelledErrors.suggested("um").guide_bow == pytest.approx(8.0)
    with pytest.raises(mechcal.UserError, match="UnmodelledErrors"):
        simulate(None, np.zeros((1, 2)), unmodelled={"guide_bow": 1.0})
