"""Orientations: the conversions (property tests) and the one header step of every reader."""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mechcal.core.rotations import (
    matrix_to_rpy,
    quaternion_to_matrix,
    quaternion_to_rotvec,
    rotvec_to_matrix,
    rotvec_to_quaternion,
    rpy_to_matrix,
    rpy_to_quaternion,
    rpy_to_rotvec,
)
from mechcal.errors import UserError

angle = st.floats(-4 * math.pi, 4 * math.pi, allow_nan=False)
unit = st.floats(-1.0, 1.0, allow_nan=False)


@st.composite
def quaternions(draw):
    q = np.array([draw(unit) for _ in range(4)])
    n = np.linalg.norm(q)
    if n < 1e-3:
        q, n = np.array([1.0, 0.0, 0.0, 0.0]), 1.0
    return q / n


# ----------------------------------------------------------------------------- conversions
@given(angle, angle, angle)
def test_rpy_gives_the_rotation_rz_ry_rx(roll, pitch, yaw):
    """Roll-pitch-yaw through the quaternion equals Rz(yaw) Ry(pitch) Rx(roll) multiplied out."""
    R = rpy_to_matrix(roll, pitch, yaw)
    np.testing.assert_allclose(rotvec_to_matrix(*rpy_to_rotvec(roll, pitch, yaw)), R, atol=1e-13)
    np.testing.assert_allclose(quaternion_to_matrix(*rpy_to_quaternion(roll, pitch, yaw)), R, atol=1e-13)


@given(quaternions())
def test_quaternion_and_its_negative_are_one_rotation(q):
    r1, r2 = np.array(quaternion_to_rotvec(*q)), np.array(quaternion_to_rotvec(*(-q)))
    assert np.isfinite(r1).all() and np.linalg.norm(r1) <= math.pi + 1e-12
    np.testing.assert_allclose(rotvec_to_matrix(*r1), rotvec_to_matrix(*r2), atol=1e-13)
    np.testing.assert_allclose(rotvec_to_matrix(*r1), quaternion_to_matrix(*q), atol=1e-13)
    if q[0] != 0:                       # away from pi the vector itself is the same
        np.testing.assert_allclose(r1, r2, atol=1e-13)


@given(unit, unit, unit, st.floats(0.0, math.pi, allow_nan=False))
def test_rotation_vector_round_trip_through_the_quaternion(x, y, z, t):
    axis = np.array([x, y, z])
    if np.linalg.norm(axis) < 1e-3:
        axis = np.array([0.0, 0.0, 1.0])
    r = axis / np.linalg.norm(axis) * t
    back = np.array(quaternion_to_rotvec(*rotvec_to_quaternion(*r)))
    if t < math.pi - 1e-6:
        np.testing.assert_allclose(back, r, atol=1e-12)
    np.testing.assert_allclose(rotvec_to_matrix(*back), rotvec_to_matrix(*r), atol=1e-12)


@given(angle, st.floats(-1.5707, 1.5707), angle)
def test_matrix_to_rpy_reproduces_the_matrix(roll, pitch, yaw):
    R = rpy_to_matrix(roll, pitch, yaw)
    np.testing.assert_allclose(rpy_to_matrix(*matrix_to_rpy(R)), R, atol=1e-13)


@pytest.mark.parametrize("axis", [(1, 0, 0), (0, 1, 0), (0, 0, 1), (1, 1, 0), (0.6, 0, -0.8)])
def test_a_half_turn_is_never_nan(axis):
    a = np.array(axis, float) / np.linalg.norm(axis)
    for q in ((0.0, *a), (-0.0, *(-a)), (1e-17, *a), (-1e-17, *a)):
        r = np.array(quaternion_to_rotvec(*q))
        assert np.isfinite(r).all()
        np.testing.assert_allclose(np.linalg.norm(r), math.pi, atol=1e-12)
        np.testing.assert_allclose(rotvec_to_matrix(*r), quaternion_to_matrix(*q), atol=1e-12)
    r = np.array(rpy_to_rotvec(math.pi, 0.0, 0.0))
    np.testing.assert_allclose(np.abs(r), [math.pi, 0, 0], atol=1e-12)
    r = np.array(rpy_to_rotvec(0.0, 0.0, 0.0))
    assert (r == 0).all()


@settings(max_examples=50)
@given(st.floats(1e-300, 1e-6), unit, unit, unit)
def test_tiny_rotations_keep_their_direction(t, x, y, z):
    axis = np.array([x, y, z])
    if np.linalg.norm(axis) < 1e-3:
        axis = np.array([1.0, 0.0, 0.0])
    r = axis / np.linalg.norm(axis) * t
    back = np.array(quaternion_to_rotvec(*rotvec_to_quaternion(*r)))
    np.testing.assert_allclose(back, r, rtol=1e-12, atol=1e-12 * t)      # components may be subnormal


# ----------------------------------------------------------------------------- the readers
@pytest.fixture(scope="module")
def pose_arm():
    import mechcal

    return mechcal.load_mechanism("serial_mdh", measure="pose")


def pose_data(mech, n=6, seed=0):
    rng = np.random.default_rng(seed)
    S = rng.uniform(-2, 2, (n, 6))
    V = mech.forward(mech.nominal, S)
    V[0, 3:] = [math.pi, 0.0, 0.0]                    # a half turn: the model need not reach it
    return S, V


def forms(V):
    """The orientation of ``V`` as roll-pitch-yaw (deg) and as quaternions (with signs flipped)."""
    R = rotvec_to_matrix(*V[:, 3:].T)
    rpy = np.degrees([matrix_to_rpy(m) for m in R])
    q = np.column_stack(rotvec_to_quaternion(*V[:, 3:].T))
    q[1::2] *= -1
    return rpy, q


def write_csv(path, header, rows, units="# units: length=mm, angle=deg"):
    lines = [units, ",".join(header)] + [",".join(repr(float(x)) for x in row) for row in rows]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def three_files(tmp_path, mech):
    S, V = pose_data(mech)
    rpy, q = forms(V)
    joints = [f"q{i}" for i in range(1, 7)]
    Sd = np.degrees(S)
    files = {
        "rotation_vector": write_csv(tmp_path / "rv.csv", joints + ["x", "y", "z", "rx", "ry", "rz"],
                                     np.column_stack([Sd, V[:, :3], np.degrees(V[:, 3:])])),
        "rpy": write_csv(tmp_path / "rpy.csv", [*joints, "x", "y", "z", "yaw", "pitch", "roll"],
                         np.column_stack([Sd, V[:, :3], rpy[:, ::-1]])),
        "quaternion": write_csv(tmp_path / "q.csv", joints + ["qx", "qy", "qz", "qw", "x", "y", "z"],
                                np.column_stack([Sd, q[:, 1:], q[:, 0], V[:, :3]])),
    }
    return S, V, files


def same_rotations(V1, V2, atol=1e-12):
    np.testing.assert_allclose(rotvec_to_matrix(*V1[:, 3:].T), rotvec_to_matrix(*V2[:, 3:].T), atol=atol)


def test_measurements_in_three_forms_read_alike(tmp_path, pose_arm):
    import mechcal

    S, V, files = three_files(tmp_path, pose_arm)
    for form, path in files.items():
        data = mechcal.read_measurements(path, pose_arm)
        assert data.orientation == form
        np.testing.assert_allclose(data.S, S, atol=1e-12)
        np.testing.assert_allclose(data.V[:, :3], V[:, :3], atol=1e-9)
        same_rotations(data.V, V)
        assert np.isfinite(data.V).all()


def test_netcdf_measurements_with_roll_pitch_yaw_and_quaternions(tmp_path, pose_arm):
    import xarray as xr

    import mechcal

    S, V = pose_data(pose_arm)
    rpy, q = forms(V)
    base = {f"q{i}": ("pose", S[:, i - 1], {"units": "rad"}) for i in range(1, 7)}
    base.update({c: ("pose", V[:, j], {"units": "mm"}) for j, c in enumerate("xyz")})
    for name, extra in (("rpy", {n: ("pose", np.radians(rpy[:, j]), {"units": "rad"})
                                 for j, n in enumerate(("roll", "pitch", "yaw"))}),
                        ("quaternion", {n: ("pose", q[:, j], {"units": "1"})
                                        for j, n in enumerate(("qw", "qx", "qy", "qz"))})):
        path = tmp_path / f"{name}.nc"
        xr.Dataset({**base, **extra}).to_netcdf(path)
        data = mechcal.read_measurements(path, pose_arm)
        assert data.orientation == name
        same_rotations(data.V, V)


@pytest.mark.parametrize("header,words", [
    (["x", "y", "z", "rx", "ry", "rz", "roll", "pitch", "yaw"], ["two forms", "'rx'", "'roll'"]),
    (["x", "y", "z", "roll", "pitch"], ["missing column(s) 'yaw'", "roll pitch yaw"]),
    (["x", "y", "z", "qw", "qx", "qy"], ["missing column(s) 'qz'"]),
    (["x", "y", "z", "qw", "qx", "qy", "qz", "yaw"], ["two forms"]),
])
def test_mixed_or_partial_forms_are_refused_at_the_header(tmp_path, pose_arm, header, words):
    import mechcal

    path = write_csv(tmp_path / "bad.csv", [f"q{i}" for i in range(1, 7)] + header,
                     [[0.0] * (6 + len(header))])
    with pytest.raises(UserError) as info:
        mechcal.read_measurements(path, pose_arm)
    text = str(info.value)
    assert "bad.csv: line 2" in text
    for w in words:
        assert w in text, text


def test_a_quaternion_off_unit_norm(tmp_path, pose_arm):
    import mechcal

    S, V = pose_data(pose_arm, n=4)
    _, q = forms(V)
    joints = [f"q{i}" for i in range(1, 7)]
    q[2] *= 1 + 5e-7                                     # within 1e-6: normalised
    ok = write_csv(tmp_path / "ok.csv", joints + ["x", "y", "z", "qw", "qx", "qy", "qz"],
                   np.column_stack([np.degrees(S), V[:, :3], q]), units="# units: length=mm, angle=deg")
    same_rotations(mechcal.read_measurements(ok, pose_arm).V, V, atol=1e-9)
    q[3] *= 1.001
    bad = write_csv(tmp_path / "bad.csv", joints + ["x", "y", "z", "qw", "qx", "qy", "qz"],
                    np.column_stack([np.degrees(S), V[:, :3], q]), units="# units: length=mm, angle=deg\n# a")
    with pytest.raises(UserError, match=r"bad.csv: line 7: quaternion .* has norm 1.001"):
        mechcal.read_measurements(bad, pose_arm)


def test_quaternions_need_no_angle_unit(tmp_path, pose_arm):
    """Joints in rad by the pipeline's units; the quaternion has none, the file declares only lengths."""
    import mechcal

    S, V = pose_data(pose_arm, n=3)
    _, q = forms(V)
    header = [f"q{i}" for i in range(1, 7)] + ["x", "y", "z", "qw", "qx", "qy", "qz"]
    path = write_csv(tmp_path / "q.csv", header, np.column_stack([S, V[:, :3], q]),
                     units="# units: length=mm")
    with pytest.raises(UserError, match="angle unit not declared"):       # the joints are angles
        mechcal.read_measurements(path, pose_arm)
    data = mechcal.read_measurements(path, pose_arm, units={"angle": "rad"})
    same_rotations(data.V, V)


def test_targets_and_commands_files_take_the_forms(tmp_path, pose_arm):
    from mechcal.io.commands import read_targets
    from mechcal.io.targets import read_columns

    S, V, files = three_files(tmp_path, pose_arm)
    for path in files.values():
        same_rotations(read_columns(path, pose_arm).values, V)
        targets = read_targets(path, pose_arm)
        same_rotations(targets.values, V)
        np.testing.assert_allclose(targets.start, S, atol=1e-12)
        # as a file of inputs the orientation columns are ignored, whatever their form
        np.testing.assert_allclose(read_columns(path, pose_arm, "inputs").values, S, atol=1e-12)


def test_a_mechanism_without_orientation_refuses_its_columns(tmp_path):
    import mechcal

    mech = mechcal.load_mechanism("serial_mdh")                      # position only
    header = [f"q{i}" for i in range(1, 7)] + ["x", "y", "z", "roll", "pitch", "yaw"]
    path = write_csv(tmp_path / "p.csv", header, [[0.0] * 12])
    with pytest.raises(UserError, match="unknown column 'roll'"):
        mechcal.read_measurements(path, mech)


def test_the_form_is_recorded_in_the_results(tmp_path, cli):
    """A pose calibration from roll-pitch-yaw data: results.nc says so (attribute orientation_form)."""
    import mechcal

    mech = mechcal.load_mechanism("serial_mdh", measure="pose")
    rng = np.random.default_rng(1)
    S = rng.uniform(-2, 2, (40, 6))
    V = mech.forward(mech.nominal + rng.normal(0, 1e-3, mech.nominal.size), S)
    V[:, :3] += rng.normal(0, 1e-3, (40, 3))
    rpy, _ = forms(V)
    write_csv(tmp_path / "cal.csv", [f"q{i}" for i in range(1, 7)] + ["x", "y", "z", "roll", "pitch", "yaw"],
              np.column_stack([np.degrees(S), V[:, :3], rpy]))
    (tmp_path / "pipeline.yaml").write_text(
        "mechanism: {name: serial_mdh, options: {measure: pose}}\ndata: {calibration: cal.csv}\n"
        "parameters: {free: identifiable}\noutput: {directory: results}\n", encoding="utf-8")
    res = cli("run", "pipeline.yaml", "--no-report", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        loaded = mechcal.load_results(tmp_path / "results")
    assert loaded.attrs["orientation_form"] == "rpy"


@pytest.mark.slow
def test_design_candidates_take_the_forms(tmp_path, cli):
    """mechcal design observability: the same targets as rx ry rz and as roll pitch yaw say the same."""
    import shutil

    import mechcal

    arm = Path(__file__).resolve().parents[1] / "examples" / "urdf_arm" / "arm6.urdf"
    shutil.copyfile(arm, tmp_path / "arm6.urdf")
    mech = mechcal.load_mechanism("urdf", arm, base="base_link", tip="tool0", measure="pose")
    rng = np.random.default_rng(3)
    S = mech.random_inputs(30, rng)
    V = mech.forward(mech.nominal + rng.normal(0, 1e-4, mech.nominal.size), S)
    write_csv(tmp_path / "cal.csv", [*mech.input_names, "x", "y", "z", "rx", "ry", "rz"],
              np.column_stack([S, V]), units="# units: length=m, angle=rad")
    (tmp_path / "pipeline.yaml").write_text(
        "mechanism: {name: urdf, design: arm6.urdf, options: {base: base_link, tip: tool0, measure: pose}}\n"
        "data: {calibration: cal.csv}\nparameters: {free: identifiable}\noutput: {directory: results}\n",
        encoding="utf-8")
    T = mech.forward(mech.nominal, rng.uniform(-0.2, 0.2, (12, 6)))   # inverse kinematics from zeros
    rpy, _ = forms(T)
    write_csv(tmp_path / "rv.csv", ["x", "y", "z", "rx", "ry", "rz"],
              np.column_stack([T[:, :3], np.degrees(T[:, 3:])]), units="# units: length=m, angle=deg")
    write_csv(tmp_path / "rpy.csv", ["x", "y", "z", "roll", "pitch", "yaw"], np.column_stack([T[:, :3], rpy]),
              units="# units: length=m, angle=deg")
    out = {}
    for name in ("rv.csv", "rpy.csv"):
        res = cli("design", "observability", "pipeline.yaml", "--candidates", name, cwd=tmp_path)
        assert res.returncode == 0, res.stderr
        out[name] = [line for line in res.stdout.splitlines() if line.startswith(("O1", "O2", "O3", "O4"))]
    assert out["rv.csv"] and out["rv.csv"] == out["rpy.csv"]
