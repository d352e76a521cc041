"""The good paths of the command line and of ``mechcal.run_pipeline``.

``mechcal run`` on a copy of the example (examples/trijoint_900h) runs once
per module; the tests read its report, results.nc and parameters.csv.
"""

from __future__ import annotations

import csv
import hashlib
import re

import numpy as np
import pytest
import yaml
from _cli_util import EXAMPLE, copy_example

#: A results directory (docs/results.md): the data, the report and its figures, and the manifest.
RESULTS = [".mechcal-files", "figures", "parameters.csv", "report.html", "results.nc"]
PARAMETERS = ["x1P2", "y1P2", "x1P5", "y1P5", "beta2", "beta5", "l3", "l4", "x4V", "y4V"]
UNITS = {n: ("rad" if n.startswith("beta") else "mm") for n in PARAMETERS}


def sha256(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def open_results(path):
    import xarray as xr

    with xr.open_dataset(path) as ds:
        return ds.load()


@pytest.fixture(scope="module")
def example_run(cli, tmp_path_factory):
    """``mechcal run pipeline.yaml --output out`` in a copy of the example."""
    d = copy_example(tmp_path_factory.mktemp("example_run"))
    proc = cli("run", "pipeline.yaml", "--output", "out", cwd=d)
    assert proc.returncode == 0, proc.stderr
    return d, proc


@pytest.fixture(scope="module")
def results(example_run):
    d, _ = example_run
    return open_results(d / "out" / "results.nc")


# --------------------------------------------------------------------------- mechcal run
def test_run_writes_results(example_run):
    d, proc = example_run
    assert "Traceback" not in proc.stdout + proc.stderr
    assert "error" not in proc.stderr
    out = d / "out"
    assert sorted(p.name for p in out.iterdir()) == RESULTS
    # --output wins over output.directory; nothing else appears next to the pipeline.
    assert not (d / "results").exists()
    assert sorted(p.name for p in d.iterdir()) == sorted(["out", "pipeline.yaml", "calibration.csv",
                                                          "validation.csv"])


def test_results_contract_names(results):
    ds = results
    for name, dims in {"parameter": ("parameter",), "iteration": ("iteration",),
                       "pose": ("pose",), "output": ("output",), "component": ("component",)}.items():
        assert name in ds.coords, name
        assert ds[name].dims == dims
    variables = {
        "d_nominal": ("parameter",), "d": ("parameter",), "d_history": ("iteration", "parameter"),
        "std_error": ("parameter",), "correlation": ("parameter", "parameter_b"),
        "singular_values": ("iteration", "component"), "residual": ("pose", "output"),
        "residual_rms": ("iteration",), "residual_max": ("iteration",),
        "validation_residual": ("validation_pose", "output"),
    }
    for name, dims in variables.items():
        assert name in ds.data_vars, name
        assert ds[name].dims == dims, (name, ds[name].dims)
    assert list(ds["parameter"].values) == PARAMETERS
    assert list(ds["parameter_b"].values) == PARAMETERS
    assert list(ds["output"].values) == ["xV", "yV"]
    assert list(ds["pose"].values) == list(range(99))
    assert ds.sizes["validation_pose"] == 357
    assert ds.sizes["component"] == 10


def test_results_contract_values(results):
    ds = results
    n_it = ds.sizes["iteration"]
    assert n_it >= 2
    np.testing.assert_array_equal(ds["iteration"].values, np.arange(n_it))  # 0 = nominal
    np.testing.assert_array_equal(ds["d_history"].values[0], ds["d_nominal"].values)
    np.testing.assert_array_equal(ds["d_history"].values[-1], ds["d"].values)
    nominal = yaml.safe_load((EXAMPLE.parents[1] / "mechcal" / "mechanisms" / "designs"
                              / "trijoint_900h.yaml").read_text())["nominal"]
    np.testing.assert_array_equal(ds["d_nominal"].values, [nominal[n] for n in PARAMETERS])
    assert np.all(np.isfinite(ds["std_error"].values)) and np.all(ds["std_error"].values > 0)
    c = ds["correlation"].values
    np.testing.assert_allclose(np.diag(c), 1.0, rtol=1e-12)
    np.testing.assert_allclose(c, c.T, rtol=0, atol=1e-12)
    sv = ds["singular_values"].values
    assert np.all(np.diff(sv, axis=1) <= 0), "singular values must be descending"
    rms = ds["residual_rms"].values
    assert rms[-1] < rms[0] / 100
    assert np.all(ds["residual_max"].values >= rms)
    r = ds["residual"].values
    np.testing.assert_allclose(rms[-1], np.sqrt(np.mean(r**2)), rtol=1e-9)
    np.testing.assert_allclose(ds["residual_max"].values[-1], np.abs(r).max(), rtol=1e-9)
    assert np.sqrt(np.mean(ds["validation_residual"].values ** 2)) < 0.01  # mm; noise is 2 um


def test_results_contract_attrs(results, example_run):
    import mechcal

    d, _ = example_run
    a = results.attrs
    assert a["mechanism"] == "trijoint_900h"
    assert a["mechcal_version"] == mechcal.__version__
    for key in ("calibrability_own_units", "calibrability_scaled"):
        assert np.isfinite(float(a[key])) and float(a[key]) >= 1.0, key
    assert int(a["rank"]) == 10
    assert isinstance(a["stop_reason"], str) and a["stop_reason"]
    assert a["pipeline_sha256"] == sha256(d / "pipeline.yaml")
    assert a["data_sha256"] == sha256(d / "calibration.csv")
    assert a["validation_sha256"] == sha256(d / "validation.csv")


def test_parameters_csv(results, example_run):
    d, _ = example_run
    with open(d / "out" / "parameters.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert rows, "parameters.csv is empty"
    for col in ("name", "nominal", "identified", "change", "std_error", "unit"):
        assert col in rows[0], col
    assert [r["name"] for r in rows] == PARAMETERS
    assert {r["name"]: r["unit"] for r in rows} == UNITS
    ident = np.array([float(r["identified"]) for r in rows])
    nom = np.array([float(r["nominal"]) for r in rows])
    np.testing.assert_array_equal(ident, results["d"].values)  # written with repr: exact
    np.testing.assert_array_equal(nom, results["d_nominal"].values)
    np.testing.assert_allclose([float(r["change"]) for r in rows], ident - nom, rtol=1e-12, atol=0)
    np.testing.assert_array_equal([float(r["std_error"]) for r in rows], results["std_error"].values)


def _number(text):
    return float(text)


def _length(text):
    """A length as the report prints it (``'1.82 µm'``, ``'1.305 mm'``), in mm."""
    value, unit = text.split()
    return float(value) * {"µm": 1e-3, "mm": 1.0}[unit]


def test_report(results, example_run):
    _, proc = example_run
    out = proc.stdout
    lines = out.splitlines()
    ds = results
    assert lines[0].startswith("Verdict: the fit explains the data")
    # Per-iteration RMS and max (small lengths in µm), matching the dataset to the 3-4 digits printed.
    head = next(i for i, line in enumerate(lines) if line.startswith("Iterations"))
    rows = []
    for line in lines[head + 1:]:
        m = re.match(r"^\s+(\d+)\s+(\S+ [µm]m)\s+(\S+ [µm]m)\s*$", line)
        if m:
            rows.append((int(m[1]), _length(m[2]), _length(m[3])))
        elif rows:
            break
    assert [r[0] for r in rows] == list(range(ds.sizes["iteration"]))
    np.testing.assert_allclose([r[1] for r in rows], ds["residual_rms"].values, rtol=5e-3)
    np.testing.assert_allclose([r[2] for r in rows], ds["residual_max"].values, rtol=5e-3)
    assert re.search(r"^Stop: ", out, re.M)
    # Singular values at the solution.
    i = next(i for i, line in enumerate(lines) if line.startswith("Singular values"))
    sv = [_number(t) for t in lines[i + 1].split()]
    np.testing.assert_allclose(sv, ds["singular_values"].values[-1], rtol=5e-3)
    # Calibrability C with its units named: in m and rad, the other conventions on the line below.
    c = next(i for i, line in enumerate(lines) if line.startswith("Calibrability"))
    si = float(ds.attrs["calibrability_si"])
    assert f"C = cond(JᵀJ) = {si:.3g} (lengths in m, angles in rad" in lines[c]
    assert "(mm, rad)" in lines[c + 1], lines[c + 1]
    assert f"{float(ds.attrs['calibrability_own_units']):.3g}" in lines[c + 1]
    assert f"{float(ds.attrs['calibrability_scaled']):.3g}" in lines[c + 1]
    # The parameter table: every parameter with its unit, nominal and identified value.
    for name, nom, val in zip(PARAMETERS, ds["d_nominal"].values, ds["d"].values):
        row = next((line for line in lines if line.split()[:1] == [name]), None)
        assert row is not None, name
        cells = row.split()
        assert cells[1] == UNITS[name]
        np.testing.assert_allclose(_number(cells[2]), nom, rtol=1e-7)
        # identified to the place its standard error supports (two significant digits of the s.e.)
        place = len(cells[3].split(".")[1]) if "." in cells[3] else 0
        assert abs(_number(cells[3]) - val) <= 0.5 * 10.0**-place + 1e-12, row
    # Validation before and after, beside the calibration's, in one table (RMS, max per channel).
    v = next(i for i, line in enumerate(lines) if line.startswith("Errors (measured - computed"))
    assert "validation (357 poses)" in lines[v + 1]
    vr0 = ds["validation_residual_nominal"].values
    vr = ds["validation_residual"].values
    for j, channel in enumerate(("xV", "yV")):
        row = next(line for line in lines[v:] if line.split()[:1] == [channel])
        cells = re.findall(r"\S+ [µm]m", row)
        assert len(cells) == 8, row
        np.testing.assert_allclose(_length(cells[4]), np.sqrt(np.mean(vr0[:, j] ** 2)), rtol=2e-3)
        np.testing.assert_allclose(_length(cells[5]), np.abs(vr0[:, j]).max(), rtol=2e-3)
        np.testing.assert_allclose(_length(cells[6]), np.sqrt(np.mean(vr[:, j] ** 2)), rtol=5e-3)
        np.testing.assert_allclose(_length(cells[7]), np.abs(vr[:, j]).max(), rtol=5e-3)
        assert _length(cells[6]) < _length(cells[4]) / 100


@pytest.mark.slow
def test_quiet_prints_no_report(cli, tmp_path, results, example_run):
    d = copy_example(tmp_path / "work")
    proc = cli("run", "pipeline.yaml", "--quiet", cwd=d)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == ""
    # Without --output, the results go to output.directory, relative to the pipeline.
    assert (d / "results" / "results.nc").is_file()
    # The same pipeline and data give the same parameters, bit for bit.
    again = open_results(d / "results" / "results.nc")
    assert again["d"].values.tobytes() == results["d"].values.tobytes()
    assert again["d_history"].values.tobytes() == results["d_history"].values.tobytes()
    first, _ = example_run
    assert (d / "results" / "parameters.csv").read_bytes() == \
        (first / "out" / "parameters.csv").read_bytes()


@pytest.mark.slow
def test_same_pipeline_twice_bitwise(cli, example_run, results):
    d, _ = example_run
    proc = cli("run", "pipeline.yaml", "--output", "out2", "--quiet", cwd=d)
    assert proc.returncode == 0, proc.stderr
    again = open_results(d / "out2" / "results.nc")
    assert again["d"].values.tobytes() == results["d"].values.tobytes()
    assert again["std_error"].values.tobytes() == results["std_error"].values.tobytes()
    assert (d / "out2" / "parameters.csv").read_bytes() == (d / "out" / "parameters.csv").read_bytes()


def test_run_example(cli, tmp_path, results):
    proc = cli("run", "--example", "trijoint_900h", "--quiet", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    out = tmp_path / "trijoint_900h-results"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["trijoint_900h-results"]
    assert sorted(p.name for p in out.iterdir()) == RESULTS
    ds = open_results(out / "results.nc")
    # The bundled example is the same as examples/trijoint_900h: the same answer.
    assert ds["d"].values.tobytes() == results["d"].values.tobytes()
    assert ds.attrs["data_sha256"] == results.attrs["data_sha256"]


def test_plugins(cli, tmp_path):
    proc = cli("plugins", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert re.search(r"^trijoint_900h\s", proc.stdout, re.M), proc.stdout
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------- mechcal simulate
SIM_ARGS = ["simulate", "-m", "trijoint_900h", "--targets", "grid", "--nx", "6", "--ny", "5",
            "--x", "-500", "500", "--y", "-400", "400", "--noise", "2um", "--machine-seed", "3"]


def _simulate(cli, folder, seed, machine_seed=3, fresh=False):
    folder.mkdir()
    args = list(SIM_ARGS)
    args[args.index("--machine-seed") + 1] = str(machine_seed)
    proc = cli(*args, "--seed", seed, "-o", "sim.csv", cwd=folder, fresh=fresh)
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in folder.iterdir()) == ["sim.csv", "sim.truth.yaml"]
    return (folder / "sim.csv").read_bytes(), yaml.safe_load((folder / "sim.truth.yaml").read_text())


def test_simulate_reproducible(cli, tmp_path):
    import mechcal

    csv_a, truth_a = _simulate(cli, tmp_path / "a", seed=5)
    # in a new interpreter (its own hash seed: no set or dict order of one process can make them agree)
    csv_b, truth_b = _simulate(cli, tmp_path / "b", seed=5, fresh=True)
    assert csv_a == csv_b
    truth_file = "sim.truth.yaml"
    assert (tmp_path / "a" / truth_file).read_bytes() == (tmp_path / "b" / truth_file).read_bytes()
    # The truth file holds the simulated machine.
    d_true = truth_a["d_true"]
    assert list(d_true) == PARAMETERS
    mech = mechcal.load_mechanism("trijoint_900h")
    dev = np.abs(np.array([d_true[n] for n in PARAMETERS]) - mech.nominal)
    is_angle = np.array([UNITS[n] == "rad" for n in PARAMETERS])
    assert np.all((dev[~is_angle] >= 0.2 - 1e-9) & (dev[~is_angle] <= 1.0 + 1e-9)), dev
    assert np.all((dev[is_angle] >= 2e-4 - 1e-12) & (dev[is_angle] <= 5e-4 + 1e-12)), dev
    # The file reads back: a units comment, 30 poses on the grid.
    data = mechcal.read_measurements(tmp_path / "a" / "sim.csv", mech)
    assert data.n == 30 and (data.length_unit, data.angle_unit) == ("mm", "rad")

    # Another noise seed: other measurements of the same machine.
    csv_c, truth_c = _simulate(cli, tmp_path / "c", seed=6)
    assert csv_c != csv_a
    assert truth_c["d_true"] == d_true
    Va = data.V
    Vc = mechcal.read_measurements(tmp_path / "c" / "sim.csv", mech).V
    assert not np.array_equal(Va, Vc)
    assert np.abs(Va - Vc).max() < 0.05  # mm: the noise is 2 um
    # Another machine seed: another machine.
    _, truth_d = _simulate(cli, tmp_path / "d", seed=5, machine_seed=4)
    assert truth_d["d_true"] != d_true


# --------------------------------------------------------------------------- Python API
@pytest.mark.slow
def test_api_run_pipeline_dict(tmp_path, monkeypatch, results):
    import xarray as xr

    import mechcal

    monkeypatch.chdir(tmp_path)  # anything written relative to the cwd would show up here
    pipe = yaml.safe_load((EXAMPLE / "pipeline.yaml").read_text())
    pipe["data"]["calibration"] = str(EXAMPLE / "calibration.csv")
    pipe["data"]["validation"] = str(EXAMPLE / "validation.csv")
    out = tmp_path / "api-out"
    result = mechcal.run_pipeline(pipe, output=out)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["api-out"]
    assert sorted(p.name for p in out.iterdir()) == RESULTS
    written = open_results(out / "results.nc")
    xr.testing.assert_allclose(written["d"], result.dataset["d"])
    xr.testing.assert_allclose(written["d_history"], result.dataset["d_history"])
    xr.testing.assert_allclose(written["residual"], result.dataset["residual"])
    np.testing.assert_array_equal(result.d, written["d"].values)
    assert result.success
    # The same data and settings as the CLI run: the same parameters, bit for bit.
    assert written["d"].values.tobytes() == results["d"].values.tobytes()
    assert written.attrs["data_sha256"] == sha256(EXAMPLE / "calibration.csv")


def test_simulate_encoder_noise_takes_the_inputs_unit(cli, tmp_path):
    """The carriages of the Trijoint are lengths: an angle unit is a clear error."""
    import mechcal

    ok = cli("simulate", "-m", "trijoint_900h", "--targets", "pin_plate", "--noise", "0",
             "--encoder-noise", "1um", "--seed", "1", "-o", "enc.csv", cwd=tmp_path)
    assert ok.returncode == 0, ok.stderr
    assert "input noise 0.001 mm" in (tmp_path / "enc.csv").read_text()
    mech = mechcal.load_mechanism("trijoint_900h")
    noisy = mechcal.read_measurements(tmp_path / "enc.csv", mech)
    exact = mechcal.simulate(mech, mechcal.simulation.pin_plate(mech), machine_seed=1).S_true
    assert 0.0003 < np.std(noisy.S - exact) < 0.003          # about 1 um, in mm
    bad = cli("simulate", "-m", "trijoint_900h", "--encoder-noise", "2urad", "-o", "x.csv",
              cwd=tmp_path)
    assert bad.returncode == 2
    assert len(bad.stderr.splitlines()) == 1 and "--encoder-noise" in bad.stderr
    assert not (tmp_path / "x.csv").exists()


def test_the_program_collects_rarely_and_skips_shutdowns_collections_but_main_leaves_the_collector():
    """``mechcal`` (console()) makes full collections ten times rarer and freezes what is left at the
    end; :func:`mechcal.cli.main` in a caller's own process changes nothing of its collector."""
    import gc
    import json
    import subprocess
    import sys

    import mechcal.cli

    code = ("import gc, json, mechcal.cli as c; before = gc.get_threshold(); "
            "status = c.console(['plugins']); "
            "print(json.dumps([status, before, gc.get_threshold(), gc.get_freeze_count()]))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    status, (young, middle, old), after, frozen = json.loads(out.stdout.strip().splitlines()[-1])
    assert status == 0 and frozen > 1000
    assert after == [young, middle, max(old, mechcal.cli.OLD_GENERATION_THRESHOLD)] != [young, middle, old]
    before, frozen = gc.get_threshold(), gc.get_freeze_count()
    assert mechcal.cli.main(["plugins"]) == 0
    assert (gc.get_threshold(), gc.get_freeze_count()) == (before, frozen)
