"""``mechcal command``: the calibrated model's inputs for targets, their predicted error, the region."""

from __future__ import annotations

import csv

import numpy as np
import pytest
from _cli_util import assert_user_error, snapshot
from _results_util import stored_map

import mechcal
from mechcal.core.commanding import Region, predicted_error
from mechcal.simulation import pin_plate


def write_targets(path, names, values, *, units="# units: length=mm", pose=None, extra=()):
    """A targets CSV: ``units`` comment, optional pose labels, the columns, ``extra`` lines after row 2."""
    lines = [units] if units else []
    lines.append(",".join((["pose"] if pose is not None else []) + list(names)))
    for i, row in enumerate(values):
        cells = ([str(pose[i])] if pose is not None else []) + [repr(float(v)) for v in row]
        lines.append(",".join(cells))
        if i == 1:
            lines.extend(extra)
    path.write_text("\n".join(lines) + "\n")
    return path


def read_commands(path):
    """``(units comment, header, rows as floats)`` of a commands file."""
    text = path.read_text().splitlines()
    units = next(t for t in text if t.startswith("# units:"))
    body = [t for t in text if not t.startswith("#")]
    rows = list(csv.reader(body))
    return units, rows[0], np.array(rows[1:], float)


def calibrated(results_dir, trijoint):
    """The identified parameters from parameters.csv (independent of load_results)."""
    with open(results_dir / "parameters.csv", encoding="utf-8") as f:
        table = {r["name"]: float(r["identified"]) for r in csv.DictReader(f)}
    return np.array([table[n] for n in trijoint.parameter_names])


def test_commands_bring_the_calibrated_model_to_the_targets(cli, example_results, trijoint, tmp_path):
    rng = np.random.default_rng(1)
    T = np.vstack([pin_plate(trijoint), rng.uniform([-500, -400], [500, 400], (50, 2))])
    pose = np.arange(len(T)) * 3 + 7
    targets = write_targets(tmp_path / "targets.csv", ["xV", "yV"], T * 1000, units="# units: length=um",
                            pose=pose)
    proc = cli("command", example_results, targets, "-o", tmp_path / "commands.csv", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == "" and f"({len(T)} commands)" in proc.stdout
    units, header, rows = read_commands(tmp_path / "commands.csv")
    assert units == "# units: length=um, angle=rad"
    assert header == ["pose", "s12", "s15", "predicted_error_um", "outside_calibrated", "outside_travel"]
    assert np.array_equal(rows[:, 0], pose)
    d = calibrated(example_results, trijoint)
    S = rows[:, 1:3] / 1000                       # the commands in um, as the targets
    reached = trijoint.forward(d, S)
    assert np.abs(reached - T).max() < 1e-9      # mm
    assert not rows[:, 4].any()
    # The predicted error: 1-sigma radial, um-level (2 um probing noise, 99 poses).
    assert 0.1 < rows[:, 3].min() and rows[:, 3].max() < 5.0


def test_predicted_error_is_the_spread_of_the_position_over_the_parameters(example_results):
    """Monte Carlo: parameters drawn from their covariance move the commanded position by the prediction."""
    loaded = mechcal.load_results(example_results)
    mech, d, C = loaded.mechanism, loaded.d, loaded.covariance
    T = np.array([[-550.0, -450.0], [0.0, 0.0], [500.0, 300.0], [-200.0, 420.0]])
    c = loaded.command(T)
    draws = np.random.default_rng(7).multivariate_normal(d, C, size=4000)
    moved = np.array([mech.forward(dk, c.inputs) for dk in draws]) - mech.forward(d, c.inputs)
    radial = np.sqrt((moved**2).sum(axis=2).mean(axis=0))
    # 4000 draws: the RMS of a radial distance is within a few per cent of its expectation.
    assert np.allclose(c.predicted_error, radial, rtol=0.05)
    assert np.isnan(c.remaining_error) and c.compensation == "none"
    # At the calibration poses, their RMS is the results' predicted positioning error
    # (mechcal.core.accuracy, computed when the results were written, at the measured inputs: the
    # commands for the measured outputs differ from them by the residuals, um in a metre).
    at_poses = loaded.command(loaded.calibration_outputs).predicted_error
    assert np.sqrt(np.mean(at_poses**2)) == pytest.approx(loaded.attrs["predicted_positioning_rms"],
                                                          rel=1e-5)


def test_outside_the_calibrated_region_is_flagged_and_warned(cli, example_results, tmp_path):
    T = [[0.0, 0.0], [-560.0, 0.0], [200.0, 460.0], [550.5, 450.5], [100.0, 100.0]]
    targets = write_targets(tmp_path / "targets.csv", ["xV", "yV"], T)
    proc = cli("command", example_results, targets, "-o", tmp_path / "commands.csv", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "mechcal: warning: 2 of 5 targets outside the calibrated region (the convex hull" in proc.stderr
    _, header, rows = read_commands(tmp_path / "commands.csv")
    # 550.5, 450.5: half a millimetre past the plate's corner, within the margin (0.1% of 1.1 m).
    assert list(rows[:, header.index("outside_calibrated")]) == [0, 1, 1, 0, 0]
    assert header[0] == "pose" and list(rows[:, 0]) == [0, 1, 2, 3, 4]


def test_outside_the_workspace_is_an_error_naming_the_line(cli, example_results, tmp_path):
    T = [[0.0, 0.0], [10.0, 10.0], [0.0, 3000.0], [0.0, 0.0], [0.0, -3000.0]]
    targets = write_targets(tmp_path / "targets.csv", ["xV", "yV"], T, extra=["", "# a comment"])
    before = snapshot(tmp_path)
    proc = cli("command", example_results, targets, "-o", tmp_path / "commands.csv", cwd=tmp_path)
    # lines: 1 units, 2 header, 3-4 rows, 5 blank, 6 comment, 7-9 rows
    assert_user_error(proc, tmp_path, before, ["targets.csv: line 7", "2 target(s) outside the workspace",
                                                "lines 7, 9"])


@pytest.mark.parametrize("case, needles", [
    ("no-units", ["length unit not declared", "# units:"]),
    ("missing-column", ["line 2", "missing column(s) 'yV'"]),
    ("unknown-column", ["line 2", "unknown column 'zV'"]),
    ("bad-cell", ["line 4", "'abc' is not a number"]),
    ("partial-start", ["line 2", "start values need every input column", "'s15' missing"]),
])
def test_bad_targets_write_nothing(cli, example_results, tmp_path, case, needles):
    path = tmp_path / "targets.csv"
    if case == "no-units":
        write_targets(path, ["xV", "yV"], [[0.0, 0.0]], units=None)
    elif case == "missing-column":
        write_targets(path, ["xV"], [[0.0]])
    elif case == "unknown-column":
        write_targets(path, ["xV", "yV", "zV"], [[0.0, 0.0, 0.0]])
    elif case == "bad-cell":
        path.write_text("# units: length=mm\nxV,yV\n0,0\nabc,1\n")
    else:
        write_targets(path, ["xV", "yV", "s12"], [[0.0, 0.0, 900.0]])
    before = snapshot(tmp_path)
    proc = cli("command", example_results, path, "-o", tmp_path / "out" / "commands.csv", cwd=tmp_path)
    assert_user_error(proc, tmp_path, before, ["targets.csv", *needles], outdir=tmp_path / "out")


def test_not_a_results_directory(cli, tmp_path):
    write_targets(tmp_path / "targets.csv", ["xV", "yV"], [[0.0, 0.0]])
    before = snapshot(tmp_path)
    proc = cli("command", tmp_path / "nowhere", "targets.csv", "-o", "commands.csv", cwd=tmp_path)
    assert_user_error(proc, tmp_path, before, ["nowhere: no such results directory"])


def test_a_redundant_arm_needs_start_values(cli, serial_results, tmp_path):
    res, Q = serial_results
    loaded = mechcal.load_results(res)
    T = loaded.forward(Q[:10] + 0.05)                         # reachable targets near known poses
    targets = write_targets(tmp_path / "targets.csv", ["x", "y", "z"], T)
    before = snapshot(tmp_path)
    proc = cli("command", res, targets, "-o", tmp_path / "commands.csv", cwd=tmp_path)
    assert_user_error(proc, tmp_path, before, ["has 6 inputs for 3 commanded outputs",
                                                "cannot be commanded without start values", "q1, q2"])
    start = write_targets(tmp_path / "start.csv", ["x", "y", "z", "q1", "q2", "q3", "q4", "q5", "q6"],
                          np.column_stack([T, Q[:10]]), units="# units: length=mm, angle=rad")
    proc = cli("command", res, start, "-o", tmp_path / "commands.csv", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    _, header, rows = read_commands(tmp_path / "commands.csv")
    assert header[1:7] == ["q1", "q2", "q3", "q4", "q5", "q6"]
    reached = loaded.mechanism.forward(loaded.d, rows[:, 1:7])
    assert np.abs(reached - T).max() < 1e-9
    assert np.abs(rows[:, 1:7] - Q[:10]).max() < 0.5        # the solution near the start


def test_compensated_commands_apply_the_stored_map(compensated_results):
    """A residual map in output space: the calibrated model is sent to t - e(t), e rebuilt here from
    the map's stored centres and values (scipy's RBFInterpolator, as the map is defined)."""
    mech = mechcal.load_mechanism("trijoint_900h")
    loaded = mechcal.load_results(compensated_results)
    assert loaded.compensation is not None and loaded.compensation.method == "residual_map"
    T = pin_plate(mech) * 0.9
    c = loaded.command(T)
    assert c.compensation == "residual_map" and np.isfinite(c.remaining_error)
    e = stored_map(loaded, T)
    assert np.abs(loaded.forward(c.inputs) - (T - e)).max() < 1e-9
    plain = loaded.command(T, compensate=False)
    assert np.abs(loaded.forward(plain.inputs) - T).max() < 1e-9
    assert np.all(c.total_error > c.predicted_error)




def test_region_is_the_convex_hull():
    """The hull's facets against scipy's Delaunay triangulation (find_simplex), in 2-D and 3-D."""
    from scipy.spatial import Delaunay

    rng = np.random.default_rng(2)
    for k in (2, 3):
        P = rng.normal(size=(60, k))
        region = Region.of(P, range(k))
        assert region.method == "convex hull"
        Q = rng.normal(size=(4000, k)) * 1.5
        inside = Delaunay(P).find_simplex(Q) >= 0
        dist = np.max(Q @ region.facets[:, :-1].T + region.facets[:, -1], axis=1)
        clear = np.abs(dist) > 2 * region.margin          # away from the boundary, the same answer
        assert np.array_equal(region.inside(Q)[clear], inside[clear])
        assert region.inside(P).all()
    flat = Region.of(np.column_stack([rng.normal(size=(30, 2)), np.zeros(30)]), range(3))
    assert flat.method == "bounding box" and "fewer than 3 dimensions" in flat.why


def test_predicted_error_against_finite_differences(trijoint):
    """G = -(df/dv)^-1 df/dd against moving d and solving the forward kinematics again."""
    d = trijoint.nominal
    S = trijoint.inverse(d, pin_plate(trijoint)[::10])
    V = trijoint.forward(d, S)
    _, jd, _, jv = trijoint.evaluate(d, S, V)
    C = np.diag(np.linspace(1e-6, 1e-5, len(d)))
    use = np.ones(len(d), bool)
    h = 1e-6
    G = np.stack([(trijoint.forward(d + h * e, S) - trijoint.forward(d - h * e, S)) / (2 * h)
                  for e in np.eye(len(d))], axis=2)
    expected = np.sqrt(np.einsum("nip,pq,niq->n", G, C, G))
    assert np.allclose(predicted_error(jd, jv, C, use, [0, 1]), expected, rtol=1e-6)
