"""``mechcal export``: the calibrated design file, a compensation table and URDF, each read back."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from _cli_util import assert_user_error, snapshot
from _results_util import stored_map

import mechcal
from mechcal.core.rotations import matrix_to_rpy as _rpy
from mechcal.io.exports import read_table_csv, urdf_xml
from mechcal.results.export import urdf_joints
from mechcal.simulation import pin_plate


def test_design_loads_back_as_the_calibrated_model(cli, example_results, trijoint, tmp_path):
    proc = cli("export", example_results, "--format", "design", "-o", tmp_path / "calibrated.yaml",
               cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    loaded = mechcal.load_results(example_results)
    mech = mechcal.load_mechanism("trijoint_900h", design=tmp_path / "calibrated.yaml")
    assert np.array_equal(mech.nominal, loaded.d)                       # bit for bit
    assert dict(mech.design.options) == dict(trijoint.design.options)
    assert mech.design.extras["pin_plate"] == trijoint.design.extras["pin_plate"]
    S = trijoint.inverse(loaded.d, pin_plate(trijoint) * 0.95)
    V = trijoint.forward(loaded.d, S) + 0.003
    f_ref = trijoint.f(loaded.d, S, V)
    assert np.allclose(mech.f(mech.nominal, S, V), f_ref, rtol=1e-12, atol=1e-12 * np.abs(V).max())


def test_design_of_a_mechanism_file_loads_back(cli, xy_table_results, tmp_path):
    res, folder, result = xy_table_results
    proc = cli("export", res, "-f", "design", "-o", tmp_path / "d.yaml", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    mech = mechcal.load_mechanism(symbolic=folder / "xy_table.yaml", design=tmp_path / "d.yaml")
    assert np.array_equal(mech.nominal, result.d)


def test_table_is_the_correction_a_nominal_controller_adds(cli, example_results, trijoint, tmp_path):
    proc = cli("export", example_results, "--format", "table", "--nodes", "6", "5", "-o",
               tmp_path / "table.csv", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    text = (tmp_path / "table.csv").read_text()
    assert "# units: length=mm, angle=rad" in text and "xV,yV,dxV,dyV" in text
    table = read_table_csv(tmp_path / "table.csv")
    assert table.axes == ("xV", "yV") and [len(n) for n in table.nodes] == [6, 5]
    assert table.nodes[0][0] == -550.0 and table.nodes[1][-1] == 450.0      # the plate, rounded
    # Independently: IK of the calibrated model, FK of the nominal one (the built-in mechanism).
    d = mechcal.load_results(example_results).d
    X, Y = np.meshgrid(*table.nodes, indexing="ij")
    T = np.column_stack([X.ravel(), Y.ravel()])
    expected = trijoint.forward(trijoint.nominal, trijoint.inverse(d, T)) - T
    at_nodes = table.interpolate(T)
    for j, name in enumerate(("dxV", "dyV")):
        assert np.allclose(table.corrections[name].ravel(), expected[:, j], rtol=0, atol=1e-12)
        assert np.allclose(at_nodes[name], expected[:, j], rtol=0, atol=1e-12)
    # A controller with the nominal model, told t + c(t), moves the calibrated machine to t.
    c = np.column_stack([at_nodes["dxV"], at_nodes["dyV"]])
    S = trijoint.inverse(trijoint.nominal, T + c)
    assert np.abs(trijoint.forward(d, S) - T).max() < 1e-9
    # Between the nodes the table interpolates the smooth map linearly: its error falls as the
    # square of the spacing (here against a table of half the spacing, made through the API).
    from mechcal.io.exports import table_csv
    from mechcal.results.export import compensation_table

    axes, grid, corr, _, outside = compensation_table(mechcal.load_results(example_results), nodes=[11, 9])
    assert not outside.any()                                 # the plate's box: inside the poses' hull
    (tmp_path / "fine.csv").write_bytes(table_csv(axes, grid, corr, ["grid: xV, yV"]))
    fine = read_table_csv(tmp_path / "fine.csv")
    P = np.random.default_rng(0).uniform([-550, -450], [550, 450], (300, 2))
    exact = trijoint.forward(trijoint.nominal, trijoint.inverse(d, P)) - P

    def rms(t):
        a = t.interpolate(P)
        return np.sqrt(np.mean((a["dxV"] - exact[:, 0]) ** 2 + (a["dyV"] - exact[:, 1]) ** 2))

    assert 3.0 < rms(table) / rms(fine) < 5.0


def test_table_by_spacing_and_range(cli, example_results, tmp_path):
    proc = cli("export", example_results, "-f", "table", "--spacing", "100", "--range", "-500", "500",
               "-400", "400", "-o", tmp_path / "t.csv", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    table = read_table_csv(tmp_path / "t.csv")
    assert np.array_equal(table.nodes[0], np.arange(-500.0, 501.0, 100.0))
    assert np.array_equal(table.nodes[1], np.arange(-400.0, 401.0, 100.0))


def test_table_nodes_outside_the_calibrated_region_are_flagged(cli, example_results, tmp_path):
    """Beyond the calibration poses the table extrapolates: a warning with the count, a flag per node."""
    proc = cli("export", example_results, "-f", "table", "--nodes", "5", "5", "--range", "-600", "600",
               "-500", "500", "-o", tmp_path / "t.csv", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "16 of 25 nodes outside the calibrated region" in proc.stderr, proc.stderr
    text = (tmp_path / "t.csv").read_text().splitlines()
    header = next(line for line in text if not line.startswith("#")).split(",")
    rows = [line.split(",") for line in text[text.index(",".join(header)) + 1:]]
    flags = np.array([float(r[header.index("outside_calibrated")]) for r in rows]).reshape(5, 5)
    border = np.ones((5, 5), bool)
    border[1:-1, 1:-1] = False
    assert np.array_equal(flags.astype(bool), border)
    assert "outside_calibrated" not in read_table_csv(tmp_path / "t.csv").corrections


@pytest.mark.parametrize("args, needles", [
    (["-f", "table"], ["spacing or its number of nodes"]),
    (["-f", "table", "--nodes", "3", "--range", "0", "1"], ["--range needs low and high for each of the 2"]),
    (["-f", "table", "--nodes", "3", "--range", "0", "9000", "0", "3000"],
     ["outside the workspace", "--range"]),
    (["-f", "urdf"], ["URDF is exported for serial arms", "trijoint_900h"]),
    (["-f", "design", "--nodes", "3"], ["are for --format table"]),
])
def test_export_errors_write_nothing(cli, example_results, tmp_path, args, needles):
    before = snapshot(tmp_path)
    proc = cli("export", example_results, *args, "-o", tmp_path / "out" / "f", cwd=tmp_path)
    assert_user_error(proc, tmp_path, before, needles, outdir=tmp_path / "out")


def _urdf_fk(path, q):
    """Tool positions (mm) of a URDF by yourdfpy (an independent parser and forward kinematics)."""
    yourdfpy = pytest.importorskip("yourdfpy")
    robot = yourdfpy.URDF.load(str(path), build_scene_graph=True, load_meshes=False)
    names = robot.actuated_joint_names
    out = []
    for row in q:
        robot.update_cfg(dict(zip(names, row)))
        out.append(robot.get_transform("tool", "world"))
    return np.array(out)


def test_urdf_reproduces_the_calibrated_arm(cli, serial_results, tmp_path):
    res, Q = serial_results
    proc = cli("export", res, "--format", "urdf", "-o", tmp_path / "arm.urdf", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    loaded = mechcal.load_results(res)
    q = np.vstack([Q[:20], np.random.default_rng(9).uniform(-math.pi, math.pi, (20, 6))])
    H = _urdf_fk(tmp_path / "arm.urdf", q)
    assert np.abs(H[:, :3, 3] * 1000 - loaded.forward(q)).max() < 1e-9       # mm


def test_urdf_of_prismatic_joints_tool_frames_and_gimbal_lock(tmp_path):
    """A P and R arm measured in pose, with alpha = pi/2 and theta = pi/2 (the rpy's gimbal lock)."""
    design = {"joints": ["R", "P", "R", "R"], "measure": "pose", "tool_orientation": True,
              "nominal": {**{f"{k}{i}": v for i in range(1, 5)
                             for k, v in zip(("alpha", "a", "theta", "d"),
                                             (0.3 * i, 50.0 * i, -0.2 * i, 20.0))},
                          "alpha3": math.pi / 2, "theta3": math.pi / 2, "alpha4": -math.pi / 2,
                          "theta4": -math.pi / 2 + 1e-7,
                          "base_x": 100.0, "base_y": -50.0, "base_z": 300.0, "base_rz": 0.4, "base_ry": -0.3,
                          "base_rx": 0.2, "tool_x": 10.0, "tool_y": 20.0, "tool_z": 80.0, "tool_rz": 0.1,
                          "tool_ry": 0.7, "tool_rx": -1.2}}
    mech = mechcal.load_mechanism("serial_mdh", design=design)
    q = np.random.default_rng(4).uniform(-1.0, 1.0, (15, 4)) * np.array([1.0, 100.0, 1.0, 1.0])
    loaded = SimpleNamespace(mechanism=mech, d=mech.nominal, calibration_inputs=q)
    path = tmp_path / "arm.urdf"
    path.write_bytes(urdf_xml("arm", urdf_joints(loaded)))
    H = _urdf_fk(path, q / np.array([1.0, 1000.0, 1.0, 1.0]))              # prismatic joints in m
    V = mech.forward(mech.nominal, q)
    assert np.abs(H[:, :3, 3] * 1000 - V[:, :3]).max() < 1e-9
    from scipy.spatial.transform import Rotation

    assert np.allclose(Rotation.from_matrix(H[:, :3, :3]).as_rotvec(), V[:, 3:], atol=1e-12)


def _rot(axis, angle) -> np.ndarray:
    """An axis rotation written out (independent of mechcal's)."""
    c, s = math.cos(angle), math.sin(angle)
    return {"x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
            "y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
            "z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])}[axis]


def test_rpy_reproduces_rotations_also_at_the_gimbal_lock():
    rng = np.random.default_rng(0)
    cases = [(_rot("x", a) @ _rot("z", t)) for a, t in rng.uniform(-math.pi, math.pi, (200, 2))]
    cases += [_rot("x", s * math.pi / 2) @ _rot("z", u * math.pi / 2 + e) for s in (1, -1) for u in (1, -1)
              for e in (0.0, 1e-9, -1e-7)]
    for R in cases:
        r, p, y = _rpy(R)
        assert np.abs(_rot("z", y) @ _rot("y", p) @ _rot("x", r) - R).max() < 1e-15 * 8


def test_table_of_compensated_results_reproduces_the_map_at_the_nodes(cli, compensated_results, trijoint,
                                                                        tmp_path):
    """With a residual map in output space the table's correction at each node is FK_nom(IK_cal(t - e(t)))
    - t, e rebuilt here from the map's stored centres and values (scipy's RBFInterpolator)."""
    proc = cli("export", compensated_results, "-f", "table", "--nodes", "6", "5", "--range", "-500", "500",
               "-400", "400", "-o", tmp_path / "t.csv", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    table = read_table_csv(tmp_path / "t.csv")
    loaded = mechcal.load_results(compensated_results)
    X, Y = np.meshgrid(*table.nodes, indexing="ij")
    T = np.column_stack([X.ravel(), Y.ravel()])
    e = stored_map(loaded, T)
    expected = trijoint.forward(trijoint.nominal, trijoint.inverse(loaded.d, T - e)) - T
    for j, name in enumerate(("dxV", "dyV")):
        assert np.allclose(table.corrections[name].ravel(), expected[:, j], rtol=0, atol=1e-9)
    assert np.abs(e).max() > 1e-4                       # the map is not nothing: > 0.1 um somewhere


def test_table_by_spacing_covers_the_range_ends_included(cli, example_results, tmp_path):
    """Spacing 300 over the plate's -550...550: the nodes run to 550 (a last interval of 200, said)."""
    proc = cli("export", example_results, "-f", "table", "--spacing", "300", "-o", tmp_path / "t.csv",
               cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    table = read_table_csv(tmp_path / "t.csv")
    assert table.nodes[0].tolist() == [-550.0, -250.0, 50.0, 350.0, 550.0]
    assert table.nodes[1].tolist() == [-450.0, -150.0, 150.0, 450.0]           # 300 divides 900
    grid = next(line for line in (tmp_path / "t.csv").read_text().splitlines() if line.startswith("# grid:"))
    assert "5 x 4 nodes" in grid and "spacing 300 mm" in grid, grid
    assert "last interval shorter" in grid and "xV 200 mm (350 to 550)" in grid and "yV" not in grid[
        grid.index("shorter"):], grid
    # The end nodes are corrected like any other: the same as a table with exactly those nodes.
    d = mechcal.load_results(example_results).d
    trijoint = mechcal.load_mechanism("trijoint_900h")
    T = np.array([[550.0, 450.0], [550.0, -450.0]])
    expected = trijoint.forward(trijoint.nominal, trijoint.inverse(d, T)) - T
    at = table.interpolate(T)
    assert np.allclose(np.column_stack([at["dxV"], at["dyV"]]), expected, rtol=0, atol=1e-12)


def test_table_nodes_are_written_with_the_decimals_of_the_range_and_spacing(cli, example_results, tmp_path):
    """A range like a plugin's random poses' (-99.3 ... 99.4): -99.3, -49.3, 0.7, 50.7, 99.4."""
    from mechcal.results.export import spaced_nodes

    assert spaced_nodes(-99.3, 99.4, 50.0).tolist() == [-99.3, -49.3, 0.7, 50.7, 99.4]
    assert spaced_nodes(0.0, 1.0, 0.25).tolist() == [0.0, 0.25, 0.5, 0.75, 1.0]       # divides: no extra
    assert spaced_nodes(-1.0, 1.0, 0.3).tolist() == [-1.0, -0.7, -0.4, -0.1, 0.2, 0.5, 0.8, 1.0]
    proc = cli("export", example_results, "-f", "table", "--spacing", "50", "--range", "-99.3", "99.4",
               "-450", "450", "-o", tmp_path / "t.csv", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    rows = [line for line in (tmp_path / "t.csv").read_text().splitlines() if not line.startswith("#")]
    xs = [r.split(",")[0] for r in rows[1:]]
    assert list(dict.fromkeys(xs)) == ["-99.3", "-49.3", "0.7", "50.7", "99.4"]
    assert read_table_csv(tmp_path / "t.csv").nodes[1].tolist() == [float(v) for v in range(-450, 451, 50)]
