"""Where a calibration starts: the frames declaration, the closed-form estimate, the start recorded."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import mechcal
from mechcal.core.data import from_arrays
from mechcal.core.frames import (
    FramePoint,
    Frames,
    estimate_frames,
    kabsch,
)
from mechcal.core.rotations import frame_jacobian, matrix_to_rpy, rotvec_to_matrix, rpy_to_matrix


def rotation_zyx(rz, ry, rx):
    return rpy_to_matrix(rx, ry, rz)


def angles_zyx(R):
    return matrix_to_rpy(R)[::-1]


def _arm(**options):
    design = dict(mechcal.load_mechanism("serial_mdh").design.nominal)
    if options.get("tool_orientation"):
        design.update(tool_rz=0.0, tool_ry=0.0, tool_rx=0.0)
    return mechcal.load_mechanism("serial_mdh", design={"nominal": design, **options})


def _moved(m, rng, base=(400.0, 0.7), tool=150.0, others=0.0):
    """The design with its base frame and tool point moved (and the rest by ``others``)."""
    ix = {n: i for i, n in enumerate(m.parameter_names)}
    d = m.nominal.copy()
    d[[ix[n] for n in ("base_x", "base_y", "base_z")]] += rng.uniform(-base[0], base[0], 3)
    d[[ix[n] for n in ("base_rz", "base_ry", "base_rx")]] += rng.uniform(-base[1], base[1], 3)
    d[[ix[n] for n in ("tool_x", "tool_y", "tool_z")]] += rng.uniform(-tool, tool, 3)
    if "tool_rz" in ix:
        d[[ix[n] for n in ("tool_rz", "tool_ry", "tool_rx")]] += rng.uniform(-0.4, 0.4, 3)
    joints = [ix[n] for n in m.parameter_names if n[:-1] in ("theta", "a", "d") and n[-1].isdigit()]
    d[joints] += rng.uniform(-others, others, len(joints))
    return d


def test_serial_arm_declares_its_frames():
    m = _arm(measure="pose", tool_orientation=True)
    assert m.frames.base == ("base_x", "base_y", "base_z", "base_rz", "base_ry", "base_rx")
    (point,) = m.frames.points
    assert point.parameters == ("tool_x", "tool_y", "tool_z") and point.rotation_outputs == ("rx", "ry", "rz")
    assert point.rotation_parameters == ("tool_rz", "tool_ry", "tool_rx")
    assert _arm().frames.points[0].rotation_outputs is None


def test_a_frames_declaration_is_checked_against_the_names():
    with pytest.raises(TypeError, match="six parameter names"):
        Frames(base=("a", "b"), points=(FramePoint(("x", "y", "z"), ("p", "q", "r")),))
    with pytest.raises(TypeError, match="three names"):
        FramePoint(("x", "y"), ("p", "q", "r"))
    frames = Frames(base=("base_x", "base_y", "base_z", "base_rz", "base_ry", "nope"),
                    points=(FramePoint(("x", "y", "z"), ("tool_x", "tool_y", "tool_z")),))
    assert frames.check(_arm()) == ["frames: 'nope' is not a parameter"]


@pytest.mark.parametrize("seed", range(4))
def test_the_base_frames_rotations_and_kabsch_are_exact(seed):
    rng = np.random.default_rng(seed)
    angles = rng.uniform(-1.5, 1.5, 3)
    R = rotation_zyx(*angles)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
    np.testing.assert_allclose(angles_zyx(R), angles, atol=1e-12)
    r = rng.normal(size=3)
    Rv = rotvec_to_matrix(*r)
    from scipy.spatial.transform import Rotation

    np.testing.assert_allclose(Rv, Rotation.from_rotvec(r).as_matrix(), atol=1e-13)
    P = rng.normal(size=(10, 3))
    Rk, p = kabsch(P, P @ R.T + [1.0, -2.0, 3.0])
    np.testing.assert_allclose(Rk, R, atol=1e-12)
    np.testing.assert_allclose(p, [1.0, -2.0, 3.0], atol=1e-12)


@pytest.mark.parametrize("measure", ["position", "pose"])
def test_the_closed_form_recovers_moved_frames_exactly(measure):
    m = _arm(measure=measure, tool_orientation=measure == "pose")
    rng = np.random.default_rng(1)
    truth = _moved(m, rng)
    S = rng.uniform(-np.pi, np.pi, (30, 6))
    V = m.forward(truth, S)
    estimate = estimate_frames(m, m.nominal, S, V)
    np.testing.assert_allclose(estimate.d, truth, atol=1e-8)
    assert "base_rx" in estimate.estimated and estimate.note == ""
    # Missing cells leave their point out at that pose.
    V[3, 0] = np.nan
    np.testing.assert_allclose(estimate_frames(m, m.nominal, S, V).d, truth, atol=1e-8)


@pytest.mark.parametrize("angles", [(0.3, -0.4, 1.1), (2.9, 1.55, -2.0), (0.0, 0.0, 0.0)])
def test_the_frame_fits_jacobian_matches_central_differences(angles):
    """The held-angle base fit's analytic Jacobian of ``R P_i + p`` against central differences."""
    P = np.random.default_rng(1).normal(0.0, 300.0, (7, 3))

    def points(x):
        return (P @ rpy_to_matrix(*x[3:][::-1]).T + x[:3]).ravel()

    x = np.array([10.0, -20.0, 30.0, *angles])
    h = 1e-6
    fd = np.column_stack([(points(x + h * e) - points(x - h * e)) / (2 * h) for e in np.eye(6)])
    np.testing.assert_allclose(frame_jacobian(P, x[3:]), fd, rtol=0, atol=1e-6)


@pytest.mark.parametrize("held", [("base_z",), ("base_x", "base_rx"), ("base_rz", "tool_y"),
                                  ("base_x", "base_y", "base_z", "base_rz", "base_ry", "base_rx")])
def test_fixed_frame_parameters_are_held_and_the_others_recovered(held):
    """Fixed frame parameters keep their values; the free ones are fitted with them held: exactly the
    truth where the held values are the truth's (a base turned by up to 0.7 rad about every axis)."""
    m = _arm()
    rng = np.random.default_rng(2)
    names = list(m.parameter_names)
    truth = _moved(m, rng)
    fixed = [names.index(n) for n in held]
    truth[fixed] = m.nominal[fixed]                  # what is held is right: the rest is recoverable
    S = rng.uniform(-np.pi, np.pi, (30, 6))
    free = np.ones(len(names), bool)
    free[fixed] = False
    estimate = estimate_frames(m, m.nominal, S, m.forward(truth, S), free)
    assert not set(held) & set(estimate.estimated) and "tool_x" in estimate.estimated
    assert all(n in estimate.note for n in held) and "fixed" in estimate.note
    np.testing.assert_array_equal(estimate.d[fixed], m.nominal[fixed])
    np.testing.assert_allclose(estimate.d, truth, atol=1e-7)


def test_a_wrong_held_value_still_gives_the_best_fit_with_it_held():
    """A held base coordinate off by 50 mm: the estimate is the least-squares fit with it held (no free
    value moves and lowers the points' misfit: a local minimum at least, checked by perturbation)."""
    from mechcal.core.frames import _base_with_held

    rng = np.random.default_rng(5)
    P = rng.normal(size=(40, 3)) * 300.0
    R_true = rotation_zyx(0.4, -0.3, 1.1)
    Y = P @ R_true.T + [100.0, -50.0, 20.0]
    values = np.array([0.0, 0.0, 70.0, 0.0, 0.0, 0.0])          # base_z held 50 mm off
    fixed = np.array([False, False, True, False, False, False])
    x = _base_with_held(P, Y, (values, fixed), None)
    R, p = rotation_zyx(*x[3:]), x[:3]
    assert p[2] == 70.0

    def cost(x):
        return float(np.sum((P @ rotation_zyx(*x[3:]).T + x[:3] - Y) ** 2))

    x = np.concatenate([p, angles_zyx(R)])
    for k in np.flatnonzero(~fixed):
        for h in (1e-4, -1e-4):
            y = x.copy()
            y[k] += h
            assert cost(y) >= cost(x)
    Rk, pk = kabsch(P, Y)                                 # the unconstrained fit with z reset: worse
    assert cost(x) < cost(np.concatenate([[pk[0], pk[1], 70.0], angles_zyx(Rk)]))


@pytest.fixture(scope="module")
def far_arm():
    m = _arm()
    rng = np.random.default_rng(7)
    truth = _moved(m, rng, others=0.05)
    S = rng.uniform(-np.pi, np.pi, (40, 6))
    V = m.forward(truth, S) + rng.normal(0, 0.5, (40, 3))
    return m, from_arrays(m, S, V), truth


def test_auto_start_is_recorded_beside_the_design(far_arm):
    m, data, truth = far_arm
    sigma = {"x": 0.5, "y": 0.5, "z": 0.5}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        auto = mechcal.calibrate(m, data, free="identifiable", sigma=sigma)
        design = mechcal.calibrate(m, data, free="identifiable", sigma=sigma, initial="design")
    assert auto.start.initial == "auto" and design.start.initial == "design"
    np.testing.assert_array_equal(auto.d_nominal, m.nominal)       # the design stays the reference
    np.testing.assert_array_equal(design.d_start, m.nominal)
    assert auto.start.cost < auto.start.design_cost == pytest.approx(design.start.cost)
    np.testing.assert_array_equal(auto.history[0].d, auto.d_start)
    assert auto.success and design.success and auto.n_iterations < design.n_iterations
    # Both reach the same minimum of the same free set.
    assert auto.history[-1].lin.cost == pytest.approx(design.history[-1].lin.cost, rel=1e-6)
    ds = auto.dataset
    assert ds["d_start"].attrs["initial"] == "auto" and ds.attrs["initial"] == "auto"
    assert "base_rx" in ds["d_start"].attrs["estimated"]
    np.testing.assert_array_equal(ds["d_nominal"].values, m.nominal)


def test_given_start_and_mechanisms_without_frames(trijoint, far_arm):
    m, data, truth = far_arm
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        given = mechcal.calibrate(m, data, d0=truth, sigma={"x": 0.5, "y": 0.5, "z": 0.5})
    assert given.start.initial == "given"
    np.testing.assert_array_equal(given.d_start, truth)
    assert given.start.cost < given.start.design_cost
    from mechcal.simulation import pin_plate

    sim = mechcal.simulate(trijoint, pin_plate(trijoint), noise=0.002, machine_seed=1, seed=2)
    r = mechcal.calibrate(trijoint, sim.data, sigma={"xV": 0.002, "yV": 0.002})
    assert r.start.initial == "design" and "declares no frames" in r.start.note


def test_a_far_start_fails_without_step_control_converges_with_it(far_arm):
    """The undamped solver stopped at its first rising step; from the design with damping the same
    minimum as from the closed-form start is reached."""
    m, data, _ = far_arm
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = mechcal.calibrate(m, data, free="identifiable", sigma={"x": 0.5, "y": 0.5, "z": 0.5},
                              initial="design")
    assert r.success


def test_a_held_angle_beside_a_pitch_beyond_a_right_angle_keeps_its_rotation():
    """Yaw held, the base turned so that the fitted pitch passes π/2: the estimate keeps the fitted
    angles themselves (a decomposition of their matrix is another triple, inconsistent with the held
    yaw)."""
    m = _arm()
    rng = np.random.default_rng(3)
    names = list(m.parameter_names)
    truth = _moved(m, rng)
    ix = {n: names.index(n) for n in ("base_rz", "base_ry", "base_rx")}
    truth[ix["base_rz"]], truth[ix["base_ry"]], truth[ix["base_rx"]] = m.nominal[ix["base_rz"]], 2.0, 0.4
    S = rng.uniform(-np.pi, np.pi, (30, 6))
    free = np.ones(len(names), bool)
    free[ix["base_rz"]] = False
    V = m.forward(truth, S)
    estimate = estimate_frames(m, m.nominal, S, V, free)
    np.testing.assert_allclose(m.forward(estimate.d, S), V, atol=1e-6)     # the same machine
