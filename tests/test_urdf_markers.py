"""Lost markers: empty cells of a marker's columns drop that marker's equations for that pose."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from _urdf_util import ARM, ARM_OPTIONS

from mechcal.errors import UserError

POINTS = [[0.06, 0.0, 0.03], [-0.03, 0.05, 0.03], [-0.03, -0.05, 0.05]]


@pytest.fixture(scope="module")
def arm3():
    import mechcal

    return mechcal.load_mechanism("urdf", ARM, **ARM_OPTIONS, markers=3, marker_points=POINTS)


def simulated(mech, n=30, seed=0, noise=1e-5):
    rng = np.random.default_rng(seed)
    d_true = mech.nominal + rng.uniform(-5e-4, 5e-4, mech.nominal.size)
    S = mech.random_inputs(n, rng)
    V = mech.forward(d_true, S) + rng.normal(0, noise, (n, mech.shape["q"]))
    return d_true, S, V


def write(path, mech, S, V, blank=()):
    """A CSV of the poses, with the cells ``blank`` ((row, column name)) left empty."""
    header = ["pose", *mech.input_names, *mech.output_names]
    rows = []
    for i in range(len(S)):
        cells = [str(i)] + [repr(float(x)) for x in (*S[i], *V[i])]
        for r, name in blank:
            if r == i:
                cells[header.index(name)] = ""
        rows.append(",".join(cells))
    path.write_text("# units: length=m, angle=rad\n" + ",".join(header) + "\n" + "\n".join(rows) + "\n",
                    encoding="utf-8")
    return path


def read(path, mech):
    import mechcal

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        data = mechcal.read_measurements(path, mech)
    return data, [str(w.message) for w in caught]


def test_an_empty_cell_drops_the_whole_marker_and_is_counted(tmp_path, arm3):
    _, S, V = simulated(arm3, n=8)
    data, said = read(write(tmp_path / "lost.csv", arm3, S, V, [(1, "y2"), (3, "x1"), (3, "z1"), (5, "x3")]),
                      arm3)
    lost = np.isnan(data.V)
    assert lost[1].tolist() == [False] * 3 + [True] * 3 + [False] * 3
    assert lost[3].tolist() == [True] * 3 + [False] * 6
    assert lost[5].tolist() == [False] * 6 + [True] * 3
    assert lost.sum() == 9
    np.testing.assert_array_equal(data.V[~lost], V[~lost])
    assert any("3 marker reading(s) empty in 3 of 8 poses" in s for s in said), said


def test_a_pose_with_every_marker_empty_names_its_line(tmp_path, arm3):
    _, S, V = simulated(arm3, n=5)
    blank = [(2, n) for n in ("x1", "y2", "z3")]
    with pytest.raises(UserError, match=r"all.csv: line 5: every marker is empty"):
        read(write(tmp_path / "all.csv", arm3, S, V, blank), arm3)


def test_only_marker_columns_may_be_empty(tmp_path, arm3):
    _, S, V = simulated(arm3, n=4)
    with pytest.raises(UserError, match=r"line 4: empty cell in column 'joint_2'"):
        read(write(tmp_path / "joint.csv", arm3, S, V, [(1, "joint_2")]), arm3)
    text = write(tmp_path / "nan.csv", arm3, S, V).read_text().replace(repr(float(V[0, 4])), "nan")
    (tmp_path / "nan.csv").write_text(text)
    with pytest.raises(UserError, match="not a finite number"):      # a marker's cell: empty, not NaN
        read(tmp_path / "nan.csv", arm3)


def test_the_problem_drops_exactly_those_rows(tmp_path, arm3):
    """J^T J and J^T f of the problem equal those of the rows that remain, computed by hand."""
    from mechcal.core.problem import CalibrationProblem

    d_true, S, V = simulated(arm3, n=12)
    blank = [(0, "x1"), (4, "z2"), (4, "y3"), (9, "x3")]
    data, _ = read(write(tmp_path / "lost.csv", arm3, S, V, blank), arm3)
    free = np.ones(arm3.shape["p"], bool)
    problem = CalibrationProblem(arm3, data, free)
    assert problem.n_equations == 12 * 9 - 3 * 4
    d = arm3.nominal
    lin = problem.linearize(d)
    keep = ~np.isnan(data.V)
    f, J = arm3.f_and_df_dd(d, data.S, np.where(keep, data.V, 0.0))
    rows, Jr = f[keep], J[keep]
    np.testing.assert_allclose(lin.R.T @ lin.R, Jr.T @ Jr, rtol=1e-10, atol=1e-12 * np.abs(Jr.T @ Jr).max())
    np.testing.assert_allclose(lin.R.T @ lin.qtf, Jr.T @ rows, atol=1e-12)
    np.testing.assert_allclose(lin.rss, rows @ rows, rtol=1e-10)
    residual = problem.residuals(d)
    assert (residual[~keep] == 0).all()
    np.testing.assert_allclose(residual[keep], rows, rtol=1e-12)


def test_implicit_weights_with_lost_rows(tmp_path, arm3):
    """With an input sigma (whitening by the constraints' covariance) the lost rows still drop out."""
    from mechcal.core.problem import CalibrationProblem

    _, S, V = simulated(arm3, n=6)
    data, _ = read(write(tmp_path / "lost.csv", arm3, S, V, [(2, "y1"), (3, "z3")]), arm3)
    sigma = {**{n: 1e-5 for n in arm3.output_names}, **{n: 1e-6 for n in arm3.input_names}}
    lin = CalibrationProblem(arm3, data, np.ones(arm3.shape["p"], bool), sigma).linearize(arm3.nominal)
    full = CalibrationProblem(arm3, data.subset([0, 1, 4, 5]), np.ones(arm3.shape["p"], bool), sigma)
    ref = full.linearize(arm3.nominal)
    # the complete poses alone give less information than with the partial ones
    assert np.isfinite(lin.R).all() and lin.rss > ref.rss
    assert np.linalg.slogdet(lin.R.T @ lin.R)[1] >= np.linalg.slogdet(ref.R.T @ ref.R)[1] - 1e-6


def test_netcdf_marker_variables_may_hold_nan(tmp_path, arm3):
    import xarray as xr

    import mechcal

    _, S, V = simulated(arm3, n=5)
    V[2, 4] = np.nan
    ds = xr.Dataset({**{n: ("pose", S[:, j], {"units": "rad"}) for j, n in enumerate(arm3.input_names)},
                     **{n: ("pose", V[:, j], {"units": "m"}) for j, n in enumerate(arm3.output_names)}})
    ds.to_netcdf(tmp_path / "lost.nc")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        data = mechcal.read_measurements(tmp_path / "lost.nc", arm3)
    assert np.isnan(data.V[2, 3:6]).all() and np.isfinite(np.delete(data.V, 2, axis=0)).all()
    ds["joint_1"][1] = np.nan
    ds.to_netcdf(tmp_path / "bad.nc")
    with pytest.raises(UserError, match="'joint_1' is not finite at pose index 1"):
        mechcal.read_measurements(tmp_path / "bad.nc", arm3)


def pipeline_with_blanks(folder, mech, S, V, blank, blocks):
    """``cal.csv`` with the cells ``blank`` empty, the arm's URDF, and ``pipeline.yaml`` with ``blocks``."""
    write(folder / "cal.csv", mech, S, V, blank)
    (folder / "arm6.urdf").write_bytes(ARM.read_bytes())
    (folder / "pipeline.yaml").write_text(
        "mechanism:\n  name: urdf\n  design: arm6.urdf\n"
        f"  options: {{base: base_link, tip: tool0, markers: 3, marker_points: {POINTS}}}\n"
        "data: {calibration: cal.csv}\n" + blocks + "output: {directory: results}\n", encoding="utf-8")


def test_a_pipeline_calibrates_through_lost_markers(tmp_path, cli, arm3):
    """The fit with lost readings recovers the machine as well as the noise allows; results say how many."""
    import mechcal

    d_true, S, V = simulated(arm3, n=50, seed=3)
    rng = np.random.default_rng(4)
    names = list(arm3.output_names)
    blank = [(int(i), names[int(k) * 3 + int(c)]) for i, k, c in
             zip(rng.choice(50, 15, replace=False), rng.integers(0, 3, 15), rng.integers(0, 3, 15))]
    pipeline_with_blanks(tmp_path, arm3, S, V, blank, "parameters: {free: identifiable}\n"
                         "weights: {sigma: {" + ", ".join(f"{n}: 1.0e-5" for n in names) + "}}\n")
    res = cli("run", "pipeline.yaml", "--no-report", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert "marker reading(s) empty in" in res.stderr
    assert f"(50 poses, {50 * 9 - 3 * len(set(blank))} equations)" in res.stdout     # one marker per pose
    loaded = mechcal.load_results(tmp_path / "results")          # the rebuilt model reproduces them
    assert int(loaded.attrs["lost_marker_readings"]) == len(set(blank))
    # the calibrated model predicts the true machine at new poses to a few times the noise
    S_new = arm3.random_inputs(200, np.random.default_rng(9))
    err = np.abs(loaded.mechanism.forward(loaded.d, S_new) - arm3.forward(d_true, S_new)).max()
    assert err < 6e-5, err


def test_arrays_with_lost_markers(arm3):
    """from_arrays takes NaN in a marker's coordinates (the whole marker then), nowhere else."""
    from mechcal.core.data import from_arrays

    _, S, V = simulated(arm3, n=4)
    V[1, 4] = np.nan
    data = from_arrays(arm3, S, V)
    assert np.isnan(data.V[1, 3:6]).all() and np.isfinite(np.delete(data.V, 1, axis=0)).all()
    S[2, 0] = np.nan
    with pytest.raises(UserError, match="row 2: column 'joint_1' is"):
        from_arrays(arm3, S, V)


def test_the_monte_carlo_refuses_lost_markers_by_their_name(arm3):
    """Not "the truth puts poses outside the model's domain" (the NaN of a lost marker in every draw)."""
    import mechcal
    from mechcal.core.data import from_arrays

    _, S, V = simulated(arm3, n=20)
    V[3, 0:3] = np.nan
    sigma = {n: 1e-5 for n in arm3.output_names}
    with pytest.raises(UserError, match="lost marker readings .* not supported by the Monte Carlo"):
        mechcal.monte_carlo(arm3, from_arrays(arm3, S, V), draws=5, sigma=sigma)


def test_the_weak_subspace_stage_refuses_lost_markers_by_file_and_pose(tmp_path, cli, arm3):
    """Its designs' populations and error norms take every output of every pose: lost readings are
    refused before anything runs (a pipeline: exit 2, nothing written), and by the API, naming the poses."""
    import mechcal
    from mechcal.core.data import from_arrays

    _, S, V = simulated(arm3, n=40, seed=5)
    blank = [(3, arm3.output_names[4]), (17, arm3.output_names[0])]
    pipeline_with_blanks(tmp_path, arm3, S, V, blank,
                         "subspace: {optimizer: {name: weighted_sum_ga, population: 8, evaluations: 16}}\n")
    res = cli("run", "pipeline.yaml", "--no-report", cwd=tmp_path)
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1, res.stderr
    assert "every output measured in every pose (2 lost marker reading(s) (empty cells) in 2 pose(s) of " \
           "cal.csv: poses 3, 17)" in res.stderr
    assert not (tmp_path / "results").exists()
    W = V.copy()
    W[3, 3:6] = np.nan
    data = from_arrays(arm3, S, W)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        plain = mechcal.calibrate(arm3, data)
    lost = r"in every pose: 1 lost marker reading\(s\) \(empty cells\) in 1 pose\(s\) of .*: poses 3$"
    with pytest.raises(UserError, match=lost):
        mechcal.modified_calibration(arm3, data, plain, population=8, evaluations=16)


def test_lost_readings_are_counted_per_marker_and_named_by_their_file(arm3):
    """Two files with the same pose labels: the one with the lost readings is named, and a lost reading
    is a marker at a pose (its three cells), however many of its cells were empty."""
    from mechcal.core.data import combine, from_arrays
    from mechcal.stages.base import lost_cells

    _, S, V = simulated(arm3, n=6, seed=7)
    W = V.copy()
    W[4, 3:6] = np.nan                    # one marker lost at pose 4
    W[5, [0, 1, 2, 6, 7, 8]] = np.nan     # two at pose 5
    data = combine([from_arrays(arm3, S, V, source="a.csv"), from_arrays(arm3, S, W, source="b.csv")])
    assert lost_cells(arm3, data) == ("3 lost marker reading(s) (empty cells) in 2 pose(s) of b.csv: "
                                      "poses 4, 5")
    assert lost_cells(arm3, from_arrays(arm3, S, V)) is None
