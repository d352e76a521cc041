"""Bad input through the real command line: exit status 2, one line on stderr, nothing written.

Every case copies the example (examples/trijoint_900h) into a fresh folder,
breaks one thing, and runs ``python -m mechcal.cli run pipeline.yaml --output
out`` there.  The error must be exactly one stderr line that names the file
and the key or the line/pose, and says what is wrong; stdout must hold no
report; no traceback anywhere; and no file or folder may appear (neither the
``--output`` folder nor the pipeline's own ``results``).
"""

from __future__ import annotations

import re

import pytest
from _cli_util import (
    EXAMPLE,
    assert_user_error,
    copy_example,
    drop_column,
    drop_units_comment,
    keep_rows,
    replace_text,
    set_cell,
    snapshot,
)


def single_pose(label):
    """The message names pose ``label`` and no other pose."""
    return re.compile(rf"\bposes? {label}(?![\d,])")


# --------------------------------------------------------------------------- the cases
# Each case edits the copy of the example in ``d`` and returns
# ``(pipeline argument, [what the one-line message must contain])``.
CASES = {}


def case(fn):
    CASES[fn.__name__] = fn
    return fn


@case
def missing_pipeline_file(d):
    return "nonexistent.yaml", ["nonexistent.yaml", "not found"]


@case
def missing_calibration_file(d):
    (d / "calibration.csv").unlink()
    return "pipeline.yaml", ["pipeline.yaml", "data.calibration", "calibration.csv", "not found"]


@case
def missing_validation_file(d):
    replace_text(d / "pipeline.yaml", "validation: validation.csv", "validation: held_out.csv")
    return "pipeline.yaml", ["pipeline.yaml", "data.validation", "held_out.csv", "not found"]


@case
def unknown_mechanism(d):
    replace_text(d / "pipeline.yaml", "name: trijoint_900h", "name: trijoint_9000")
    return "pipeline.yaml", ["pipeline.yaml", "mechanism", "unknown mechanism", "'trijoint_9000'",
                             "trijoint_900h"]


@case
def unknown_key_top_level(d):
    replace_text(d / "pipeline.yaml", "\nsolver:", "\nsolvr:")
    return "pipeline.yaml", ["pipeline.yaml", "solvr", "unknown key", "did you mean 'solver'"]


@case
def unknown_key_nested(d):
    replace_text(d / "pipeline.yaml", "max_iterations: 20", "max_iteratons: 3")
    return "pipeline.yaml", ["pipeline.yaml", "solver.max_iteratons", "unknown key",
                             "did you mean 'max_iterations'"]


@case
def unknown_key_in_data(d):
    replace_text(d / "pipeline.yaml", "validation: validation.csv", "validaton: validation.csv")
    return "pipeline.yaml", ["pipeline.yaml", "data.validaton", "unknown key",
                             "did you mean 'validation'"]


@case
def wrong_type_integer(d):
    replace_text(d / "pipeline.yaml", "max_iterations: 20", "max_iterations: ten")
    return "pipeline.yaml", ["pipeline.yaml", "solver.max_iterations", "integer", "'ten'"]


@case
def out_of_range_integer(d):
    replace_text(d / "pipeline.yaml", "max_iterations: 20", "max_iterations: 0")
    return "pipeline.yaml", ["pipeline.yaml", "solver.max_iterations", "1", "0"]


@case
def wrong_choice(d):
    replace_text(d / "pipeline.yaml", "scaling: columns", "scaling: rows")
    return "pipeline.yaml", ["pipeline.yaml", "solver.scaling", "'rows'", "columns"]


@case
def invalid_yaml(d):
    replace_text(d / "pipeline.yaml", "  sigma: {xV: 0.002, yV: 0.002}", "  sigma: {xV: 0.002, yV: 0.002")
    return "pipeline.yaml", ["pipeline.yaml", "YAML", re.compile(r"line \d+")]


@case
def pipeline_not_a_mapping(d):
    (d / "pipeline.yaml").write_text("- mechanism\n- data\n")
    return "pipeline.yaml", ["pipeline.yaml", "mapping"]


@case
def unknown_free_parameter(d):
    replace_text(d / "pipeline.yaml", "free: all", "free: [x1P2, l3, l33]")
    return "pipeline.yaml", ["pipeline.yaml", re.compile(r"parameters(\.|: )free"), "'l33'",
                             "unknown parameter"]


@case
def unknown_fixed_parameter(d):
    replace_text(d / "pipeline.yaml", "free: all", "free: all\n  fixed: [beta7]")
    return "pipeline.yaml", ["pipeline.yaml", re.compile(r"parameters(\.|: )fixed"), "'beta7'",
                             "unknown parameter"]


@case
def unknown_sigma_channel(d):
    replace_text(d / "pipeline.yaml", "sigma: {xV: 0.002, yV: 0.002}", "sigma: {xV: 0.002, zV: 0.002}")
    return "pipeline.yaml", ["pipeline.yaml", "weights.sigma.zV", "unknown channel", "yV"]


@case
def csv_missing_column(d):
    drop_column(d / "calibration.csv", "yV")
    return "pipeline.yaml", ["calibration.csv", "missing column", "'yV'"]


@case
def csv_unknown_column(d):
    replace_text(d / "calibration.csv", "pose,s12,s15,xV,yV", "pose,s12,s15,xV,yv")
    return "pipeline.yaml", ["calibration.csv", "line 4", "unknown column 'yv'",
                             "expected s12, s15, xV, yV"]


@case
def csv_misspelt_column(d):
    replace_text(d / "calibration.csv", "pose,s12,s15,xV,yV", "pose,s12,s155,xV,yV")
    return "pipeline.yaml", ["calibration.csv", "line 4", "unknown column 's155'",
                             "did you mean 's15'"]


@case
def csv_non_numeric_cell(d):
    line = set_cell(d / "calibration.csv", 15, "s12", "abc")
    assert line == 20
    return "pipeline.yaml", ["calibration.csv", "line 20", "column 's12': 'abc' is not a number"]


@case
def csv_empty_cell(d):
    line = set_cell(d / "calibration.csv", 30, "xV", "")
    return "pipeline.yaml", ["calibration.csv", f"line {line}", "column 'xV': '' is not a number"]


@case
def csv_nan_cell(d):
    line = set_cell(d / "calibration.csv", 15, "s15", "nan")
    return "pipeline.yaml", ["calibration.csv", f"line {line}", "column 's15': 'nan' is not a finite number"]


@case
def csv_inf_cell(d):
    line = set_cell(d / "calibration.csv", 16, "yV", "inf")
    return "pipeline.yaml", ["calibration.csv", f"line {line}", "column 'yV': 'inf' is not a finite number"]


@case
def csv_minus_inf_cell(d):
    line = set_cell(d / "calibration.csv", 17, "xV", "-Infinity")
    return "pipeline.yaml", ["calibration.csv", f"line {line}",
                             "column 'xV': '-Infinity' is not a finite number"]


@case
def validation_csv_nan_cell(d):
    line = set_cell(d / "validation.csv", 200, "xV", "NaN")
    return "pipeline.yaml", ["validation.csv", f"line {line}", "column 'xV': 'NaN' is not a finite number"]


@case
def csv_short_row(d):
    lines = (d / "calibration.csv").read_text().splitlines()
    lines[9] = ",".join(lines[9].split(",")[:-1])  # line 10: one cell short
    (d / "calibration.csv").write_text("\n".join(lines) + "\n")
    return "pipeline.yaml", ["calibration.csv", "line 10", "cells"]


@case
def csv_duplicate_pose(d):
    set_cell(d / "calibration.csv", 11, "pose", "10")
    return "pipeline.yaml", ["calibration.csv", "pose", "10", "more than once"]


@case
def fewer_poses_than_parameters(d):
    keep_rows(d / "calibration.csv", 4)  # 4 poses x 2 equations < 10 free parameters
    return "pipeline.yaml", ["calibration.csv", "4 poses", "10 parameters"]


@case
def equations_equal_parameters(d):
    keep_rows(d / "calibration.csv", 5)  # 10 equations, 10 parameters: no degree of freedom
    return "pipeline.yaml", ["calibration.csv", "5 poses", "10 parameters"]


@case
def unreachable_pose_arccos(d):
    # s12 far along guide 2: |O23 - O54| > l3 + l4, the arccos argument leaves [-1, 1].
    set_cell(d / "calibration.csv", 42, "s12", "5000")
    return "pipeline.yaml", ["calibration.csv", single_pose(42), "domain"]


@case
def unreachable_pose_in_validation(d):
    set_cell(d / "validation.csv", 100, "s15", "-4000")
    return "pipeline.yaml", ["validation.csv", single_pose(100), "domain"]


@case
def unreachable_spindle_position(d):
    # The spindle cannot be 5 m to the right with the arms of 1.2 m: pose 42 alone is bad.
    set_cell(d / "calibration.csv", 42, "xV", "5000")
    return "pipeline.yaml", ["calibration.csv", single_pose(42)]


@case
def units_not_declared(d):
    drop_units_comment(d / "calibration.csv")
    return "pipeline.yaml", ["calibration.csv", "unit", "not declared"]


@case
def units_conflicting(d):
    replace_text(d / "pipeline.yaml", "data:\n", "data:\n  units: {length: m, angle: rad}\n")
    return "pipeline.yaml", ["calibration.csv", "'mm'", "'m'"]


@case
def unknown_unit_in_pipeline(d):
    replace_text(d / "pipeline.yaml", "data:\n", "data:\n  units: {length: inch}\n")
    return "pipeline.yaml", ["pipeline.yaml", "data.units.length", "'inch'"]


@pytest.mark.parametrize("name", sorted(CASES))
def test_run_bad_input(name, cli, tmp_path):
    d = copy_example(tmp_path / "work")
    pipeline, needles = CASES[name](d)
    before = snapshot(d)
    out = d / "out"
    proc = cli("run", pipeline, "--output", out, cwd=d)
    assert_user_error(proc, d, before, needles, outdir=out)


# `validate` checks what `run` checks before it calibrates: the same one-line errors.
VALIDATE_BAD = ["missing_pipeline_file", "unknown_key_nested", "wrong_type_integer",
                "csv_missing_column", "csv_non_numeric_cell", "fewer_poses_than_parameters",
                "unreachable_pose_arccos", "unreachable_spindle_position", "units_not_declared",
                "unknown_sigma_channel"]


@pytest.mark.parametrize("name", VALIDATE_BAD)
def test_validate_bad_input(name, cli, tmp_path):
    d = copy_example(tmp_path / "work")
    pipeline, needles = CASES[name](d)
    before = snapshot(d)
    proc = cli("validate", pipeline, cwd=d)
    assert_user_error(proc, d, before, needles)


def test_validate_good_pipeline_writes_nothing(cli, tmp_path):
    d = copy_example(tmp_path / "work")
    before = snapshot(d)
    proc = cli("validate", "pipeline.yaml", cwd=d)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    assert "OK" in proc.stdout and "trijoint_900h" in proc.stdout
    assert "99 poses" in proc.stdout and "357 poses" in proc.stdout
    assert snapshot(d) == before
    assert not (d / "results").exists()


def test_validate_units_from_pipeline(cli, tmp_path):
    """A CSV without a units comment is fine when the pipeline gives the units."""
    d = copy_example(tmp_path / "work")
    drop_units_comment(d / "calibration.csv")
    drop_units_comment(d / "validation.csv")
    replace_text(d / "pipeline.yaml", "data:\n", "data:\n  units: {length: mm, angle: rad}\n")
    before = snapshot(d)
    proc = cli("validate", "pipeline.yaml", cwd=d)
    assert proc.returncode == 0, proc.stderr
    assert snapshot(d) == before


def test_api_bad_input_raises_user_error(tmp_path, monkeypatch):
    import mechcal

    monkeypatch.chdir(tmp_path)
    with pytest.raises(mechcal.UserError, match=r"solvr.*did you mean 'solver'"):
        mechcal.run_pipeline({"mechanism": {"name": "trijoint_900h"},
                              "data": {"calibration": "calibration.csv"}, "solvr": {}},
                             output=tmp_path / "out")
    with pytest.raises(mechcal.UserError, match="trijoint_900h"):
        mechcal.load_mechanism("no_such_machine")
    assert list(tmp_path.iterdir()) == []


def test_domain_error_during_solve_emits_no_numpy_warning():
    """Poses outside the domain in the solver's hot path: a DomainError, not a RuntimeWarning.

    (The CLI prints every warning caught during a run, so a numpy 'invalid value
    encountered in arccos' would add lines to the one-line error.)
    """
    import warnings

    import mechcal
    from mechcal.io.measurements import read_measurements

    mech = mechcal.load_mechanism("trijoint_900h")
    data = read_measurements(EXAMPLE / "calibration.csv", mech)
    S = data.S.copy()
    S[42, 0] = 5000.0  # |O23 - O54| > l3 + l4: arccos of more than 1
    for method in ("f", "f_and_df_dd", "derivatives"):
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            with pytest.raises(mechcal.DomainError) as info:
                getattr(mech, method)(mech.nominal, S, data.V)
        assert info.value.poses == (42,), method


@pytest.mark.parametrize("fixed, hold, message", [
    (["l3"], ["l3"], "gauge.hold: 'l3' is fixed already"),
    ([], "every", "gauge.hold: holds every free parameter: none is left to calibrate"),
])
def test_holds_refused_alike_by_the_api_and_validate(cli, tmp_path, fixed, hold, message):
    """One rule for the gauge's holds: the API's solve and `mechcal validate` (no solve) refuse alike."""
    import mechcal

    mech = mechcal.load_mechanism("trijoint_900h")
    hold = list(mech.parameter_names) if hold == "every" else hold
    data = mechcal.read_measurements(EXAMPLE / "calibration.csv", mech)
    with pytest.raises(mechcal.UserError, match=re.escape(message)):
        mechcal.calibrate(mech, data, gauge=hold, fixed=fixed)
    d = copy_example(tmp_path / "work")
    fixed_line = f"  fixed: [{', '.join(fixed)}]\n"
    text = (d / "pipeline.yaml").read_text().replace("  free: all ", fixed_line + "  free: all ")
    (d / "pipeline.yaml").write_text(text + f"\ngauge: {{hold: [{', '.join(hold)}]}}\n")
    before = snapshot(d)
    proc = cli("validate", "pipeline.yaml", cwd=d)
    assert_user_error(proc, d, before, ["pipeline.yaml", message])
