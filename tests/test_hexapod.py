"""The Gough-Stewart hexapod (``mechcal.mechanisms.hexapod``).

* Names, kinds and shapes of the six- and seven-leg machines; the design's
  options (``legs``, ``leg7``, ``home``, ``workspace``) and their errors.
* The orientation convention ``R = Rz(phi_z) Ry(phi_y) Rx(phi_x)`` against
  scipy, and ``f`` against an independent numpy transcription.
* ``df/dd``, ``df/dv``, ``df/ds`` of the generated code against
  Richardson-extrapolated central differences to 1e-7 relative per column
  (max abs difference / max abs column value), at the nominal and at a
  perturbed design, on random workspace poses (steps 0.1 mm, 1e-4 rad: the
  differences are good to ~1e-11, so 1e-7 leaves a margin of ~10^4).
* Closed-form inverse then Newton forward returns the pose to 1e-9.
* All 42 parameters are identifiable from measured poses (scaled SVD rank),
  and pure translations leave only ``a_i - b_i`` (rank 24).
* Simulated machines with known truth: every parameter within 4 standard
  errors of the truth, over several seeds.
"""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pytest
from conftest import perturbed_design
from numdiff import column_errors, numeric_jacobians
from scipy.spatial.transform import Rotation

import mechcal
from mechcal.core.data import from_arrays
from mechcal.errors import UserError
from mechcal.mechanisms.hexapod import Hexapod, parameter_names, rotation_matrix

REL_TOL = 1e-7
Z_MAX = 4.0         # |estimate - truth| / standard error


@pytest.fixture(scope="module")
def hexapod(mechcal_cache_dir):
    return Hexapod.from_design(None)


@pytest.fixture(scope="module")
def hexapod7(hexapod):
    return with_options(hexapod, legs=7)


def with_options(mech, **options):
    return type(mech)(replace(mech.design, options={**mech.design.options, **options}))


def design_dict(**changes):
    """The default design as a plain mapping, with top-level keys changed."""
    from importlib import resources

    import yaml

    path = resources.files("mechcal.mechanisms") / "designs" / "hexapod.yaml"
    raw = yaml.safe_load(path.read_text())
    raw.update(changes)
    return raw


# --------------------------------------------------------------------------- names and options
def test_names_kinds_and_shape(hexapod):
    names = hexapod.parameter_names
    assert len(names) == 42
    assert names[:3] == ("b1_x", "b1_y", "b1_z") and names[15:18] == ("b6_x", "b6_y", "b6_z")
    assert names[18:21] == ("a1_x", "a1_y", "a1_z") and names[33:36] == ("a6_x", "a6_y", "a6_z")
    assert names[36:] == tuple(f"l0_{i}" for i in range(1, 7))
    assert set(hexapod.parameter_kinds) == {"length"} and hexapod.parameter_units == ("mm",) * 42
    assert hexapod.input_names == ("s1", "s2", "s3", "s4", "s5", "s6")
    assert hexapod.output_names == ("x", "y", "z", "phi_x", "phi_y", "phi_z")
    assert hexapod.output_kinds == ("length",) * 3 + ("angle",) * 3
    assert hexapod.constraint_names == tuple(f"leg{i}" for i in range(1, 7))
    assert hexapod.shape == {"p": 42, "r": 6, "q": 6, "m": 6}
    assert not hexapod.explicit
    # the class metadata are those of the default machine
    assert Hexapod.parameter_names == names and Hexapod.name == "hexapod"
    # the default design: radii 500 / 250 mm, offsets 600 mm, home 700 mm up
    B = hexapod.nominal[:18].reshape(6, 3)
    A = hexapod.nominal[18:36].reshape(6, 3)
    assert np.allclose(np.hypot(B[:, 0], B[:, 1]), 500.0, atol=1e-3)
    assert np.allclose(np.hypot(A[:, 0], A[:, 1]), 250.0, atol=1e-3)
    assert np.allclose(hexapod.nominal[36:], 600.0)
    assert np.allclose(hexapod.home, [0, 0, 700, 0, 0, 0])


def test_seven_legs(hexapod, hexapod7):
    m7 = hexapod7
    assert m7.legs == 7
    assert m7.shape == {"p": 49, "r": 7, "q": 6, "m": 7}
    assert m7.parameter_names[:42] == hexapod.parameter_names
    assert m7.parameter_names[42:] == ("b7_x", "b7_y", "b7_z", "a7_x", "a7_y", "a7_z", "l0_7")
    assert m7.parameter_names == parameter_names(7)
    assert m7.input_names[-1] == "s7" and m7.constraint_names[-1] == "leg7"
    assert m7.output_names == hexapod.output_names
    assert np.array_equal(m7.nominal[:42], hexapod.nominal)
    assert np.allclose(m7.nominal[42:], [250.0, 433.0127, 0.0, 250.0, 0.0, 0.0, 650.0])
    d = perturbed_design(m7, seed=3)
    V = m7.random_poses(20, 1)
    S = m7.inverse(d, V)
    f, Jd, Js, Jv = m7.derivatives(d, S, V)
    assert (f.shape, Jd.shape, Jv.shape, Js.shape) == ((20, 7), (20, 7, 49), (20, 7, 6), (20, 7, 7))
    assert np.abs(f).max() < 1e-9
    # the first six legs are those of the six-leg machine
    assert np.allclose(S[:, :6], hexapod.inverse(d[:42], V), rtol=0, atol=1e-12)
    # forward kinematics from the six actuated legs; the seventh is redundant
    assert np.abs(m7.forward(d, S) - V).max() < 1e-9
    # leg 7's parameters enter leg 7 only
    assert not Jd[:, :6, 42:].any() and not Jd[:, 6, :42].any()


def test_seven_leg_values_from_nominal_or_missing():
    names = parameter_names(7)[42:]
    raw = design_dict(legs=7)
    leg7 = raw.pop("leg7")
    raw["nominal"] = {**raw["nominal"], **{k: v + 1.0 for k, v in leg7.items()}}
    m7 = Hexapod.from_design(raw)
    assert np.allclose(m7.nominal[42:], [leg7[n] + 1.0 for n in names])
    with pytest.raises(UserError, match="legs: 7 needs nominal values"):
        Hexapod.from_design(design_dict(legs=7, leg7=None))
    with pytest.raises(UserError, match="missing l0_7"):
        Hexapod.from_design(design_dict(legs=7, leg7={n: 0.0 for n in names[:-1]}))
    with pytest.raises(UserError, match="unknown parameter 'b7_x'"):
        Hexapod.from_design(raw | {"legs": 6})


@pytest.mark.parametrize("legs", [5, 8, True, "7"])
def test_bad_leg_count(legs):
    with pytest.raises(UserError, match="legs: must be 6 or 7"):
        Hexapod.from_design(design_dict(legs=legs))


def test_workspace_and_home(hexapod):
    V = hexapod.random_poses(5000, 0)
    lo = np.array([-100, -100, 620, -0.1, -0.1, -0.1])
    hi = np.array([100, 100, 780, 0.1, 0.1, 0.1])
    assert V.shape == (5000, 6) and (V >= lo).all() and (V <= hi).all()
    assert np.allclose(V.min(axis=0), lo, atol=0.05 * (hi - lo))
    assert np.allclose(V.max(axis=0), hi, atol=0.05 * (hi - lo))
    assert np.array_equal(hexapod.random_poses(3, 7), hexapod.random_poses(3, 7))
    # phi_z on its own; an absent range stays at home
    m = Hexapod.from_design(design_dict(workspace={"z": [690, 710], "phi": [-0.1, 0.1],
                                                   "phi_z": [0.0, 0.2]}))
    V = m.random_poses(100, 0)
    assert (V[:, :2] == 0).all() and (V[:, 5] >= 0).all() and V[:, 5].max() > 0.1
    for bad, msg in (({"w": [0, 1]}, "unknown key 'w'"), ({"x": [1, 0]}, "low 1.0 exceeds"),
                     ({"x": 3}, "expected \\[low, high\\]"), ([1, 2], "expected a mapping")):
        with pytest.raises(UserError, match=msg):
            Hexapod.from_design(design_dict(workspace=bad))
    with pytest.raises(UserError, match="unknown key 'rx'"):
        Hexapod.from_design(design_dict(home={"rx": 0.0}))
    with pytest.raises(UserError, match="no 'workspace'"):
        Hexapod.from_design(design_dict(workspace=None)).random_poses(1)


def test_design_in_metres_and_degrees(hexapod):
    raw = design_dict(units={"length": "m", "angle": "deg"})
    raw["nominal"] = {k: v / 1000 for k, v in raw["nominal"].items()}
    raw["home"] = {"z": 0.7, "phi_x": 1.0}
    raw["workspace"] = {"x": [-0.1, 0.1], "z": [0.6, 0.8], "phi": [-5.0, 5.0]}
    m = Hexapod.from_design(raw)
    assert np.allclose(m.nominal, hexapod.nominal)
    assert np.allclose(m.home, [0, 0, 700, np.pi / 180, 0, 0])
    assert np.allclose(m.workspace, [[-100, 100], [0, 0], [600, 800]] + [[-np.pi / 36, np.pi / 36]] * 3)


# --------------------------------------------------------------------------- kinematics
def test_rotation_convention():
    rng = np.random.default_rng(0)
    phi = rng.uniform(-1.0, 1.0, (50, 3))
    R = rotation_matrix(phi)
    assert np.allclose(R, Rotation.from_euler("xyz", phi).as_matrix(), rtol=0, atol=1e-15)

    def axis(k, t):
        c, s = np.cos(t), np.sin(t)
        return {0: np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
                1: np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
                2: np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])}[k]

    for ph, r in zip(phi[:5], R[:5]):
        assert np.allclose(axis(2, ph[2]) @ axis(1, ph[1]) @ axis(0, ph[0]), r, rtol=0, atol=1e-15)
    assert np.array_equal(rotation_matrix(np.zeros(3)), np.eye(3))


def test_constraints_against_numpy(hexapod):
    d = perturbed_design(hexapod, seed=1)
    V = hexapod.random_poses(40, 2)
    S = np.random.default_rng(3).uniform(0.0, 300.0, (40, 6))
    B, A, l0 = d[:18].reshape(6, 3), d[18:36].reshape(6, 3), d[36:]
    R = Rotation.from_euler("xyz", V[:, 3:]).as_matrix()
    expected = np.linalg.norm(V[:, None, :3] + (R @ A.T).transpose(0, 2, 1) - B, axis=2) - (l0 + S)
    assert np.abs(hexapod.f(d, S, V) - expected).max() < 1e-10
    assert np.allclose(hexapod.leg_vectors(d, V) @ np.ones(3),
                       (V[:, None, :3] + (R @ A.T).transpose(0, 2, 1) - B) @ np.ones(3))


@pytest.mark.parametrize("which", ["nominal", "perturbed", "seven_legs"])
def test_jacobians_match_finite_differences(hexapod, hexapod7, which):
    mech = hexapod7 if which == "seven_legs" else hexapod
    d = mech.nominal.copy() if which == "nominal" else perturbed_design(mech, seed=11)
    V = mech.random_poses(30, 5)
    # readings near (not exactly at) the pose's: f != 0 exercises the general case
    S = mech.inverse(d, V) + np.random.default_rng(6).normal(0.0, 1.0, (30, mech.shape["r"]))
    f, Jd, Js, Jv = mech.derivatives(d, S, V)
    Nd, Nv, Ns = numeric_jacobians(mech, d, S, V)
    for label, a, n in (("df/dd", Jd, Nd), ("df/dv", Jv, Nv), ("df/ds", Js, Ns)):
        err = column_errors(a, n)
        assert err.max() < REL_TOL, f"{label}: worst column error {err.max():.2e}"
    # df/ds = -I; df/dd of the other legs' parameters is exactly zero
    assert np.array_equal(Js, np.broadcast_to(-np.eye(mech.shape["r"]), Js.shape))
    legs = mech.legs
    owner = np.array([j // 3 % 6 if j < 36 else j - 36 for j in range(42)] + [6] * (7 * (legs == 7)))
    assert not Jd[:, np.arange(legs)[:, None] != owner[None, :]].any()
    # the generated f_and_df_dd agrees with jacobians() (to rounding: its own CSE)
    f2, Jd2 = mech.f_and_df_dd(d, S, V)
    assert np.allclose(f2, f, rtol=0, atol=1e-12) and np.allclose(Jd2, Jd, rtol=0, atol=1e-12)


@pytest.mark.parametrize("which", ["nominal", "perturbed"])
def test_inverse_then_forward(hexapod, which):
    d = hexapod.nominal.copy() if which == "nominal" else perturbed_design(hexapod, seed=12)
    V = hexapod.random_poses(300, 8)
    S = hexapod.inverse(d, V)
    assert S.shape == (300, 6)
    assert S.min() > 10.0 and S.max() < 340.0            # readings of the design's workspace
    assert np.abs(hexapod.f(d, S, V)).max() < 1e-10
    back = hexapod.forward(d, S)                         # Newton from the home pose
    assert np.abs(back - V).max() < 1e-9
    V0 = V + np.random.default_rng(0).normal(0.0, [1, 1, 1, 1e-3, 1e-3, 1e-3], V.shape)
    assert np.abs(hexapod.forward(d, S, V0) - V).max() < 1e-9


def scaled_rank(mech, d, V):
    J = mech.df_dd(d, mech.inverse(d, V), V).reshape(-1, mech.shape["p"])
    sv = np.linalg.svd(J / np.linalg.norm(J, axis=0), compute_uv=False)
    return int((sv > 1e-10 * sv[0]).sum()), sv[-1] / sv[0]


def test_identifiability(hexapod, hexapod7):
    V = hexapod.random_poses(50, 9)
    rank, ratio = scaled_rank(hexapod, hexapod.nominal, V)
    assert rank == 42 and ratio > 1e-4
    assert scaled_rank(hexapod7, hexapod7.nominal, V)[0] == 49
    # one orientation only: a_i and b_i enter as a_i - b_i alone
    V[:, 3:] = 0.0
    assert scaled_rank(hexapod, hexapod.nominal, V)[0] == 24


# --------------------------------------------------------------------------- calibration
SIGMA_POSITION = 0.002      # mm  (6-D tracker)
SIGMA_ANGLE = 5e-6          # rad
SIGMA_ENCODER = 0.001       # mm


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_calibration_recovers_truth(hexapod, seed):
    mech = hexapod
    targets = mech.random_poses(150, 100 + seed)
    sim = mechcal.simulate(mech, targets, machine_seed=seed, seed=seed)    # exact readings
    truth_error = sim.d_true - mech.nominal
    assert np.abs(truth_error).min() >= 0.05 and np.abs(truth_error).max() <= 0.5
    rng = np.random.default_rng([seed, 1])
    sv = np.array([SIGMA_POSITION] * 3 + [SIGMA_ANGLE] * 3)
    V = sim.targets + rng.normal(0.0, 1.0, targets.shape) * sv
    S = sim.S_true + rng.normal(0.0, SIGMA_ENCODER, sim.S_true.shape)
    data = from_arrays(mech, S, V)
    sigma = {**dict(zip(mech.output_names, sv)), **dict.fromkeys(mech.input_names, SIGMA_ENCODER)}
    with warnings.catch_warnings():
        warnings.simplefilter("error", mechcal.RankDeficiencyWarning)
        r = mechcal.calibrate(mech, data, sigma=sigma)
    assert r.success, r.message
    assert r.rank == 42 and r.null_space == ()
    assert 0.8 < r.sigma_hat < 1.2
    z = np.abs(r.d - sim.d_true) / r.std_error
    worst = int(np.argmax(z))
    assert z.max() < Z_MAX, f"{r.parameter_names[worst]}: {z.max():.2f} standard errors off"
    assert np.sqrt(np.mean((r.d - sim.d_true) ** 2)) < 0.2 * np.sqrt(np.mean(truth_error**2))


def test_calibration_with_simulate_noise(hexapod):
    """The plain simulation: one noise level (0.002) on every output, exact leg readings."""
    mech = hexapod
    targets = mech.random_poses(100, 42)
    sim = mechcal.simulate(mech, targets, noise=0.002, machine_seed=5, seed=6)
    r = mechcal.calibrate(mech, sim.data, sigma=dict.fromkeys(mech.output_names, 0.002))
    assert r.rank == 42
    z = np.abs(r.d - sim.d_true) / r.std_error
    assert z.max() < Z_MAX


def test_seven_leg_calibration(hexapod7):
    """49 parameters from measured poses; the redundant leg needs encoder sigma for whitening."""
    mech = hexapod7
    targets = mech.random_poses(150, 7)
    sim = mechcal.simulate(mech, targets, noise=SIGMA_POSITION, encoder_noise=SIGMA_ENCODER,
                           machine_seed=7, seed=8)
    # simulate puts one noise level on all outputs: the angles get 0.002 rad
    sigma = {**dict.fromkeys(mech.output_names, SIGMA_POSITION),
             **dict.fromkeys(mech.input_names, SIGMA_ENCODER)}
    r = mechcal.calibrate(mech, sim.data, sigma=sigma)
    assert r.rank == 49
    assert (np.abs(r.d - sim.d_true) / r.std_error).max() < Z_MAX


# --------------------------------------------------------------------------- registration
def test_registered_by_hook():
    from mechcal.mechanisms import hexapod as module
    from mechcal.plugins import Registrar

    registrar = Registrar()
    module.mechcal_register(registrar)
    assert [cls for _, cls in registrar.pending] == [Hexapod]


def test_load_mechanism(monkeypatch, mechcal_cache_dir):
    """``load_mechanism('hexapod')`` once registered (the built-in plugin entry is
    patched in here if mechcal.plugins does not list it yet)."""
    from mechcal import plugins

    monkeypatch.setitem(plugins.BUILTIN_PLUGINS, "hexapod", "mechcal.mechanisms.hexapod")
    plugins.registry.cache_clear()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", plugins.PluginWarning)
            mech = mechcal.load_mechanism("hexapod")
            mech7 = mechcal.load_mechanism("hexapod", legs=7)
        assert isinstance(mech, Hexapod) and mech.shape["p"] == 42
        assert mech7.shape == {"p": 49, "r": 7, "q": 6, "m": 7}
        with pytest.raises(UserError, match="unknown option 'arms'"):
            mechcal.load_mechanism("hexapod", arms=3)
    finally:
        plugins.registry.cache_clear()
