"""The subspace stage through the real command line (``mechcal run`` / ``mechcal validate``).

Every case copies the example (examples/trijoint_900h) into a fresh folder
and appends a ``subspace:`` block (small budgets).  Bad input: exit status 2,
exactly one line on stderr naming the file and the key, no traceback, nothing
written.  Good runs: results.nc holds the stage's variables, ``d`` is the
selected variant, and the report has a subspace section.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
from _cli_util import assert_user_error, copy_example, replace_text, snapshot

STAGE = """
subspace:
  iterations: {iterations}
  free_directions: {free_directions}
  freed: {freed}
  objectives:
    - {{name: {objective}, weight: {weight}}}
    - {{name: max_abs, weight: 1.0}}
  optimizer:
    name: {optimizer}
    population: {population}
    evaluations: {evaluations}
    seed: 0
  select: {select}
"""
DEFAULTS = {"iterations": 3, "free_directions": 2, "freed": "all", "objective": "mean_abs",
            "weight": 1.0, "optimizer": "weighted_sum_ga", "population": 20, "evaluations": 400,
            "select": "weights"}


def with_stage(folder, **settings):
    """Copy the example into ``folder`` and append a subspace block; return the folder."""
    d = copy_example(folder)
    text = STAGE.format(**{**DEFAULTS, **settings})
    with open(d / "pipeline.yaml", "a", encoding="utf-8") as fh:
        fh.write(text)
    return d


def open_results(path):
    import xarray as xr

    with xr.open_dataset(path) as ds:
        return ds.load()


# --------------------------------------------------------------------------- bad input
def _lines_calibration(d):
    """Replace calibration.csv by a straight-lines campaign with a ``line`` column."""
    import mechcal
    from mechcal.io.measurements import write_measurements_csv

    mech = mechcal.load_mechanism("trijoint_900h")
    targets, labels = mechcal.simulation.lines(mech, 3, 3, 20, (-540, 540), (-440, 440))
    sim = mechcal.simulate(mech, targets, noise=0.002, machine_seed=7, seed=4, line=labels)
    write_measurements_csv(d / "calibration.csv", mech, sim.data)


def _selection_without_lines(d):
    _lines_calibration(d)
    replace_text(d / "pipeline.yaml", "  validation: validation.csv",
                 "  selection: validation.csv\n  validation: validation.csv")


# name: (stage settings, extra edit of the copy or None, needles of the message)
BAD = {
    "free_directions_too_many": ({"free_directions": 11}, None,
                                 ["subspace.free_directions", "11", "10 free parameters"]),
    "iterations_zero": ({"iterations": 0}, None, ["subspace.iterations"]),
    "freed_unknown": ({"freed": "first"}, None, ["subspace.freed"]),
    "unknown_objective": ({"objective": "nope"}, None, ["subspace.objectives.0", "nope", "max_abs"]),
    "unknown_optimizer": ({"optimizer": "nope"}, None, ["subspace.optimizer.name", "nope", "nsga2"]),
    "negative_weight": ({"weight": -1.0}, None, ["subspace.objectives.0.weight"]),
    "population_one": ({"population": 1}, None, ["subspace.optimizer.population"]),
    "evaluations_zero": ({"evaluations": 0}, None, ["subspace.optimizer.evaluations"]),
    "straightness_without_lines": ({"objective": "straightness"}, None,
                                   ["calibration.csv", "subspace.objectives.0", "straightness", "line"]),
    "select_unknown_set": ({"select": "nowhere:max_abs"}, None, ["subspace.select", "nowhere"]),
    "select_unknown_objective": ({"select": "validation:nope"}, None,
                                 ["subspace.select", "nope", "max_abs"]),
    "select_set_not_given": ({"select": "selection:max_abs"}, None,
                             ["subspace.select", "selection"]),
    "select_bad_form": ({"select": "best"}, None, ["subspace.select", "best"]),
    # straightness can be an objective (the calibration data have lines), but the
    # selection data have none: 'selection:straightness' can choose nothing.
    "select_on_set_without_lines": ({"objective": "straightness", "select": "selection:straightness"},
                                    _selection_without_lines, ["subspace.select", "straightness", "line"]),
    # a criterion that is not searched (any registered objective may choose), on a set without lines
    "select_criterion_needs_lines": ({"select": "validation:straightness"}, None,
                                     ["subspace.select", "straightness", "line"]),
}


def _bad_copy(tmp_path, name):
    settings, edit, needles = BAD[name]
    d = with_stage(tmp_path / "work", **settings)
    if edit is not None:
        edit(d)
    return d, [re.compile(r"pipeline\.yaml: subspace\.")] + needles


@pytest.mark.parametrize("name", sorted(BAD))
def test_run_bad_subspace(name, cli, tmp_path):
    d, needles = _bad_copy(tmp_path, name)
    before = snapshot(d)
    out = d / "out"
    proc = cli("run", "pipeline.yaml", "--output", out, cwd=d)
    assert_user_error(proc, d, before, needles, outdir=out)


@pytest.mark.parametrize("name", sorted(BAD))
def test_validate_bad_subspace(name, cli, tmp_path):
    d, needles = _bad_copy(tmp_path, name)
    before = snapshot(d)
    proc = cli("validate", "pipeline.yaml", cwd=d)
    assert_user_error(proc, d, before, needles)


def test_unknown_subspace_key(cli, tmp_path):
    d = with_stage(tmp_path / "work")
    replace_text(d / "pipeline.yaml", "  free_directions: 2", "  free_direction: 2")
    before = snapshot(d)
    for args in (("run", "pipeline.yaml", "--output", d / "out"), ("validate", "pipeline.yaml")):
        proc = cli(*args, cwd=d)
        assert_user_error(proc, d, before, ["pipeline.yaml", "subspace.free_direction",
                                            "did you mean 'free_directions'"], outdir=d / "out")


def test_validate_good_subspace_pipeline(cli, tmp_path):
    d = with_stage(tmp_path / "work", optimizer="nsga2", select="validation:max_abs")
    before = snapshot(d)
    proc = cli("validate", "pipeline.yaml", cwd=d)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == "" and "OK" in proc.stdout
    assert snapshot(d) == before


# --------------------------------------------------------------------------- good runs
@pytest.fixture(scope="module")
def plain_run(cli, tmp_path_factory):
    d = copy_example(tmp_path_factory.mktemp("plain"))
    proc = cli("run", "pipeline.yaml", "--output", "out", "--quiet", cwd=d)
    assert proc.returncode == 0, proc.stderr
    return open_results(d / "out" / "results.nc")


@pytest.fixture(scope="module", params=["weighted_sum_ga", "nsga2"])
def stage_run(request, cli, tmp_path_factory):
    """``mechcal run`` with a subspace stage; the two optimizers differ by one word."""
    d = with_stage(tmp_path_factory.mktemp(f"stage_{request.param}"), optimizer="weighted_sum_ga",
                   select="validation:max_abs")
    if request.param == "nsga2":
        replace_text(d / "pipeline.yaml", "weighted_sum_ga", "nsga2")
    proc = cli("run", "pipeline.yaml", "--output", "out", cwd=d)
    return request.param, d, proc


def test_stage_run_succeeds(stage_run):
    name, d, proc = stage_run
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stdout + proc.stderr
    assert "error" not in proc.stderr
    assert sorted(p.name for p in (d / "out").iterdir()) == [".mechcal-files", "figures", "parameters.csv",
                                                            "report.html", "results.nc"]
    assert (d / "out" / "figures" / "pareto.png").is_file()
    assert not (d / "results").exists()


def test_stage_results_variables(stage_run, plain_run):
    name, d, proc = stage_run
    assert proc.returncode == 0, proc.stderr
    ds = open_results(d / "out" / "results.nc")
    dims = {
        "d_gauss_newton": ("parameter",),
        "d_variant": ("variant", "parameter"),
        "subspace_variables": ("variant", "free"),
        "subspace_lower": ("free",),
        "subspace_upper": ("free",),
        "objective": ("variant", "objective_name"),
        "validation_objective": ("variant", "objective_name"),
        "gauss_newton_objective": ("objective_name",),
        "gauss_newton_validation_objective": ("objective_name",),
        "objective_weight": ("objective_name",),
        "best_history": ("evaluation",),
        "selected_variant": (),
    }
    for var, want in dims.items():
        assert var in ds, f"results.nc lacks {var}"
        assert ds[var].dims == want, f"{var}: dims {ds[var].dims}, expected {want}"
    assert list(ds["free"].values) == ["i1_c8", "i1_c9", "i2_c8", "i2_c9", "i3_c8", "i3_c9"]
    assert list(ds["objective_name"].values) == ["mean_abs", "max_abs"]
    assert ds.attrs["subspace_optimizer"] == name
    assert ds.attrs["subspace_select"] == "validation:max_abs"
    n_var = ds.sizes["variant"]
    if name == "nsga2":
        assert n_var > 1, "NSGA-II should give several variants"
    else:
        assert n_var == 1
    # d is the selected variant, or the plain solution where none beats it on the validation data
    sel = int(ds["selected_variant"])
    assert sel == ds.attrs["selected_variant"]
    assert -1 <= sel < n_var
    val = ds["validation_objective"].sel(objective_name="max_abs").values
    gn_val = float(ds["gauss_newton_validation_objective"].sel(objective_name="max_abs"))
    best = int(np.argmin(val))
    assert sel == (best if val[best] < gn_val else -1)
    expected_d = ds["d_gauss_newton"].values if sel < 0 else ds["d_variant"].values[sel]
    np.testing.assert_array_equal(ds["d"].values, expected_d)
    # the plain solution is that of the same pipeline without the stage
    np.testing.assert_array_equal(ds["d_gauss_newton"].values, plain_run["d"].values)
    np.testing.assert_array_equal(ds["d_history"].values, plain_run["d_history"].values)
    # the validation residuals belong to the selected design
    np.testing.assert_allclose(np.abs(ds["validation_residual"].values).max(),
                               gn_val if sel < 0 else val[sel], rtol=1e-12)
    # variants inside their bounds; the history of the best so far
    X = ds["subspace_variables"].values
    assert np.all(X >= ds["subspace_lower"].values) and np.all(X <= ds["subspace_upper"].values)
    ev, hist = ds["evaluation"].values, ds["best_history"].values
    assert np.all(np.diff(ev) > 0) and np.all(np.diff(hist) <= 0)
    assert ev[-1] == 400
    assert np.all(np.isfinite(ds["objective"].values))


def test_stage_report(stage_run):
    name, d, proc = stage_run
    assert proc.returncode == 0, proc.stderr
    assert "Subspace stage" in proc.stdout
    assert "validation:max_abs" in proc.stdout
    assert ("NSGA-II" if name == "nsga2" else "GA:") in proc.stdout
