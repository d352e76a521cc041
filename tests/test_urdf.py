"""The urdf mechanism: names, design, forward kinematics against yourdfpy, Jacobians, generated code."""

from __future__ import annotations

import numpy as np
import pytest
from _urdf_util import ARM, ARM_OPTIONS, mixed_chain, with_values, write, yourdfpy_points

from mechcal.errors import UserError
from mechcal.testing import central_differences


def load(path, **options):
    import mechcal

    return mechcal.load_mechanism("urdf", path, **options)


@pytest.fixture(scope="module")
def mixed(tmp_path_factory):
    return write(tmp_path_factory.mktemp("urdf"), mixed_chain())


def perturbed(mech, seed, size=(2e-3, 3e-3)):
    """Corrections and frames of manufacturing size, tool point or markers some cm off the tip."""
    rng = np.random.default_rng(seed)
    kinds = np.array(mech.parameter_kinds)
    d = mech.nominal + np.where(kinds == "length", size[0], size[1]) * rng.uniform(-1, 1, kinds.size)
    for names in mech.point_parameters:
        for n in names:
            d[mech.parameter_names.index(n)] += rng.uniform(-0.08, 0.08)
    return d


# ----------------------------------------------------------------------------- names and design
def test_names_kinds_ranges_and_frames_of_the_example_arm():
    mech = load(ARM, **ARM_OPTIONS)
    joints = [f"joint_{i}" for i in range(1, 7)]
    assert mech.input_names == tuple(joints)
    assert mech.output_names == ("x", "y", "z")
    expected = [f"{j}_{k}" for j in joints for k in ("x", "y", "z", "rx", "ry", "rz", "offset")]
    expected += ["base_x", "base_y", "base_z", "base_rz", "base_ry", "base_rx", "tool_x", "tool_y", "tool_z"]
    assert mech.parameter_names == tuple(expected)
    assert (mech.length_unit, mech.angle_unit) == ("m", "rad")
    assert not mech.nominal.any()                           # the URDF's own model: every correction 0
    # <limit>s are the travel; the continuous joint_6 has none
    assert mech.input_ranges == {"joint_1": (-2.9, 2.9), "joint_2": (-1.9, 1.4), "joint_3": (-2.4, 2.4),
                                 "joint_4": (-3.0, 3.0), "joint_5": (-2.8, 2.8)}
    assert mech.frames.base == ("base_x", "base_y", "base_z", "base_rz", "base_ry", "base_rx")
    assert [p.parameters for p in mech.frames.points] == [("tool_x", "tool_y", "tool_z")]
    assert mech.chain.fixed == ("wrist_3_to_flange", "flange_to_tool0")
    assert mech.design.extras["urdf"]["sha256"] and mech.design.extras["urdf"]["text"] == ARM.read_text()


def test_markers_pose_and_marker_points():
    points = [[0.06, 0.0, 0.03], [-0.03, 0.05, 0.03], [-0.03, -0.05, 0.05]]
    mech = load(ARM, **ARM_OPTIONS, markers=3, marker_points=points)
    assert mech.output_names == ("x1", "y1", "z1", "x2", "y2", "z2", "x3", "y3", "z3")
    assert [p.outputs for p in mech.frames.points] == [("x1", "y1", "z1"), ("x2", "y2", "z2"),
                                                      ("x3", "y3", "z3")]
    nominal = dict(zip(mech.parameter_names, mech.nominal))
    assert [[nominal[f"marker{k}_{c}"] for c in "xyz"] for k in (1, 2, 3)] == points
    pose = load(ARM, **ARM_OPTIONS, measure="pose")
    assert pose.output_names == ("x", "y", "z", "rx", "ry", "rz")
    assert pose.parameter_names[-6:] == ("tool_x", "tool_y", "tool_z", "tool_rz", "tool_ry", "tool_rx")
    assert pose.frames.points[0].rotation_outputs == ("rx", "ry", "rz")


@pytest.mark.parametrize("options,words", [
    ({"markers": 0}, ["options.markers", "must be >= 1, got 0"]),
    ({"markers": 2, "measure": "pose"}, ["measure: pose needs markers: 1"]),
    ({"markers": 2, "marker_points": [[0, 0, 0.1]]}, ["1 point(s) for markers: 2"]),
    ({"markers": 2, "marker_points": [[0, 0, 0.1], [0, 0, 0.1]]}, ["points 1 and 2 are the same"]),
    ({"marker_points": [[0, 0]]}, ["options.marker_points"]),
    ({"tip": "nowhere"}, ["'nowhere' is no link", "options.tip"]),
    ({"base": "tool0", "tip": "base_link"}, ["is not below base", "options.tip"]),
    ({"tip": "base_link"}, ["is the base link"]),
    ({"colour": "red"}, ["options", "colour"]),
])
def test_bad_options_are_one_line_naming_the_key(options, words):
    with pytest.raises(UserError) as info:
        load(ARM, **{**ARM_OPTIONS, **options})
    text = str(info.value)
    assert "\n" not in text
    for w in words:
        assert w in text, text


def test_base_and_tip_are_required():
    with pytest.raises(UserError, match="options.tip"):
        load(ARM, base="base_link")
    with pytest.raises(UserError, match="no default design"):
        load(None)


def test_fixed_joints_fold_and_a_branch_off_the_chain_is_ignored(mixed):
    mech = load(mixed, base="world", tip="tool")
    assert mech.input_names == ("j1", "j2", "j3", "j4")
    assert mech.input_kinds == ("angle", "length", "angle", "angle")
    kinds = dict(zip(mech.parameter_names, mech.parameter_kinds))
    assert kinds["j2_offset"] == "length" and kinds["j1_offset"] == "angle"
    assert mech.chain.fixed == ("mount", "bracket", "flange")
    assert mech.input_ranges == {"j1": (-2.5, 2.5), "j2": (-0.2, 0.4), "j3": (-1.5, 1.5)}
    axis = mech.chain.joints[1].axis
    assert np.isclose(np.linalg.norm(axis), 1.0, atol=1e-15)


# ----------------------------------------------------------------------------- kinematics
@pytest.mark.parametrize("case", ["arm", "arm_world", "mixed", "mixed_pose", "arm_markers"])
def test_forward_kinematics_match_yourdfpy(case, mixed):
    """The chain's points (and tool rotation) agree with yourdfpy's own forward kinematics to 1e-12 m."""
    from mechcal.core.rotations import rotvec_to_matrix

    path, base, tip, extra = {"arm": (ARM, "base_link", "tool0", {}),
                              "arm_world": (ARM, "world", "flange", {}),
                              "mixed": (mixed, "world", "tool", {}),
                              "mixed_pose": (mixed, "base", "l4", {"measure": "pose"}),
                              "arm_markers": (ARM, "base_link", "tool0", {"markers": 4})}[case]
    mech = load(path, base=base, tip=tip, **extra)
    rng = np.random.default_rng(3)
    d = mech.nominal.copy()
    for names in mech.point_parameters:           # points a few cm off the tip, base frame elsewhere
        for n in names:
            d[mech.parameter_names.index(n)] = rng.uniform(-0.1, 0.1)
    d = with_values(mech, {**dict(zip(mech.parameter_names, d)), "base_x": 0.4, "base_y": -1.2,
                           "base_z": 0.3, "base_rz": 2.1, "base_ry": -0.3, "base_rx": 0.7})
    S = mech.random_inputs(40, rng)
    V = mech.forward(d, S)
    points, rotations = yourdfpy_points(path, mech, d, S, base, tip)
    k = 3 * len(mech.point_parameters)
    assert np.abs(V[:, :k] - points).max() <= 1e-12
    if mech.measure == "pose":
        from mechcal.core.rotations import rpy_to_matrix

        p = dict(zip(mech.parameter_names, d))
        tool = rpy_to_matrix(p["tool_rx"], p["tool_ry"], p["tool_rz"])
        assert np.abs(rotvec_to_matrix(*V[:, 3:].T) - rotations @ tool).max() <= 1e-12


@pytest.mark.parametrize("options", [{}, {"measure": "pose"}, {"markers": 3}])
def test_jacobians_match_central_differences(options, mixed):
    """df/dd, df/dv and df/ds of the generated code against central differences, away from the nominal."""
    mech = load(mixed, base="world", tip="tool", **options)
    rng = np.random.default_rng(7)
    d = perturbed(mech, 1)
    S = mech.random_inputs(10, rng)
    V = mech.forward(d, S)
    V[:, :3] += rng.normal(0, 1e-3, (len(S), 3))          # not at the model: f != 0
    f, Jd, Js, Jv = mech.derivatives(d, S, V)
    nd = central_differences(lambda x: mech.f(x, S, V), d)
    nv = central_differences(lambda x: mech.f(d, S, x), V)
    ns = central_differences(lambda x: mech.f(d, x, V), S)
    for J, N in ((Jd, nd), (Jv, nv), (Js, ns)):
        assert np.abs(J - N).max() <= 1e-7 * max(1.0, np.abs(J).max())


@pytest.mark.slow
def test_generated_code_matches_the_generic_sympy_derivation(tmp_path):
    """The closed-form derivatives agree with sympy's own differentiation of the same chain (the
    symbolic helper's :func:`derive`, evaluated by lambdify: its CSE would take minutes)."""
    import sympy as sp
    from _urdf_util import joint, robot

    from mechcal.mechanisms import chain_code, symbolic

    path = write(tmp_path, robot(["b", "a", "c", "t"], [
        joint("q1", "revolute", "b", "a", xyz="0.1 0 0.2", rpy="0 0 0.4", axis="0 0.6 0.8", limit=(-2, 2)),
        joint("fx", "fixed", "a", "c", xyz="0 0.3 0"),
        joint("q2", "prismatic", "c", "t", xyz="0 0 0.1", axis="1 0 0", limit=(0, 0.5))]))
    helpers = {h.__name__: h for h in chain_code._HELPERS}
    for tip, measure in (("t", "position"), ("a", "pose")):
        mech = load(path, base="b", tip=tip, measure=measure)
        ex = symbolic.derive(mech)
        d_, s_, v_ = ex["symbols"]
        args = [*d_.values(), *s_.values(), *v_.values()]
        rng = np.random.default_rng(2)
        d = perturbed(mech, 4)
        S = mech.random_inputs(9, rng)
        V = mech.forward(d, S) + rng.normal(0, 1e-3, (9, mech.shape["q"]))
        f, Jd, Js, Jv = mech.derivatives(d, S, V)
        mine = {"f": f, "dd": Jd, "dv": Jv, "ds": Js}
        for key in ("f", "dd", "dv", "ds"):
            fn = sp.lambdify(args, ex[key], modules=[helpers, "numpy"], cse=False)
            ref = np.array([np.asarray(fn(*d, *S[i], *V[i]), float).reshape(mine[key].shape[1:])
                            for i in range(len(S))])
            np.testing.assert_allclose(mine[key], ref, rtol=1e-11, atol=1e-11 * max(1.0, np.abs(ref).max()))


def test_population_of_designs_matches_one_by_one(mixed):
    mech = load(mixed, base="world", tip="tool", markers=2)
    rng = np.random.default_rng(0)
    D = np.stack([perturbed(mech, k) for k in range(3)])
    S = mech.random_inputs(6, rng)
    V = mech.forward(D[0], S)
    f, J, _ = mech.f_and_df_dd_batch(D, S, V)
    for k in range(3):
        fk, Jk = mech.f_and_df_dd(D[k], S, V)
        np.testing.assert_allclose(f[k], fk, rtol=0, atol=1e-15)
        np.testing.assert_allclose(J[k], Jk, rtol=0, atol=1e-15)


def test_inverse_kinematics_reaches_the_targets():
    mech = load(ARM, **ARM_OPTIONS, measure="pose")
    rng = np.random.default_rng(5)
    S = mech.random_inputs(5, rng) * 0.3
    V = mech.forward(mech.nominal, S)
    back = mech.inverse(mech.nominal, V, S0=S + 0.05)
    np.testing.assert_allclose(mech.forward(mech.nominal, back), V, atol=1e-9)


@pytest.mark.slow
def test_plugins_check_through_the_command_line(cli, tmp_path):
    res = cli("plugins", "--check", "urdf", "--design", ARM, "--option", "base=base_link",
              "--option", "tip=tool0", "--option", "markers=2", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    out = res.stdout[res.stdout.index("check of mechanism 'urdf'"):]
    for label in ("df/dd", "df/dv", "df/ds", "forward kinematics", "consistency"):
        assert any(line.split()[:1] == [label.split()[0]] and "OK" in line for line in out.splitlines()), out
    assert out.rstrip().endswith("urdf: OK")
    res = cli("plugins", "--check", "urdf", cwd=tmp_path)       # no design: says what to give
    assert res.returncode == 2 and "give the robot's URDF" in res.stdout + res.stderr


@pytest.mark.slow
def test_simulated_robot_end_to_end(tmp_path, cli):
    """simulate a URDF robot (random joint values within its limits), then calibrate it with a pipeline:
    the calibrated model predicts the simulated true machine (its truth file) at new poses to the noise."""
    import shutil

    import yaml

    shutil.copyfile(ARM, tmp_path / "arm6.urdf")
    options = ["--option", "base=base_link", "--option", "tip=tool0", "--option", "measure=pose"]
    res = cli("simulate", "-m", "urdf", "--design", "arm6.urdf", *options, "--targets", "random", "--n", "40",
              "--noise", "10um", "--angle-noise", "20urad", "--machine-seed", "4", "--seed", "1",
              "-o", "cal.csv", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    truth = yaml.safe_load((tmp_path / "cal.truth.yaml").read_text())
    assert truth["targets"]["kind"] == "random inputs" and truth["design"] == "arm6.urdf"
    (tmp_path / "pipeline.yaml").write_text(
        "mechanism: {name: urdf, design: arm6.urdf, options: {base: base_link, tip: tool0, measure: pose}}\n"
        "data: {calibration: cal.csv}\nparameters: {free: identifiable}\n"
        "weights: {sigma: {x: 1.0e-5, y: 1.0e-5, z: 1.0e-5, rx: 2.0e-5, ry: 2.0e-5, rz: 2.0e-5}}\n"
        "output: {directory: results}\n", encoding="utf-8")
    res = cli("run", "pipeline.yaml", "--no-report", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith("Verdict: the fit explains the data")
    import mechcal

    loaded = mechcal.load_results(tmp_path / "results")
    mech = loaded.mechanism
    d_true = np.array([truth["d_true"][n] for n in mech.parameter_names])
    S = mech.random_inputs(300, np.random.default_rng(11))
    err = np.abs(mech.forward(loaded.d, S)[:, :3] - mech.forward(d_true, S)[:, :3]).max()
    before = np.abs(mech.forward(loaded.d_nominal, S)[:, :3] - mech.forward(d_true, S)[:, :3]).max()
    assert err < 5e-5 < before, (err, before)

