"""The serial_mdh plugin: kinematics, derivatives, options, data, speed."""

from __future__ import annotations

import json
import time
import types
from pathlib import Path

import numpy as np
import pytest

from mechcal.testing import central_differences

# Parameter names, truth and a few poses copied from the UR10-like benchmark.
BENCHMARK = Path(__file__).resolve().parent / "data" / "ur10_conventions.json"


# ----------------------------------------------------------------------------- helpers
def make_arm(joints="RRRRRR", measure="position", tool_orientation=False, seed=None):
    """A serial_mdh arm: the UR10 design for 6R, else a generic design (random if seeded)."""
    from mechcal.mechanisms.serial_mdh import SerialMDH

    if joints == "RRRRRR" and seed is None and not tool_orientation:
        base = SerialMDH.default_design()
        design = {"nominal": dict(base.nominal), "joints": list(joints), "measure": measure}
        return SerialMDH.from_design(design)
    rng = np.random.default_rng(seed or 0)
    nominal = {}
    for i in range(1, len(joints) + 1):
        nominal.update({f"alpha{i}": rng.uniform(-1.5, 1.5), f"a{i}": rng.uniform(-300, 300),
                        f"theta{i}": rng.uniform(-3, 3), f"d{i}": rng.uniform(-200, 200)})
    nominal.update(base_x=12.0, base_y=-30.0, base_z=45.0, base_rz=0.4, base_ry=-0.3, base_rx=0.2,
                   tool_x=40.0, tool_y=-20.0, tool_z=110.0)
    if tool_orientation:
        nominal.update(tool_rz=0.3, tool_ry=-0.2, tool_rx=0.5)
    design = {"nominal": nominal, "joints": joints, "measure": measure,
              "tool_orientation": tool_orientation}
    return SerialMDH.from_design(design)


def mdh_chain(mech, d, q):
    """Independent forward kinematics: 4x4 matrices multiplied in a loop."""
    def rx(a):
        c, s = np.cos(a), np.sin(a)
        return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])

    def ry(a):
        c, s = np.cos(a), np.sin(a)
        return np.array([[c, 0, s, 0], [0, 1, 0, 0], [-s, 0, c, 0], [0, 0, 0, 1.0]])

    def rz(a):
        c, s = np.cos(a), np.sin(a)
        return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])

    def trans(x, y, z):
        T = np.eye(4)
        T[:3, 3] = x, y, z
        return T

    n = mech.n_joints
    b = d[4 * n:4 * n + 6]
    T = trans(*b[:3]) @ rz(b[3]) @ ry(b[4]) @ rx(b[5])
    for i in range(n):
        alpha, a, theta, dist = d[4 * i:4 * i + 4]
        if mech.joints[i] == "R":
            theta = theta + q[i]
        else:
            dist = dist + q[i]
        T = T @ rx(alpha) @ trans(a, 0, 0) @ rz(theta) @ trans(0, 0, dist)
    T = T @ trans(*d[4 * n + 6:4 * n + 9])
    if mech.tool_orientation:
        t = d[4 * n + 9:4 * n + 12]
        T = T @ rz(t[0]) @ ry(t[1]) @ rx(t[2])
    return T


def random_inputs(mech, n, rng):
    lo = np.where(np.array(mech.input_kinds) == "angle", -np.pi, -300.0)
    return rng.uniform(lo, -lo, (n, mech.n_joints))


def measured(mech, d, S, rng, noise=0.3):
    V = mech.forward(d, S)
    V[:, :3] += rng.normal(0, noise, (len(S), 3))
    if mech.measure == "pose":
        V[:, 3:] += rng.normal(0, 0.02, (len(S), 3))
        # rotation vectors at and near 0 (series branch), at the switch, near pi
        V[0, 3:] = 0.0
        V[1, 3:] = [1e-9, -2e-9, 0.5e-9]
        V[2, 3:] = np.array([1.0, 2.0, -2.0]) / 3 * np.sqrt(0.1)
        V[3, 3:] = np.array([0.0, 0.6, -0.8]) * (np.pi - 1e-6)
    return V


CASES = [("RRRRRR", "position", False), ("RRRRRR", "pose", False), ("RPRRPR", "pose", False),
         ("PRP", "position", False), ("RRRRRR", "pose", True)]


# ----------------------------------------------------------------------------- derivatives
@pytest.mark.parametrize("joints,measure,tool_orientation", CASES)
def test_jacobians_match_central_differences(joints, measure, tool_orientation):
    mech = make_arm(joints, measure, tool_orientation, seed=3)
    rng = np.random.default_rng(5)
    d = mech.nominal + rng.normal(0, 0.01, mech.nominal.size)
    S = random_inputs(mech, 12, rng)
    V = measured(mech, d, S, rng)
    f, Jd, Js, Jv = mech.derivatives(d, S, V)
    f2, Jd2 = mech.f_and_df_dd(d, S, V)
    np.testing.assert_array_equal(f, f2)
    np.testing.assert_array_equal(Jd, Jd2)
    nd = central_differences(lambda x: mech.f(x, S, V), d)
    nv = central_differences(lambda x: mech.f(d, S, x), V)
    ns = central_differences(lambda x: mech.f(d, x, V), S)
    for J, N in ((Jd, nd), (Jv, nv), (Js, ns)):
        scale = np.abs(J).max(axis=(0, 1), keepdims=True)        # per column
        assert np.abs(J - N).max() <= 1e-7 * max(1.0, np.abs(J).max())
        assert (np.abs(J - N) <= 1e-7 * np.maximum(scale, 1.0)).all()


@pytest.mark.slow
@pytest.mark.parametrize("joints,measure", [("PR", "position"), ("R", "pose")])
def test_generated_code_matches_generic_sympy_derivation(joints, measure):
    """The chain-rule code agrees with the generic helper's sympy differentiation."""
    from mechcal.mechanisms import serial_mdh, symbolic

    mech = make_arm(joints, measure, seed=11)
    source = symbolic.generate_source(mech)          # constraints() and outputs() via sympy
    generic = types.ModuleType("generic_serial")
    for helper in serial_mdh._HELPERS:
        generic.__dict__[helper.__name__] = helper
    generic.__dict__["_SERIES_U"] = serial_mdh._SERIES_U
    exec(compile(source, "<generic>", "exec"), generic.__dict__)
    rng = np.random.default_rng(2)
    S = random_inputs(mech, 9, rng)
    V = measured(mech, mech.nominal, S, rng)
    # Both generated modules: f, df/dd, df/dv, df/ds (the generated code's own order).
    for a, b in zip(generic.jacobians(mech.nominal, S, V), mech._code.jacobians(mech.nominal, S, V)):
        np.testing.assert_allclose(a, b, rtol=1e-11, atol=1e-11 * max(1.0, np.abs(b).max()))
    np.testing.assert_allclose(generic.forward(mech.nominal, S), mech.forward(mech.nominal, S),
                               rtol=1e-12, atol=1e-9)
    assert generic.EXPLICIT == mech.explicit == (measure == "position")


# ----------------------------------------------------------------------------- kinematics
@pytest.mark.parametrize("joints,measure,tool_orientation", CASES)
def test_forward_matches_independent_chain(joints, measure, tool_orientation):
    from scipy.spatial.transform import Rotation

    mech = make_arm(joints, measure, tool_orientation, seed=None if joints == "RRRRRR" and
                    not tool_orientation else 4)
    rng = np.random.default_rng(8)
    d = mech.nominal + rng.normal(0, 0.01, mech.nominal.size)
    S = random_inputs(mech, 20, rng)
    V = mech.forward(d, S)
    T = np.stack([mdh_chain(mech, d, q) for q in S])
    np.testing.assert_allclose(V[:, :3], T[:, :3, 3], atol=1e-9)
    if measure == "pose":
        R = Rotation.from_rotvec(V[:, 3:]).as_matrix()
        np.testing.assert_allclose(R, T[:, :3, :3], atol=1e-12)
        assert (np.linalg.norm(V[:, 3:], axis=1) <= np.pi + 1e-12).all()
        np.testing.assert_allclose(mech.f(d, S, V), 0.0, atol=1e-9)


def test_rotation_vector_at_every_angle():
    from scipy.spatial.transform import Rotation

    from mechcal.mechanisms.serial_mdh import _rotation_vector

    s = 1 / np.sqrt(2)
    rv = np.array([[np.pi, 0, 0], [0, np.pi, 0], [0, 0, np.pi], [s * np.pi, -s * np.pi, 0],
                   [0, -s * np.pi, s * np.pi], [1e-9, 0, 2e-9], [0, 0, 0], [0.3, -2, 1],
                   [0, 0, np.pi - 1e-7], [-1.2, 0.4, 2.5]])
    R = Rotation.from_rotvec(rv).as_matrix()
    out = np.array(_rotation_vector(*[R[:, i, j] for i in range(3) for j in range(3)])).T
    back = Rotation.from_rotvec(out).as_matrix()
    np.testing.assert_allclose(back, R, atol=1e-12)
    np.testing.assert_allclose(out[5:8], rv[5:8], atol=1e-12)


def test_matches_the_benchmark_conventions():
    bench = json.loads(BENCHMARK.read_text())
    mech = make_arm()
    truth = np.concatenate([np.ravel(bench["truth"]["mdh"]), bench["truth"]["base"],
                            bench["truth"]["tool"]])
    assert tuple(bench["parameter_names"]) == mech.parameter_names
    for key in ("calibration", "validation"):
        p = mech.forward(truth, np.array(bench[key]["q"]))
        np.testing.assert_allclose(p, np.array(bench[key]["p_true"]), atol=1e-9)


def test_inverse_kinematics_local():
    rng = np.random.default_rng(1)
    pose = make_arm(measure="pose")
    S = random_inputs(pose, 6, rng)
    V = pose.forward(pose.nominal, S)
    S0 = S + rng.normal(0, 0.05, S.shape)
    np.testing.assert_allclose(pose.inverse(pose.nominal, V, S0), S, atol=1e-8)
    pos = make_arm()                                  # 6 joints, 3 coordinates: redundant
    V = pos.forward(pos.nominal, S)
    found = pos.inverse(pos.nominal, V, S0)
    np.testing.assert_allclose(pos.forward(pos.nominal, found), V, atol=1e-7)


def test_population_and_vectorised_speed():
    mech = make_arm()
    rng = np.random.default_rng(0)
    S = random_inputs(mech, 10_000, rng)
    V = measured(mech, mech.nominal, S, rng)
    mech.f_and_df_dd(mech.nominal, S[:10], V[:10])       # warm
    t = time.process_time()             # CPU seconds (all threads): a busy machine does not stretch them
    f, J = mech.f_and_df_dd(mech.nominal, S, V)
    elapsed = time.process_time() - t
    assert f.shape == (10_000, 3) and J.shape == (10_000, 3, 33)
    assert elapsed < 1.0, f"f and df/dd on 10^4 poses took {elapsed:.3f} CPU s"
    D = mech.nominal + rng.normal(0, 1e-3, (4, 33))
    fb, Jb, outside = mech.f_and_df_dd_batch(D, S[:30], V[:30])
    assert fb.shape == (4, 30, 3) and Jb.shape == (4, 30, 3, 33) and not outside.any()
    for k in range(4):
        f1, J1 = mech.f_and_df_dd(D[k], S[:30], V[:30])
        np.testing.assert_allclose(fb[k], f1, rtol=0, atol=1e-12)
        np.testing.assert_allclose(Jb[k], J1, rtol=0, atol=1e-12)


# ----------------------------------------------------------------------------- design and data
def test_names_follow_the_design():
    mech = make_arm("RPR", "pose", seed=1)
    assert mech.parameter_names[:8] == ("alpha1", "a1", "theta1", "d1", "alpha2", "a2", "theta2", "d2")
    assert mech.parameter_names[-9:] == ("base_x", "base_y", "base_z", "base_rz", "base_ry", "base_rx",
                                         "tool_x", "tool_y", "tool_z")
    assert mech.input_names == ("q1", "q2", "q3")
    assert mech.input_kinds == ("angle", "length", "angle")
    assert mech.output_names == ("x", "y", "z", "rx", "ry", "rz")
    assert mech.constraint_kinds == ("length",) * 3 + ("angle",) * 3
    ur10 = make_arm()
    assert ur10.shape == {"p": 33, "r": 6, "q": 3, "m": 3} and ur10.explicit
    assert make_arm(measure="pose", seed=2, tool_orientation=True).parameter_names[-3:] == \
        ("tool_rz", "tool_ry", "tool_rx")


def test_design_errors():
    from mechcal.errors import UserError
    from mechcal.mechanisms.serial_mdh import SerialMDH

    nominal = dict(SerialMDH.default_design().nominal)
    with pytest.raises(UserError, match="joint type"):
        SerialMDH.from_design({"nominal": nominal, "joints": ["R", "X"]})
    with pytest.raises(UserError, match="measure"):
        SerialMDH.from_design({"nominal": nominal, "measure": "orientation"})
    with pytest.raises(UserError, match="tool_orientation"):
        SerialMDH.from_design({"nominal": nominal, "tool_orientation": True})
    with pytest.raises(UserError, match="nominal value missing"):
        SerialMDH.from_design({"nominal": nominal, "joints": "RRRRRRR"})
    with pytest.raises(UserError, match="unknown parameter"):
        SerialMDH.from_design({"nominal": {**nominal, "d7": 1.0}, "joints": "RRRRRR"})
    # joints inferred from the nominal; words accepted
    assert SerialMDH.from_design({"nominal": nominal}).joints == ("R",) * 6
    words = ["revolute"] * 5 + ["prismatic"]
    assert SerialMDH.from_design({"nominal": nominal, "joints": words}).joints[-1] == "P"


def test_default_design_and_registration_hook():
    from mechcal.mechanisms import serial_mdh

    mech = serial_mdh.SerialMDH.from_design(None)
    assert mech.joints == ("R",) * 6 and mech.measure == "position"
    assert mech.nominal[mech.parameter_names.index("a3")] == pytest.approx(612.7)
    assert "manufacturing_errors" in mech.design.extras
    from mechcal.plugins import Registrar

    registrar = Registrar()
    serial_mdh.mechcal_register(registrar)
    assert [cls for _, cls in registrar.pending] == [serial_mdh.SerialMDH]
    from mechcal.plugins import check_shapes

    check_shapes(mech)


def test_reads_csv_measurements(tmp_path):
    import mechcal

    mech = make_arm(measure="pose")
    rng = np.random.default_rng(4)
    S = random_inputs(mech, 5, rng)
    V = mech.forward(mech.nominal, S)
    path = tmp_path / "poses.csv"
    cols = list(mech.input_names) + list(mech.output_names)
    rows = "\n".join(",".join(repr(float(x)) for x in row) for row in np.hstack([S, V]))
    path.write_text("# units: length=mm, angle=rad\n" + ",".join(cols) + "\n" + rows + "\n")
    data = mechcal.read_measurements(path, mech)
    np.testing.assert_allclose(data.S, S)
    np.testing.assert_allclose(data.V, V)
    np.testing.assert_allclose(mech.f(mech.nominal, data.S, data.V), 0.0, atol=1e-9)
