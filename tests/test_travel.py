"""Travel limits: a design's ``input_ranges``, kept with the results, checked by ``mechcal command``."""

from __future__ import annotations

import json

import numpy as np
import pytest
from _cli_util import assert_user_error, snapshot
from test_command import read_commands, write_targets

import mechcal
from mechcal.core.design import Design
from mechcal.errors import UserError
from mechcal.io.designs import load_design


def test_the_packaged_trijoint_has_travel_limits_covering_its_plate(trijoint):
    limits = trijoint.input_ranges
    assert set(limits) == {"s12", "s15"}
    from mechcal.simulation import pin_plate

    S = trijoint.inverse(trijoint.nominal, pin_plate(trijoint))
    for j, name in enumerate(trijoint.input_names):
        lo, hi = limits[name]
        assert lo < S[:, j].min() and S[:, j].max() < hi          # the plate is inside the travel


def test_input_ranges_are_read_in_the_designs_units(tmp_path):
    base = (mechcal.load_mechanism("trijoint_900h").design.nominal)
    text = ["units: {length: m, angle: rad}", "nominal:"]
    text += [f"  {k}: {v / 1000 if k not in ('beta2', 'beta5') else v!r}" for k, v in base.items()]
    text += ["input_ranges:", "  s12: [0.1, 1.7]", "  s15: [0.2, 1.4]"]
    (tmp_path / "m.yaml").write_text("\n".join(text) + "\n")
    mech = mechcal.load_mechanism("trijoint_900h", design=tmp_path / "m.yaml")
    assert mech.design.input_ranges == {"s12": (0.1, 1.7), "s15": (0.2, 1.4)}        # as written, in m
    assert mech.input_ranges["s12"] == pytest.approx((100.0, 1700.0), rel=1e-15)   # the mechanism's mm
    # The calibrated model's design has its nominal values in mm: the limits keep their metres.
    cal = mech.design.with_nominal({k: v * 1000 for k, v in mech.design.nominal.items()},
                                   units={"length": "mm", "angle": "rad"})
    rebuilt = mechcal.load_mechanism("trijoint_900h", design=cal)
    assert rebuilt.input_ranges["s15"] == pytest.approx((200.0, 1400.0), rel=1e-15)


@pytest.mark.parametrize("ranges, needles", [
    ("  s13: [0, 1800]", ["input_ranges.s13", "line 3", "unknown input 's13'", "did you mean"]),
    ("  s12: [1800, 0]", ["input_ranges.s12", "line 3", "low < high"]),
    ("  s12: [5, 5]", ["input_ranges.s12", "low < high"]),
    ("  s12: [0]", ["input_ranges.s12", "line 3", "expected [low, high]"]),
    ("  s12: [0, .inf]", ["input_ranges.s12", "finite"]),
])
def test_bad_input_ranges_are_one_line_naming_file_key_and_line(tmp_path, ranges, needles):
    (tmp_path / "d.yaml").write_text(f"assembly_mode: 1\ninput_ranges:\n{ranges}\n")
    full = dict(mechcal.load_mechanism("trijoint_900h").design.nominal)
    nominal = "".join(f"  {k}: {v!r}\n" for k, v in full.items())
    text = (tmp_path / "d.yaml").read_text() + "nominal:\n" + nominal
    (tmp_path / "d.yaml").write_text(text)
    with pytest.raises(UserError) as err:
        mechcal.load_mechanism("trijoint_900h", design=tmp_path / "d.yaml")
    msg = str(err.value)
    assert "d.yaml" in msg and "\n" not in msg
    for n in needles:
        assert n in msg, msg


def test_input_ranges_follow_the_mechanisms_inputs_as_built():
    """A hexapod with its seventh leg has an input s7: a range for it is known only once it is built."""
    design = load_design(mechcal.load_mechanism("hexapod").design)
    from dataclasses import replace

    seven = replace(design, input_ranges={"s7": (600.0, 1200.0)})
    with pytest.raises(UserError, match="unknown input 's7'"):
        mechcal.load_mechanism("hexapod", design=seven)
    mech = mechcal.load_mechanism("hexapod", design=seven, legs=7)
    assert mech.input_ranges == {"s7": (600.0, 1200.0)}


def test_results_keep_the_travel_limits(example_results, tmp_path, cli):
    loaded = mechcal.load_results(example_results)
    assert loaded.mechanism.input_ranges == {"s12": (0.0, 1800.0), "s15": (0.0, 1500.0)}
    assert json.loads(loaded.attrs["design"])["input_ranges"] == {"s12": [0.0, 1800.0], "s15": [0.0, 1500.0]}
    proc = cli("export", example_results, "-f", "design", "-o", tmp_path / "cal.yaml", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    again = mechcal.load_mechanism("trijoint_900h", design=tmp_path / "cal.yaml")
    assert again.input_ranges == loaded.mechanism.input_ranges


def test_a_tampered_range_in_the_results_is_refused(example_results, tmp_path):
    from mechcal.results.loaded import design_of

    rec = json.loads(mechcal.load_results(example_results).attrs["design"])
    rec["input_ranges"] = {"s12": [1800.0, 0.0]}
    with pytest.raises(UserError, match="design.input_ranges.s12"):
        design_of({"design": json.dumps(rec)}, "results.nc")


def test_a_target_beyond_the_travel_is_an_error_naming_the_line(cli, example_results, tmp_path):
    """(3000, 0) mm has an inverse (carriages at 3.56 m and 3.70 m) but lies beyond the carriages' travel."""
    T = [[0.0, 0.0], [100.0, 50.0], [3000.0, 0.0]]
    targets = write_targets(tmp_path / "targets.csv", ["xV", "yV"], T)
    before = snapshot(tmp_path)
    proc = cli("command", example_results, targets, "-o", tmp_path / "commands.csv", cwd=tmp_path)
    assert_user_error(proc, tmp_path, before, ["targets.csv: line 5", "1 target(s) beyond the travel limits",
                                                "s12 = 3557", "0 ... 1800 mm", "lines 5", "--clip",
                                                "--allow-outside"])


def test_clip_commands_the_nearest_limit_and_allow_as_computed(cli, example_results, trijoint, tmp_path):
    T = [[0.0, 0.0], [3000.0, 0.0]]
    targets = write_targets(tmp_path / "targets.csv", ["xV", "yV"], T)
    loaded = mechcal.load_results(example_results)
    S_free = trijoint.inverse(loaded.d, np.array(T))
    assert (S_free[1] > [1800.0, 1500.0]).all()
    for flag, expected in (("--clip", [1800.0, 1500.0]), ("--allow-outside", S_free[1])):
        proc = cli("command", example_results, targets, "-o", tmp_path / "c.csv", flag, cwd=tmp_path)
        assert proc.returncode == 0, proc.stderr
        assert "1 beyond the travel limits" in proc.stdout
        assert "beyond the travel limits of trijoint_900h" in proc.stderr
        _, header, rows = read_commands(tmp_path / "c.csv")
        assert list(rows[:, header.index("outside_travel")]) == [0, 1]
        assert np.allclose(rows[0, 1:3], S_free[0], rtol=1e-12)                 # inside: untouched
        assert np.allclose(rows[1, 1:3], expected, rtol=1e-12)


def test_the_python_api_says_what_to_do_beyond_the_travel(example_results):
    from mechcal.results.commanding import OutsideTravel

    res = mechcal.load_results(example_results)
    with pytest.raises(OutsideTravel) as err:
        res.command([[0.0, 0.0], [3000.0, 0.0]])
    assert list(err.value.poses) == [1]
    with pytest.warns(UserWarning, match="travel limits"):
        c = res.command([[0.0, 0.0], [3000.0, 0.0]], travel="clip")
    assert c.outside_travel.tolist() == [False, True] and c.inputs[1].tolist() == [1800.0, 1500.0]
    # The predicted error is that of where the clipped command leads, finite.
    assert np.isfinite(c.predicted_error).all()
    with pytest.raises(UserError, match="travel: expected one of error, clip, allow"):
        res.command([[0.0, 0.0]], travel="ignore")


def test_a_design_without_limits_commands_anything_reachable():
    d = Design(nominal={"a": 1.0})
    assert d.input_ranges == {} and d.with_nominal({"a": 2.0}).input_range_units is None
