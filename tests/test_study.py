"""Studies (``mechcal study``): the grid, the metrics against independent computations, Dask against
in-process, resuming after a kill, a case that raises, bad input.

The metrics are checked against what the Python API computes on the same simulated data, and the
positioning errors against the definition of benchmarks/accuracy.py (command the calibrated model,
see where the true machine goes), which agrees to first order in the errors.
"""

from __future__ import annotations

import json
import re
import warnings

import numpy as np
import pytest
import xarray as xr
from _cli_util import REPO, assert_user_error, snapshot

import mechcal
from mechcal.errors import UserError
from mechcal.simulation import grid, random_targets
from mechcal.study import load_study, run_study, without_timing
from mechcal.study.execute import EXIT_AFTER_ENV

REPO_EXAMPLES = REPO / "examples"
PIPELINE = """\
pipeline:
  mechanism: {name: trijoint_900h}
  weights: {sigma: {xV: 0.002, yV: 0.002}}
"""


def write_study(folder, body, name="study.yaml", pipeline=PIPELINE):
    path = folder / name
    path.write_text(pipeline + body, encoding="utf-8")
    return path


SMALL = """\
simulate:
  targets: random
  count: 30
  seed: 3
  validation: {targets: grid, nx: 12, ny: 10}
axes:
  simulate.machine_seed: [4, 5]
  simulate.noise: [1um, 2um]
metrics: [validation_rms, validation_max, validation_rms_nominal, parameter_error_max_over_sigma,
          parameter_error, calibrability, rank, verdict, run_time]
"""


def command_positioning(mech, d_cal, d_true, targets):
    """benchmarks/accuracy.py's definition: the model commands, the true machine goes (um, per pose)."""
    reached = mech.forward(d_true, mech.inverse(d_cal, targets))
    return np.linalg.norm(reached - targets, axis=1) * 1000.0


def exact_fit(mech, data):
    """A fit of noise-free data (its verdict warns of the zero residuals: not what is tested)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", mechcal.FitWarning)
        return mechcal.calibrate(mech, data, sigma={"xV": 0.002, "yV": 0.002})


def test_metrics_agree_with_the_api(tmp_path, trijoint):
    run = run_study(write_study(tmp_path, SMALL), in_process=True, progress=False)
    ds = run.dataset
    assert dict(ds.sizes) == {"machine_seed": 2, "noise": 2, "parameter": 10}
    assert list(ds.noise.values) == ["1um", "2um"] and list(ds.machine_seed.values) == [4, 5]
    assert (ds.error == "").all() and (ds.verdict == "explains").all()
    assert run.output == tmp_path / "study.nc" and run.output.exists()
    on_disk = xr.load_dataset(run.output, engine="h5netcdf")
    assert without_timing(on_disk).identical(without_timing(ds))
    mech = trijoint
    T = random_targets(mech, 30, (-550, 550), (-450, 450), np.random.default_rng([3, 1]))
    V = grid(mech, (12, 10), (-550, 550), (-450, 450))
    for seed in (4, 5):
        for noise in ("1um", "2um"):
            case = ds.sel(machine_seed=seed, noise=noise)
            sim = mechcal.simulate(mech, T, noise=float(noise[0]) * 1e-3, machine_seed=seed, seed=3)
            r = mechcal.calibrate(mech, sim.data, sigma={"xV": 0.002, "yV": 0.002})
            z = np.abs(r.d - sim.d_true) / r.std_error
            # The pipeline path (a CSV written and read back) gives the API's fit.
            assert float(case.parameter_error_max_over_sigma) == pytest.approx(z.max(), rel=1e-8)
            np.testing.assert_allclose(case.parameter_error.values, r.d - sim.d_true, rtol=0, atol=1e-10)
            # Positioning: the first-order-equal definition of the accuracy benchmark, within 2 %.
            for d, name in ((r.d, "validation_rms"), (mech.nominal, "validation_rms_nominal")):
                err = command_positioning(mech, d, sim.d_true, V)
                assert float(case[name]) == pytest.approx(np.sqrt(np.mean(err**2)), rel=0.02)
            assert float(case.validation_max) == pytest.approx(
                command_positioning(mech, r.d, sim.d_true, V).max(), rel=0.05)
    # Calibrability: at the design over the calibration targets, in SI units, as a fit reports it
    # (a noise-free fit of the nominal machine stays at the design: its C is the design's).
    exact = mechcal.simulate(mech, T, noise=0.0, d_true=mech.nominal)
    r0 = exact_fit(mech, exact.data)
    np.testing.assert_allclose(ds.calibrability.values, r0.calibrability["si"], rtol=1e-6)
    assert (ds["rank"] == 10).all()


@pytest.mark.slow
def test_identical_on_dask_and_in_process(tmp_path):
    pytest.importorskip("distributed", reason="Dask is an optional extra: pip install 'mechcal[dask]'")
    path = write_study(tmp_path, SMALL.replace("[4, 5]", "[4, 5, 6, 7]"))
    local = run_study(path, tmp_path / "in_process.nc", in_process=True, progress=False)
    dask = run_study(path, tmp_path / "dask.nc", workers=2, progress=False)
    assert dask.executor == "LocalCluster (2 workers)" and dask.computed == 8
    assert without_timing(dask.dataset).identical(without_timing(local.dataset))
    assert not dask.dataset.run_time.equals(local.dataset.run_time)     # timings do differ


def test_killed_study_resumes_without_redoing_cases(tmp_path, cli, cli_env):
    path = write_study(tmp_path, SMALL)
    env = {**cli_env, EXIT_AFTER_ENV: "3"}
    killed = cli("study", path, "--in-process", cwd=tmp_path, env=env)
    assert killed.returncode == 3, killed.stderr
    work = tmp_path / "study.nc.work"
    first = {p.name: p.stat().st_mtime_ns for p in work.glob("*.json")}
    assert len(first) == 3 and not (tmp_path / "study.nc").exists()
    again = cli("study", path, "--in-process", cwd=tmp_path)
    assert again.returncode == 0, again.stderr
    assert "4 cases (3 from study.nc.work, 1 run)" in again.stdout
    after = {p.name: p.stat().st_mtime_ns for p in work.glob("*.json")}
    assert len(after) == 4 and all(after[k] == v for k, v in first.items())   # not recomputed
    fresh = run_study(path, tmp_path / "fresh.nc", in_process=True, progress=False)
    resumed = xr.load_dataset(tmp_path / "study.nc", engine="h5netcdf")
    assert without_timing(resumed).identical(without_timing(fresh.dataset))
    # Once more: every case from the work folder, the same file.
    third = cli("study", path, "--in-process", cwd=tmp_path)
    assert "4 cases (4 from study.nc.work, 0 run)" in third.stdout


def test_a_case_that_raises_is_recorded(tmp_path):
    body = """\
simulate: {targets: pin_plate, validation: {targets: grid, nx: 5, ny: 5}}
axes:
  design.nominal.l3: [1200, 400]      # an arm of 400 mm cannot reach the plate
  simulate.machine_seed: [1, 2]
metrics: [validation_rms, rank, verdict]
"""
    ds = run_study(write_study(tmp_path, body), in_process=True, progress=False).dataset
    bad, good = ds.sel(l3=400), ds.sel(l3=1200)
    assert (good.error == "").all() and (good.verdict == "explains").all()
    assert np.isfinite(good.validation_rms).all() and (good["rank"] == 10).all()
    assert (bad.verdict == "error").all() and np.isnan(bad.validation_rms).all()
    assert all("outside the workspace" in str(e) for e in bad.error.values)
    assert ds.attrs["n_errors"] == 2


def test_design_metrics_need_no_fit(tmp_path, monkeypatch, trijoint):
    import mechcal.study.case as case

    def no_fit(*args, **kwargs):
        raise AssertionError("a design-only study ran the calibration")

    monkeypatch.setattr(case, "prepare", no_fit)
    monkeypatch.setattr(case, "simulate", no_fit)
    body = """\
simulate: {targets: pin_plate, validation: {targets: grid, nx: 8, ny: 8}}
axes:
  design.nominal.l3: {linspace: [1180, 1220, 3]}
  design.nominal.l4: [690, 710]
metrics: [calibrability, calibrability_scaled, rank, O1, O3, O5, O3_si, predicted_validation_rms]
"""
    ds = run_study(write_study(tmp_path, body), in_process=True, progress=False).dataset
    assert (ds.error == "").all() and (ds.verdict == "no fit").all()
    assert list(ds.l3.values) == [1180.0, 1200.0, 1220.0]
    assert len(set(ds.calibrability.values.ravel())) == 6          # every design its own
    # One design, computed directly: the observability of its plate, and a fit's calibrability.
    from mechcal.core.observability import candidates_from_targets, observability
    from mechcal.simulation import pin_plate

    monkeypatch.undo()
    design = _design(trijoint)
    design["nominal"] = {**design["nominal"], "l4": 690.0}
    mech = mechcal.load_mechanism("trijoint_900h", design)
    sigma = {"xV": 0.002, "yV": 0.002}
    task = candidates_from_targets(mech, grid(mech, (8, 8), (-550, 550), (-450, 450)))
    obs = observability(mech, candidates_from_targets(mech, pin_plate(mech)), sigma=sigma, task=task)
    at = ds.sel(l3=1200.0, l4=690.0)
    for name, value in (("O1", obs.scaled.o1), ("O3", obs.scaled.o3), ("O5", obs.scaled.o5),
                        ("calibrability_scaled", obs.scaled.calibrability),
                        ("predicted_validation_rms", obs.task.rms * 1000)):
        assert float(at[name]) == pytest.approx(value, rel=1e-12), name
    exact = mechcal.simulate(mech, pin_plate(mech), noise=0.0, d_true=mech.nominal)
    fit = exact_fit(mech, exact.data)
    assert float(at.calibrability) == pytest.approx(fit.calibrability["si"], rel=1e-6)
    # O3 in SI units: the smallest singular value with lengths in m and angles in rad.
    assert float(at.O3_si) == pytest.approx(np.sqrt(fit.calibrability["si"]) ** -1 * _sv_max_si(fit),
                                            rel=1e-6)


def _sv_max_si(fit):
    """The largest singular value of the fit's whitened J with the parameters in SI units."""
    svd = fit.history[0].svd
    to_si = np.where(np.array(fit.parameter_kinds) == "length", 1e-3, 1.0)
    return np.linalg.svd((svd.sigma[:, None] * svd.V.T) / (svd.scale * to_si)[None, :],
                         compute_uv=False)[0]


def _design(mech):
    from mechcal.study.case import design_mapping

    return design_mapping(mech.design)


def test_zipped_axes_null_and_reproducibility(tmp_path):
    body = """\
simulate: {targets: pin_plate, selection: {targets: grid, nx: 4, ny: 4, seed: 9}}
axes:
  weighting:
    zip:
      weights.sigma.xV: [0.002, 0.004]
      weights.sigma.yV: [0.002, 0.004]
    labels: [fine, coarse]
  simulate.selection: [null, {targets: grid, nx: 3, ny: 3}]
  simulate.selection.seed: [9]         # left out where the selection set is removed
metrics: [sigma_hat, verdict]
"""
    path = write_study(tmp_path, body)
    a = run_study(path, tmp_path / "a.nc", in_process=True, progress=False).dataset
    b = run_study(path, tmp_path / "b.nc", in_process=True, progress=False).dataset
    assert without_timing(a).identical(without_timing(b))
    assert list(a.weighting.values) == ["fine", "coarse"]
    np.testing.assert_array_equal(a["weights.sigma.xV"].values, [0.002, 0.004])
    # Twice the stated sigma: half the whitened residual standard deviation.
    ratio = a.sigma_hat.sel(weighting="fine") / a.sigma_hat.sel(weighting="coarse")
    np.testing.assert_allclose(ratio.values, 2.0, rtol=1e-9)
    plan = load_study(path)
    tasks = [plan.task(o) for _, o in plan.cases()]
    assert "selection" not in tasks[0]["simulate"] and tasks[1]["simulate"]["selection"]["seed"] == 9


def test_targets_from_a_file(tmp_path, trijoint):
    poses = [(x, y) for x in (-500, -150, 200, 540) for y in (-420, 0, 430)]      # 12 chosen poses
    rows = "\n".join(f"{i},{x},{y}" for i, (x, y) in enumerate(poses))
    text = f"# chosen poses\n# units: length=mm, angle=rad\npose,xV,yV\n{rows}\n"
    (tmp_path / "poses.csv").write_text(text)
    body = """\
simulate: {targets: poses.csv}
axes: {simulate.machine_seed: [1]}
metrics: [calibrability, rank, sigma_hat, verdict]
"""
    ds = run_study(write_study(tmp_path, body), in_process=True, progress=False).dataset
    assert (ds.error == "").all() and ds["rank"].item() == 10 and ds.verdict.item() == "explains"
    # The file's hash is part of each case's key: a changed file is a changed case.
    plan = load_study(tmp_path / "study.yaml")
    key = plan.task([])["key"]
    (tmp_path / "poses.csv").write_text((tmp_path / "poses.csv").read_text().replace("540", "541"))
    assert load_study(tmp_path / "study.yaml").task([])["key"] != key


@pytest.mark.parametrize("body, needles", [
    ("simulate: {}\naxes: {solver.max_iteration: [1, 2]}\nmetrics: [rank]\n",
     ["study.yaml", "axes.solver.max_iteration", "did you mean 'max_iterations'", "line 5"]),
    ("simulate: {}\naxes: {simulte.noise: [1um]}\nmetrics: [rank]\n",
     ["unknown axis key 'simulte.noise'", "did you mean 'simulate'", "line 5"]),
    ("simulate: {}\naxes: {data.calibration: [a.csv]}\nmetrics: [rank]\n", ["axes.data.calibration"]),
    ("simulate: {}\naxes: {solver.max_iterations: [5, 0]}\nmetrics: [rank]\n",
     ["axes.solver.max_iterations", "value 0", "must be >= 1"]),
    ("simulate: {}\naxes: {simulate.noise: [2um, 3kg]}\nmetrics: [rank]\n", ["axes.simulate.noise", "3kg"]),
    ("simulate: {}\naxes:\n  simulate.machine_seed: {range: [0, 1000]}\n  simulate.seed: {range: [0, 1000]}\n"
     "metrics: [rank]\n", ["1000000 cases (1000 x 1000); at most 100000"]),
    ("simulate: {}\nmetrics: [rnak]\n", ["unknown metric 'rnak'", "did you mean 'rank'", "metrics[0]"]),
    ("simulate: {}\nmetrics: [validation_rms]\n", ["needs validation targets"]),
    ("simulate: {nosie: 2um}\nmetrics: [rank]\n", ["simulate.nosie", "did you mean 'noise'"]),
    ("simulate: {}\naxes: {design.nominal.l33: [1]}\nmetrics: [rank]\n", ["unknown parameter 'l33'"]),
])
def test_bad_study_files(tmp_path, cli, body, needles):
    path = write_study(tmp_path, body)
    before = snapshot(tmp_path)
    proc = cli("study", path, "--in-process", cwd=tmp_path)
    assert_user_error(proc, tmp_path, before, needles)


def test_a_scheduler_that_does_not_answer(tmp_path, cli):
    pytest.importorskip("distributed", reason="Dask is an optional extra: pip install 'mechcal[dask]'")
    path = write_study(tmp_path, SMALL)
    before = snapshot(tmp_path)
    proc = cli("study", path, "--scheduler", "tcp://127.0.0.1:9", cwd=tmp_path)
    assert_user_error(proc, tmp_path, before, ["--scheduler", "does not answer", "3 s"])
    # The connection times out; it does not hang (seconds of the command's own time: not the load's).
    assert proc.own < 30, f"took {proc.own:.0f} s"
    proc = cli("study", path, "--scheduler", "no::address", cwd=tmp_path)
    assert_user_error(proc, tmp_path, before, ["not a scheduler address"])


def test_work_records_are_json_keyed_by_definition(tmp_path):
    path = write_study(tmp_path, SMALL)
    run = run_study(path, in_process=True, progress=False)
    keys = set(run.dataset.case_key.values.ravel())
    files = {p.stem for p in (tmp_path / "study.nc.work").glob("*.json")}
    assert keys == files and len(keys) == 4
    rec = json.loads((tmp_path / "study.nc.work" / f"{sorted(keys)[0]}.json").read_text())
    assert rec["mechcal_version"] == mechcal.__version__ and rec["error"] == ""
    assert re.fullmatch(r"[0-9a-f]{40}", rec["key"])
    # A new metric is a new definition: every case runs again.
    path.write_text(path.read_text().replace("run_time]", "run_time, sigma_hat]"))
    assert run_study(path, in_process=True, progress=False).computed == 4


# --------------------------------------------------------------------------- mechcal simulate FILE
def _csv(path):
    """``(header, rows as floats)`` of a measurement CSV (comments skipped)."""
    lines = [ln for ln in path.read_text().splitlines() if ln and not ln.startswith("#")]
    return lines[0].split(","), np.array([[float(c) for c in ln.split(",")] for ln in lines[1:]])


def _joints_csv(path, n=5):
    rng = np.random.default_rng(0)
    rows = "\n".join(f"{10 + i}," + ",".join(repr(float(v)) for v in q)
                     for i, q in enumerate(rng.uniform(-1, 1, (n, 6))))
    path.write_text("# units: length=mm, angle=rad\npose,q1,q2,q3,q4,q5,q6\n" + rows + "\n")


SIMULATED = {"trijoint_900h": ["--targets", "grid", "--nx", "3", "--ny", "2"],
             "hexapod": ["--targets", "random", "--n", "4"],
             "planar_4rpr": ["--targets", "random", "--n", "4"],
             "trijoint_900h_symbolic.yaml": ["--targets", "random", "--n", "4"],
             "serial_mdh": None}             # no workspace to draw targets from: joints given


@pytest.mark.parametrize("name", SIMULATED)
def test_simulate_from_target_and_input_files(tmp_path, cli, name):
    """--inputs A drives the machine to A's inputs: its forward kinematics give A's outputs back;
    --targets A sends it to A's outputs: they are measured as given (noise-free), by new inputs."""
    m = str(REPO_EXAMPLES / name) if name.endswith(".yaml") else name
    exact = ["--noise", "0", "--angle-noise", "0", "--machine-seed", "3"]
    if SIMULATED[name] is None:
        _joints_csv(tmp_path / "joints.csv")
        first = cli("simulate", "-m", m, "--inputs", "joints.csv", *exact, "-o", "a.csv", cwd=tmp_path)
    else:
        first = cli("simulate", "-m", m, *SIMULATED[name], *exact, "-o", "a.csv", cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    header, a = _csv(tmp_path / "a.csv")
    for flag, out in (("--inputs", "b.csv"), ("--targets", "c.csv")):
        proc = cli("simulate", "-m", m, flag, "a.csv", *exact, "-o", out, cwd=tmp_path)
        assert proc.returncode == 0, proc.stderr
        h, b = _csv(tmp_path / out)
        assert h == header and len(b) == len(a)
        np.testing.assert_array_equal(b[:, 0], a[:, 0])                # the file's pose labels
        truth = (tmp_path / out).with_suffix(".truth.yaml").read_text()
        assert f"{'inputs' if flag == '--inputs' else 'outputs'} file" in truth
        n_in = len(mechcal.load_mechanism(None, symbolic=m).input_names if m.endswith(".yaml")
                   else mechcal.load_mechanism(m).input_names)
        if flag == "--inputs":          # the same inputs; the outputs by forward kinematics
            np.testing.assert_array_equal(b[:, 1:1 + n_in], a[:, 1:1 + n_in])
        np.testing.assert_allclose(b[:, 1 + n_in:], a[:, 1 + n_in:], rtol=0, atol=1e-8)


@pytest.mark.parametrize("args, needles", [
    (["--targets", "missing.csv"], ["--targets", "file not found: missing.csv", "pin_plate"]),
    (["--inputs", "missing.csv"], ["--inputs", "file not found"]),
    (["--targets", "t.csv", "--inputs", "t.csv"], ["give --targets or --inputs, not both"]),
    (["--inputs", "t.csv"], ["missing column(s) 's12', 's15'"]),
    (["--targets", "nounits.csv"], ["length unit not declared"]),
    (["--targets", "bad.csv"], ["bad.csv: line 4", "xV"]),
])
def test_simulate_file_errors(tmp_path, cli, args, needles):
    (tmp_path / "t.csv").write_text("# units: length=mm\nxV,yV\n0,0\n100,50\n")
    (tmp_path / "nounits.csv").write_text("xV,yV\n0,0\n")
    (tmp_path / "bad.csv").write_text("# units: length=mm\nxV,yV\n0,0\nx,1\n")
    before = snapshot(tmp_path)
    proc = cli("simulate", "-m", "trijoint_900h", *args, "-o", "out.csv", cwd=tmp_path)
    assert_user_error(proc, tmp_path, before, needles)


def test_random_targets_of_a_mechanism_with_its_own_workspace(tmp_path, mechcal_cache_dir):
    """As `mechcal simulate`: a mechanism that samples its own workspace takes no planar x, y ranges."""
    from types import SimpleNamespace

    from mechcal.study.targets import target_set

    mech = mechcal.load_mechanism("planar_4rpr")
    spec = SimpleNamespace(targets="random", count=5, seed=0, x=None, y=None)
    T, _ = target_set(mech, spec, tmp_path, "simulate")
    assert T.shape == (5, 3) and np.array_equal(T, target_set(mech, spec, tmp_path, "simulate")[0])
    with pytest.raises(UserError, match="draws random targets from its design's workspace"):
        target_set(mech, SimpleNamespace(**{**vars(spec), "x": [0.0, 1.0]}), tmp_path, "simulate")


def test_a_study_writes_no_temporary_file(tmp_path, monkeypatch, trijoint):
    """The cases are prepared in memory: while a case is checked or evaluated, not one file is opened
    for writing and no temporary file or folder is made (the study's own records and study.nc aside)."""
    import builtins
    import tempfile

    from mechcal.study import case

    inside = {"now": False, "cases": 0}
    real_open = builtins.open

    def guarded_open(file, mode="r", *args, **kwargs):
        if inside["now"] and any(c in mode for c in "wax+"):
            raise AssertionError(f"a case opened {file!r} for writing")
        return real_open(file, mode, *args, **kwargs)

    def refuse(*args, **kwargs):
        if inside["now"]:
            raise AssertionError("a case made a temporary file or folder")
        raise RuntimeError("not in a case")

    def during(fn):
        def wrapped(*args, **kwargs):
            inside["now"], inside["cases"] = True, inside["cases"] + 1
            try:
                return fn(*args, **kwargs)
            finally:
                inside["now"] = False
        return wrapped

    monkeypatch.setattr(builtins, "open", guarded_open)
    for name in ("mkdtemp", "mkstemp", "NamedTemporaryFile", "TemporaryDirectory"):
        real = getattr(tempfile, name)
        monkeypatch.setattr(tempfile, name,
                            lambda *a, _real=real, **k: refuse() if inside["now"] else _real(*a, **k))
    from mechcal.study import plan

    monkeypatch.setattr(case, "evaluate", during(case.evaluate))
    monkeypatch.setattr(plan, "check_task", during(case.check_task))
    run = run_study(write_study(tmp_path, SMALL), tmp_path / "study.nc", in_process=True, progress=False)
    assert run.errors == 0 and run.computed == 4 and inside["cases"] >= 4
    assert np.isfinite(run.dataset["validation_rms"].values).all()


def test_run_pipeline_with_data_in_memory_as_from_files(tmp_path, trijoint):
    """run_pipeline(spec, data=...) gives the results of the files' run, the data named as in memory."""
    import hashlib

    from mechcal.io.measurements import measurements_csv
    from mechcal.pipeline.run import run_pipeline
    from mechcal.simulation import pin_plate

    sim = mechcal.simulate(trijoint, pin_plate(trijoint), noise=0.002, machine_seed=3, seed=4)
    csv = measurements_csv(trijoint, sim.data)
    (tmp_path / "cal.csv").write_bytes(csv)
    spec = {"mechanism": {"name": "trijoint_900h"}, "weights": {"sigma": {"xV": 0.002, "yV": 0.002}}}
    from_file = run_pipeline({**spec, "data": {"calibration": str(tmp_path / "cal.csv")}},
                             output=tmp_path / "a", report=False)
    in_memory = run_pipeline(spec, output=tmp_path / "b", report=False, data={"calibration": sim.data})
    np.testing.assert_allclose(in_memory.d, from_file.d, rtol=1e-12, atol=0)
    np.testing.assert_allclose(in_memory.std_error, from_file.std_error, rtol=1e-12, atol=0)
    assert in_memory.provenance["data_source"] == "<memory: calibration>"
    assert in_memory.provenance["data_sha256"] == hashlib.sha256(csv).hexdigest()
    assert in_memory.provenance["data_sha256"] == from_file.provenance["data_sha256"]
    with xr.open_dataset(tmp_path / "b" / "results.nc") as ds:
        assert ds.attrs["data_source"] == "<memory: calibration>"
    with pytest.raises(UserError, match="required key 'calibration' missing"):
        run_pipeline(spec, output=tmp_path / "c", report=False)
    with pytest.raises(UserError, match="unknown data set 'training'"):
        run_pipeline(spec, output=tmp_path / "c", report=False, data={"training": sim.data})
