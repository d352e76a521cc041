"""mechcal.load_results: results.nc rebuilds the calibrated model, and refuses what it cannot trust."""

from __future__ import annotations

import csv
import json

import h5py
import numpy as np
import pytest
from _results_util import XY_TABLE, copy_results

import mechcal
from mechcal.errors import UserError
from mechcal.simulation import pin_plate


def _csv_parameters(folder):
    with open(folder / "parameters.csv", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    return {r["name"]: r for r in rows}


def _set_attr(folder, name, value=None):
    """Change (or, with None, delete) a global attribute of results.nc in place."""
    with h5py.File(folder / "results.nc", "r+") as f:
        if value is None:
            del f.attrs[name]
        else:
            f.attrs[name] = value


def test_round_trip_same_parameters_same_model(example_results, trijoint):
    loaded = mechcal.load_results(example_results)
    table = _csv_parameters(example_results)
    assert list(loaded.parameters) == list(trijoint.parameter_names) == list(table)
    for name, p in loaded.parameters.items():        # parameters.csv writes repr(): exact
        assert p.value == float(table[name]["identified"])
        assert p.std_error == float(table[name]["std_error"])
        assert p.unit == table[name]["unit"] == "mm" if name not in ("beta2", "beta5") else "rad"
    d = np.array([float(table[n]["identified"]) for n in trijoint.parameter_names])
    assert np.array_equal(loaded.d, d)
    assert np.array_equal(loaded.mechanism.nominal, d)
    assert loaded.mechanism.design.options["assembly_mode"] == 1
    # The same model: the rebuilt mechanism's f equals the built-in one's at the identified d
    # (at poses it was not calibrated on: the grid of the validation set's range).
    S = trijoint.inverse(d, pin_plate(trijoint) * 0.97)
    V = trijoint.forward(d, S) + 0.01
    f_ref = trijoint.f(d, S, V)
    f = loaded.mechanism.f(loaded.mechanism.nominal, S, V)
    assert np.allclose(f, f_ref, rtol=1e-12, atol=1e-12 * np.abs(V).max())
    assert np.allclose(loaded.forward(S), trijoint.forward(d, S), rtol=0, atol=1e-12 * 1000)


def test_results_record_what_rebuilds_the_model(example_results, trijoint):
    ds = mechcal.load_results(example_results).dataset
    assert ds.attrs["mechcal_results_format"] == 1
    design = json.loads(ds.attrs["design"])
    assert design["nominal"] == dict(trijoint.design.nominal)
    assert design["options"] == json.loads(ds.attrs["mechanism_options"]) == dict(trijoint.design.options)
    assert design["extras"]["pin_plate"]["nx"] == 11
    assert "manufacturing_errors" in design["extras"]
    cal = mechcal.read_measurements(mechcal.api.__file__.replace("api.py", "examples/trijoint_900h/"
                                                                          "calibration.csv"), trijoint)
    assert np.array_equal(ds["calibration_inputs"].values, cal.S)
    assert np.array_equal(ds["calibration_outputs"].values, cal.V)
    assert list(ds["region_coordinate"].values) == ["xV", "yV"]
    assert ds.attrs["region_method"] == "convex hull"


def test_parameters_print_with_their_standard_errors(example_results):
    p = mechcal.load_results(example_results).parameters["l3"]
    assert str(p).startswith("l3 = 1200.") and "±" in str(p) and str(p).endswith(" mm")
    assert 0 < p.std_error < 0.1 and p.nominal == 1200.0


@pytest.mark.parametrize("change, needle", [
    (lambda f: _set_attr(f, "mechcal_results_format"), "older format"),
    (lambda f: _set_attr(f, "mechcal_results_format", 0), "older than this mechcal reads"),
    (lambda f: _set_attr(f, "mechcal_results_format", 99), "newer than this mechcal"),
    (lambda f: _set_attr(f, "mechanism", "no_such_machine"), "'no_such_machine', which is not installed"),
    (lambda f: _set_attr(f, "mechanism", "serial_mdh"), "does not build the mechanism 'serial_mdh'"),
    (lambda f: _set_attr(f, "design"), "records no design"),
], ids=["no-format", "older", "newer", "not-installed", "other-mechanism", "no-design"])
def test_refuses_what_it_cannot_rebuild(example_results, tmp_path, change, needle):
    folder = copy_results(example_results, tmp_path / "results")
    change(folder)
    with pytest.raises(UserError, match=needle) as info:
        mechcal.load_results(folder)
    assert "\n" not in str(info.value) and str(folder / "results.nc") in str(info.value)


def test_a_damaged_file_without_an_attribute_is_a_clear_error(cli, example_results, tmp_path):
    """An attribute the command path reads (the calibrated region's) missing: one line naming the file."""
    folder = copy_results(example_results, tmp_path / "results")
    _set_attr(folder, "region_method")
    (tmp_path / "t.csv").write_text("# units: length=mm, angle=rad\nxV,yV\n0,0\n", encoding="utf-8")
    proc = cli("command", folder, "t.csv", "-o", tmp_path / "c.csv", cwd=tmp_path)
    assert proc.returncode == 2 and len(proc.stderr.splitlines()) == 1, proc.stderr
    assert "results.nc has no attribute 'region_method'" in proc.stderr and "Traceback" not in proc.stderr
    assert str(folder / "results.nc") in proc.stderr and not (tmp_path / "c.csv").exists()


def test_refuses_a_model_that_does_not_reproduce_the_residuals(example_results, tmp_path):
    """A plugin whose model changed since the run: its f no longer gives the stored residuals."""
    folder = copy_results(example_results, tmp_path / "results")
    with h5py.File(folder / "results.nc", "r+") as f:
        f["residual"][0, 0] += 1e-4              # 0.1 um: more than rounding, less than the noise
    with pytest.raises(UserError, match="does not reproduce the stored residuals"):
        mechcal.load_results(folder)


def test_parameters_csv_must_match(example_results, tmp_path):
    folder = copy_results(example_results, tmp_path / "results")
    text = (folder / "parameters.csv").read_text().splitlines()
    cells = text[7].split(",")                 # l3 (header + x1P2 ... l3 on line 8)
    assert cells[0] == "l3"
    cells[2] = repr(float(cells[2]) + 1e-6)
    text[7] = ",".join(cells)
    (folder / "parameters.csv").write_text("\n".join(text) + "\n")
    with pytest.raises(UserError, match=r"parameters.csv: line 8: l3 = .* not of one run"):
        mechcal.load_results(folder)


def test_mechanism_file_carried_in_the_results(xy_table_results, tmp_path):
    res, folder, result = xy_table_results
    ds = result.dataset
    assert ds.attrs["mechanism_file_text"] == XY_TABLE
    (folder / "xy_table.yaml").rename(folder / "moved.yaml")        # the file is not needed
    try:
        loaded = mechcal.load_results(res)
    finally:
        (folder / "moved.yaml").rename(folder / "xy_table.yaml")
    assert loaded.mechanism.name == "xy_table"
    assert np.array_equal(loaded.d, result.d)
    ref = mechcal.load_mechanism(symbolic=folder / "xy_table.yaml")
    S = np.array([[10.0, 20.0], [250.0, -30.0], [500.0, 400.0]])
    V = ref.forward(result.d, S) + 0.5
    assert np.allclose(loaded.mechanism.f(result.d, S, V), ref.f(result.d, S, V), rtol=1e-12, atol=1e-12)
    # Given explicitly, the file must be the one of the run.
    assert np.array_equal(mechcal.load_results(res, symbolic=folder / "xy_table.yaml").d, result.d)
    other = tmp_path / "other.yaml"
    other.write_text(XY_TABLE.replace("x0: {value: 10.0", "x0: {value: 11.0"))
    with pytest.raises(UserError, match="not the mechanism file these results were calibrated with"):
        mechcal.load_results(res, symbolic=other)


def test_refuses_a_tampered_mechanism_file(xy_table_results, example_results, tmp_path):
    res, folder, _ = xy_table_results
    copy = copy_results(res, tmp_path / "results")
    _set_attr(copy, "mechanism_file_text", XY_TABLE.replace("s2*sin(gamma)", "s2*gamma"))
    with pytest.raises(UserError, match="does not match its recorded SHA-256"):
        mechcal.load_results(copy)
    with pytest.raises(UserError, match="registered mechanism 'trijoint_900h', not of a mechanism file"):
        mechcal.load_results(example_results, symbolic=folder / "xy_table.yaml")


def test_not_a_results_directory(tmp_path):
    with pytest.raises(UserError, match="no results.nc in this directory"):
        mechcal.load_results(tmp_path)
    (tmp_path / "results.nc").write_text("not HDF5")
    with pytest.raises(UserError, match="not a results file of mechcal"):
        mechcal.load_results(tmp_path)
