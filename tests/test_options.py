"""Design options from the command line (``--option k=v``), design files that change options only,
``mechcal design show``, and what ``plugins --check`` says of its sample poses."""

from __future__ import annotations

import pytest
import yaml
from _cli_util import assert_user_error, snapshot
from _results_util import XY_TABLE

import mechcal
from mechcal.errors import UserError


def test_a_design_file_of_options_only_takes_the_packaged_values(tmp_path):
    (tmp_path / "hexapod7.yaml").write_text("legs: 7\n")
    mech = mechcal.load_mechanism("hexapod", tmp_path / "hexapod7.yaml")
    packaged = mechcal.load_mechanism("hexapod", legs=7)
    assert mech.legs == 7 and mech.input_names == packaged.input_names
    assert (mech.nominal == packaged.nominal).all()
    assert mech.design.extras["manufacturing_errors"] == packaged.design.extras["manufacturing_errors"]
    assert mech.design.source == str(tmp_path / "hexapod7.yaml")


def test_an_options_only_file_cannot_change_the_units_of_the_packaged_values(tmp_path):
    (tmp_path / "d.yaml").write_text("legs: 7\nunits: {length: m}\n")
    with pytest.raises(UserError) as err:
        mechcal.load_mechanism("hexapod", tmp_path / "d.yaml")
    msg = str(err.value)
    assert "d.yaml" in msg and "units" in msg and "line 2" in msg and "without 'nominal'" in msg, msg
    (tmp_path / "same.yaml").write_text("units: {length: mm}\nassembly_mode: -1\n")     # the same: fine
    same = mechcal.load_mechanism("trijoint_900h", tmp_path / "same.yaml")
    assert same.design.options["assembly_mode"] == -1


def test_a_mechanism_without_a_packaged_design_still_needs_nominal(tmp_path):
    (tmp_path / "xy.yaml").write_text(XY_TABLE)
    (tmp_path / "d.yaml").write_text("description: nothing else\n")
    mech = mechcal.load_mechanism(symbolic=tmp_path / "xy.yaml", design=tmp_path / "d.yaml")
    assert mech.design.nominal["x0"] == 10.0              # a mechanism file's own values are its design


def test_simulate_with_an_option_and_with_an_options_file(cli, tmp_path):
    (tmp_path / "hexapod7.yaml").write_text("legs: 7\n")
    common = ["simulate", "-m", "hexapod", "--targets", "random", "--count", "20", "--encoder-noise", "1um",
              "--unmeasured", "outputs", "--seed", "3"]
    a = cli(*common, "--option", "legs=7", "-o", "a.csv", cwd=tmp_path)
    b = cli(*common, "--design", "hexapod7.yaml", "-o", "b.csv", cwd=tmp_path)
    assert a.returncode == 0 and b.returncode == 0, a.stderr + b.stderr
    body = ["".join(t for t in (tmp_path / f).read_text().splitlines(True) if not t.startswith("#"))
            for f in ("a.csv", "b.csv")]
    assert body[0] == body[1] and "pose,s1,s2,s3,s4,s5,s6,s7\n" in body[0]
    truth = yaml.safe_load((tmp_path / "a.truth.yaml").read_text())
    assert truth["options"] == {"legs": 7} and "b7_x" in truth["d_true"]


@pytest.mark.parametrize("option, needles", [
    ("legs", ["--option", "expected NAME=VALUE"]),
    ("legs=8", ["--option legs", "must be 6 or 7, got 8"]),
    ("leg=7", ["--option", "unknown option 'leg' for hexapod", "legs"]),
    ("legs=", ["--option", "has no value"]),
])
def test_bad_options_are_one_line_and_write_nothing(cli, tmp_path, option, needles):
    before = snapshot(tmp_path)
    proc = cli("simulate", "-m", "hexapod", "--option", option, "-o", tmp_path / "out" / "x.csv",
               cwd=tmp_path)
    assert_user_error(proc, tmp_path, before, needles, outdir=tmp_path / "out")
    proc = cli("plugins", "--check", "hexapod", "--option", option, cwd=tmp_path)
    assert_user_error(proc, tmp_path, before, needles)


def test_plugins_check_with_a_design_and_options(cli, tmp_path):
    proc = cli("plugins", "--check", "hexapod", "--option", "legs=7", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "options                     legs=7" in proc.stdout
    assert "r=7 inputs" in proc.stdout and "hexapod: OK" in proc.stdout
    (tmp_path / "m.yaml").write_text("encoder: O54\n")
    proc = cli("plugins", "--check", "trijoint_900h", "--design", "m.yaml", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "q=3 outputs" in proc.stdout and "m.yaml" in proc.stdout
    # The encoder's reading is derived: the pin plate still serves (two commanded outputs).
    assert "inside the design's pin plate" in proc.stdout
    proc = cli("plugins", "--design", "m.yaml", cwd=tmp_path)
    assert proc.returncode == 2 and "are for --check NAME" in proc.stderr


def test_plugins_check_says_which_sample_route_and_why(cli, tmp_path):
    proc = cli("plugins", "--check", "serial_mdh", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    line = next(t for t in proc.stdout.splitlines() if "sample poses" in t)
    assert "inputs near zero" in line and "no pin_plate section" in line and "no random_poses" in line
    assert "no input_ranges" in line
    proc = cli("plugins", "--check", "planar_4rpr", cwd=tmp_path)
    line = next(t for t in proc.stdout.splitlines() if "forward kinematics" in t)
    assert line.rstrip().endswith("rad") and " mm, " in line, line           # x, y in mm; theta in rad


def test_sample_poses_inside_the_input_ranges(tmp_path):
    from mechcal.plugins import sample_poses

    ranges = ", ".join(f"q{i}: [-0.5, 0.5]" for i in range(1, 7))
    (tmp_path / "arm.yaml").write_text("input_ranges: {" + ranges + "}\n")
    arm = mechcal.load_mechanism("serial_mdh", tmp_path / "arm.yaml")
    S, V, how, real = sample_poses(arm, 5)
    assert real and "inside the design's input_ranges" in how and ((S > -0.5) & (S < 0.5)).all()
    assert abs(arm.forward(arm.nominal, S) - V).max() == 0.0


def test_design_show_prints_the_packaged_file_and_its_path(cli, tmp_path):
    proc = cli("design", "show", "trijoint_900h", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    first, *rest = proc.stdout.splitlines()
    path = first.split("the packaged design, ", 1)[1]
    assert path.endswith("trijoint_900h.yaml")
    with open(path, encoding="utf-8") as f:
        assert "\n".join(rest[:-1]) == f.read().rstrip("\n")
    assert rest[-1].startswith("# options (defaults filled in): assembly_mode=1")
    (tmp_path / "xy.yaml").write_text(XY_TABLE)
    proc = cli("design", "show", "xy.yaml", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "the design of the mechanism file" in proc.stdout.splitlines()[0]
    shown = yaml.safe_load(proc.stdout)
    assert shown["nominal"]["x0"] == 10.0 and shown["units"] == {"length": "mm", "angle": "rad"}


def test_random_poses_of_an_arm_by_its_joint_ranges(cli, tmp_path):
    """``--targets random`` on a 3-D arm: joints uniform in the default +-pi/2, or the design's ranges."""
    import numpy as np

    proc = cli("simulate", "-m", "serial_mdh", "--targets", "random", "--count", "40", "--noise", "0",
               "--seed", "2", "-o", "arm.csv", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    arm = mechcal.load_mechanism("serial_mdh")
    data = mechcal.read_measurements(str(tmp_path / "arm.csv"), arm)
    assert data.n == 40 and (np.abs(data.S) <= np.pi / 2).all() and np.ptp(data.S, axis=0).min() > 1.5
    truth = yaml.safe_load((tmp_path / "arm.truth.yaml").read_text())
    d_true = np.array([truth["d_true"][n] for n in arm.parameter_names])
    assert np.abs(arm.forward(d_true, data.S) - data.V).max() < 1e-9          # the true machine, noise 0
    assert truth["targets"]["kind"] == "random inputs"
    (tmp_path / "arm.yaml").write_text("input_ranges: {q1: [0.0, 0.3], q6: [-3.0, 3.0]}\n")
    proc = cli("simulate", "-m", "serial_mdh", "--design", "arm.yaml", "--targets", "random", "--count",
               "40", "-o", "arm2.csv", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    S = mechcal.read_measurements(str(tmp_path / "arm2.csv"), arm).S
    assert ((S[:, 0] >= 0) & (S[:, 0] <= 0.3)).all() and np.abs(S[:, 5]).max() > np.pi / 2
    assert (np.abs(S[:, 1:5]) <= np.pi / 2).all()
    (tmp_path / "p.yaml").write_text("joints: RRPRRR\n")
    before = snapshot(tmp_path)
    proc = cli("simulate", "-m", "serial_mdh", "--design", "p.yaml", "--targets", "random", "-o",
               tmp_path / "out" / "x.csv", cwd=tmp_path)
    assert_user_error(proc, tmp_path, before, ["--targets random", "input_ranges for q3"],
                      outdir=tmp_path / "out")


def test_grid_targets_say_what_they_need(cli, tmp_path):
    before = snapshot(tmp_path)
    proc = cli("simulate", "-m", "planar_4rpr", "--targets", "grid", "--x", "-10", "10", "--y", "-10", "10",
               "-o", tmp_path / "out" / "x.csv", cwd=tmp_path)
    assert_user_error(proc, tmp_path, before, ["exactly two commanded outputs", "has 3 (x, y, theta)",
                                                "--targets FILE"], outdir=tmp_path / "out")


def test_blas_threads_from_the_environment(monkeypatch):
    from mechcal._threads import ENV, blas_threads

    monkeypatch.setenv(ENV, "3")
    assert blas_threads() == 3
    monkeypatch.setenv(ENV, "three")
    with pytest.warns(UserWarning, match="MECHCAL_BLAS_THREADS='three' is not a whole number"):
        assert blas_threads() == 1


def test_blas_limit_holds_inside_and_restores_the_callers_setting(monkeypatch):
    from threadpoolctl import threadpool_info, threadpool_limits

    from mechcal._threads import ENV, limited

    def threads():
        return {lib["filepath"]: lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"}

    if not threads():
        pytest.skip("no BLAS library that threadpoolctl can control")
    monkeypatch.setenv(ENV, "1")
    with threadpool_limits(limits=2, user_api="blas"):
        outside = threads()
        with limited():                               # must set: 2 -> 1
            assert set(threads().values()) == {1}
            with limited():                           # already 1: nothing to set or restore
                assert set(threads().values()) == {1}
            assert set(threads().values()) == {1}
        assert threads() == outside


def test_warnings_name_the_callers_line_not_mechcals(monkeypatch):
    """A warning points at the script's line that called mechcal (however deep in mechcal it arose)."""
    import mechcal
    from mechcal._threads import ENV, blas_threads
    from mechcal.errors import FitWarning
    from mechcal.simulation import pin_plate

    monkeypatch.setenv(ENV, "three")
    with pytest.warns(UserWarning, match="not a whole number") as caught:
        blas_threads()
    assert caught[0].filename == __file__
    mech = mechcal.load_mechanism("trijoint_900h")
    sim = mechcal.simulate(mech, pin_plate(mech), noise=0.02, machine_seed=1, seed=2)
    monkeypatch.delenv(ENV)
    with pytest.warns(FitWarning, match="times the stated sigma") as caught:
        mechcal.calibrate(mech, sim.data, sigma={"xV": 0.002, "yV": 0.002})
    assert [w.filename for w in caught if w.category is FitWarning] == [__file__]


def test_a_warning_names_the_line_that_called_mechcal_also_through_a_library_calling_back():
    """mechcal -> a library (pymoo) -> mechcal -> warn: the warning names this test's line, not the
    library's (frames inside the package are made by compiling code under its folder)."""
    import inspect
    import os

    import mechcal.errors

    folder = os.path.dirname(os.path.abspath(mechcal.errors.__file__))
    space = {"warn": mechcal.errors.warn}
    exec(compile("def inner():\n    warn('deep', UserWarning)\n", os.path.join(folder, "_inner.py"), "exec"),
         space)
    exec(compile("def outer(library, inner):\n    return library(inner)\n", os.path.join(folder, "_outer.py"),
                 "exec"), space)

    def library(callback):
        return callback()

    with pytest.warns(UserWarning, match="deep") as caught:
        line = inspect.currentframe().f_lineno + 1
        space["outer"](library, space["inner"])
    assert (caught[0].filename, caught[0].lineno) == (__file__, line)
