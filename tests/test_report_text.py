"""The printed report as an engineer reads it, and ``result.parameters``.

Every number the report prints is recomputed here from the Result, the data
and the truth file by other code (numpy on the raw arrays, the YAML file read
with PyYAML), and compared with what the report says.
"""

from __future__ import annotations

import math
import re
import shutil

import numpy as np
import pytest
import yaml
from _cli_util import EXAMPLE

from mechcal.core.named_parameters import Parameter, Parameters
from mechcal.core.units import small_angle, small_error, small_length

FILES = ("pipeline.yaml", "calibration.csv", "calibration.truth.yaml", "validation.csv")


@pytest.fixture(scope="module")
def example(tmp_path_factory, mechcal_cache_dir):
    """The example pipeline, with its truth file beside the data, run in memory: (prep, result, text)."""
    from mechcal.pipeline.run import prepare, run_stages
    from mechcal.report import format_report

    d = tmp_path_factory.mktemp("report_text")
    for name in FILES:
        shutil.copyfile(EXAMPLE / name, d / name)
    prep = prepare(d / "pipeline.yaml")
    result, failed = run_stages(prep)
    assert failed is None
    text = format_report(result, mechanism=prep.mechanism, data=prep.run.data)
    return prep, result, text


# --------------------------------------------------------------------------- formatters
def test_small_angle_and_length():
    assert small_angle(3.5625e-6, "rad") == "3.56 µrad"
    assert small_angle(-1.98e-4, "rad") == "-198 µrad"
    assert small_angle(2.5e-3, "rad") == "2.5 mrad"
    assert small_angle(1.0, "deg") == "17.45 mrad"                    # 1° = 17.453 mrad
    arcsec = math.pi / 180 / 3600
    assert small_angle(arcsec, "rad", style="arcsec") == "1″"
    assert small_angle(2.0, "urad", style="arcsec") == f"{2e-6 / arcsec:.3g}″" == "0.413″"
    assert small_angle(2.0, "deg", style="arcsec") == "2°"
    assert small_error(0.002018, "mm") == small_length(0.002018, "mm") == "2.02 µm"
    assert small_error(2e-6, "rad") == "2 µrad"
    with pytest.raises(ValueError):
        small_angle(1.0, "rad", style="grad")


# --------------------------------------------------------------------------- the report
def _row(text, label):
    """The cells of the report line that starts with ``label``, as (value, unit) pairs."""
    line = next(x for x in text.splitlines() if x.strip().startswith(label))
    return re.findall(r"(-?[\d.]+(?:e[-+]\d+)?) (µm|mm|µrad|mrad)", line[len(label) + 2:]), line


def _um(value, unit):
    return float(value) * {"µm": 1.0, "mm": 1000.0}[unit]


def test_verdict_is_the_first_line(example):
    _, r, text = example
    assert text.splitlines()[0] == f"Verdict: {r.verdict.text()}"
    assert "the fit explains the data" in text.splitlines()[0]


def test_errors_before_and_after_in_one_table(example):
    """Per channel and distance, RMS and max, calibration and validation, before and after (in µm)."""
    prep, r, text = example
    mech, cal = prep.mechanism, prep.calibration
    before_cal = mech.f(r.d_nominal, cal.S, cal.V)            # mm (data and mechanism units agree)
    sets = [(before_cal, r.residual), (r.validation.residual_nominal, r.validation.residual)]
    assert "distance: the length of the planar error vector (xV, yV)" in text
    for label, column in (("xV", lambda e: e[:, 0]), ("yV", lambda e: e[:, 1]),
                          ("distance (planar)", lambda e: np.hypot(e[:, 0], e[:, 1]))):
        cells, line = _row(text, label)
        assert len(cells) == 8, line
        expected = []
        for before, after in sets:
            for e in (before, after):
                x = column(e)
                expected += [np.sqrt(np.mean(x**2)), np.abs(x).max()]
        got = [_um(v, u) for v, u in cells]
        np.testing.assert_allclose(got, np.array(expected) * 1000, rtol=5e-3, err_msg=line)
    # small errors in µm, the design's in mm
    assert re.search(r"distance \(planar\)\s+1\.8\d+ mm", text)
    assert re.search(r"2\.5\d µm", _row(text, "distance (planar)")[1])


def test_worst_poses(example):
    _, r, text = example
    lines = text.splitlines()
    i = next(k for k, x in enumerate(lines) if x.startswith("Worst poses after calibration (by distance"))
    dist = np.hypot(r.residual[:, 0], r.residual[:, 1])
    order = np.argsort(-dist)[:5]
    for line, j in zip(lines[i + 2:i + 7], order):
        cells = line.split()
        assert int(cells[0]) == r.pose[j]
        assert cells[-2:] == small_length(dist[j], "mm").split()


def test_condition_numbers_and_their_meaning(example):
    _, r, text = example
    s = r.singular_values[-1]
    root = math.sqrt(s.max() / s.min())                       # cond(J) from the singular values of JᵀJ
    flat = " ".join(text.split())                             # the meaning is wrapped for a terminal
    m = re.search(r"√C = cond\(J\) = (\d+): the data determine the weakest combination of parameters "
                  r"(\d+) times less well", flat)
    assert m, text
    assert int(m[1]) == int(m[2]) == round(root)
    assert abs(root**2 / r.calibrability["scaled"] - 1) < 1e-9


def test_iterations_in_micrometres(example):
    _, r, text = example
    lines = text.splitlines()
    i = next(k for k, x in enumerate(lines) if x.startswith("Iterations"))
    for k in range(r.n_iterations + 1):
        cells = lines[i + 2 + k].split()
        assert int(cells[0]) == k
        assert " ".join(cells[1:3]) == small_length(r.residual_rms[k], "mm")
        assert " ".join(cells[3:5]) == small_length(r.residual_max[k], "mm")


def test_parameter_table_changes_and_errors_in_small_units(example):
    _, r, text = example
    for name, nom, val, ch, se, unit, _ in r.parameter_table():
        line = next(x for x in text.splitlines() if x.split()[:2] == [name, unit])
        assert small_error(ch, unit) in line and small_error(se, unit) in line, line
        cells = line.split()
        assert float(cells[2]) == pytest.approx(nom, rel=1e-8)
        assert float(cells[3]) == pytest.approx(val, rel=1e-9)
    assert re.search(r"^  beta2\s+rad .* µrad\s+\S+ µrad$", text, re.M)


def test_identified_against_the_truth_file(example):
    _, r, text = example
    truth = yaml.safe_load((EXAMPLE / "calibration.truth.yaml").read_text(encoding="utf-8"))
    assert "Identified vs true (simulated data: calibration.truth.yaml; machine seed 7" in text
    zs = []
    for j, name in enumerate(r.parameter_names):
        diff = r.d[j] - truth["d_true"][name]
        z = diff / r.std_error[j]
        zs.append(z)
        line = next(x for x in text.splitlines() if x.split()[:2] == [name, r.parameter_units[j]]
                    and x.split()[-1].startswith(("+", "-")) and "." in x.split()[-1])
        assert float(line.split()[-1]) == pytest.approx(z, abs=0.006)
        assert small_error(diff, r.parameter_units[j]) in line
    # the standard errors are honest on the example: |z| below 3 for every dimension
    assert np.abs(zs).max() < 3
    assert f"RMS {np.sqrt(np.mean(np.square(zs))):.2f}" in text


def test_no_truth_file_no_comparison(example, tmp_path):
    from mechcal.report.truth import read_truth

    _, r, _ = example
    assert read_truth(r) is not None
    from dataclasses import replace

    moved = replace(r, provenance={**r.provenance, "data_source": str(tmp_path / "calibration.csv")})
    assert read_truth(moved) is None
    (tmp_path / "calibration.truth.yaml").write_text("mechanism: hexapod\nd_true: {}\n", encoding="utf-8")
    assert read_truth(moved) is None                          # another mechanism's truth: ignored
    (tmp_path / "calibration.truth.yaml").write_text("{{{", encoding="utf-8")
    assert read_truth(moved) is None                          # not YAML: no comparison, no crash


def test_a_report_from_the_result_alone(example):
    """``format_report(result)`` (no mechanism, no data): the Result's own numbers, the design's
    calibration errors from the first iteration."""
    from mechcal.report import format_report

    _, r, _ = example
    text = format_report(r)
    cells, line = _row(text, "all channels")
    first = [r.residual_rms[0] * 1000, r.residual_max[0] * 1000]
    assert [_um(v, u) for v, u in cells] == pytest.approx(first, rel=5e-3)
    cells, _ = _row(text, "distance (planar)")
    assert len(cells) == 6                                    # calibration after, validation before and after


def test_distance_is_3d_for_a_serial_arm():
    """A serial arm measured in x, y, z: the distance is the 3-D length of the error vector."""
    import mechcal
    from mechcal.core.data import from_arrays
    from mechcal.report import format_report
    from mechcal.simulation import manufacturing_errors

    m = mechcal.load_mechanism("serial_mdh")
    rng = np.random.default_rng(0)
    d = m.nominal + manufacturing_errors(m, rng)
    S = rng.uniform(-np.pi, np.pi, (60, 6))
    V = m.forward(d, S) + rng.normal(0, 0.02, (60, 3))
    r = mechcal.calibrate(m, from_arrays(m, S, V), free="identifiable", sigma={c: 0.02 for c in "xyz"})
    text = format_report(r, mechanism=m, data=from_arrays(m, S, V))
    assert "distance: the length of the 3-D error vector (x, y, z)" in text
    cells, line = _row(text, "distance (3-D)")
    dist = np.linalg.norm(r.residual, axis=1)
    assert _um(*cells[2]) == pytest.approx(1000 * np.sqrt(np.mean(dist**2)), rel=5e-3), line
    assert _um(*cells[3]) == pytest.approx(1000 * dist.max(), rel=5e-3), line


def _stand_in(mechanism, names, kinds):
    """Only what :func:`mechcal.report.evidence.collect` reads of a Result."""
    from types import SimpleNamespace

    n = 3
    return SimpleNamespace(mechanism=mechanism, constraint_names=names, constraint_kinds=kinds,
                           validation=None, outputs=None, residual=np.zeros((n, len(names))),
                           pose=np.arange(n), residual_rms=np.zeros(1), residual_max=np.zeros(1), stages={})


def test_implicit_channels_have_no_distance():
    """Leg lengths are not coordinates of a point: per channel only, no distance row."""
    from types import SimpleNamespace

    from mechcal.report.evidence import collect

    legs = tuple(f"leg{i}" for i in range(1, 7))
    hexapod = _stand_in("hexapod", legs, ("length",) * 6)
    mech = SimpleNamespace(explicit=False, output_names=("x", "y", "z"), output_kinds=("length",) * 3,
                           length_unit="mm")
    assert collect(hexapod, mech).columns == ()
    assert collect(hexapod).columns == ()             # without the mechanism: its registered class says so
    # the registered class of an explicit mechanism: its outputs are the channels
    assert collect(_stand_in("trijoint_900h", ("xV", "yV"), ("length", "length"))).columns == (0, 1)
    assert collect(_stand_in("no_such_mechanism", ("xV", "yV"), ("length", "length"))).columns == ()


# --------------------------------------------------------------------------- result.parameters
def test_parameters_mapping(example):
    _, r, _ = example
    params = r.parameters
    assert isinstance(params, Parameters) and list(params) == list(r.parameter_names)
    assert len(params) == 10
    for (name, nom, val, ch, se, unit, note), p in zip(r.parameter_table(), params.values()):
        assert (p.name, p.value, p.std_error, p.unit, p.nominal, p.note) == (name, val, se, unit, nom, note)
        assert p.change == ch and float(p) == val and p.free
    with pytest.raises(TypeError):
        params["l3"] = 1.0                                    # read-only
    with pytest.raises(KeyError):
        params["nope"]


def test_parameter_repr_like_lmfit(example):
    _, r, _ = example
    for p in r.parameters.values():
        m = re.fullmatch(rf"{p.name} = (-?\d+\.(\d+)) ± (0\.(\d+)) {p.unit}", repr(p))
        assert m, repr(p)
        assert len(m[2]) == len(m[4])                         # value and error to the same decimal place
        se_digits = m[4].lstrip("0")
        assert len(se_digits) == 2 or float(m[3]) >= 1        # the error to two significant digits
        step = 10.0 ** -len(m[2])
        assert abs(float(m[1]) - p.value) <= step / 2 + 1e-12
        assert abs(float(m[3]) - p.std_error) <= step / 2 + 1e-12
    assert repr(r.parameters["l3"]) == "l3 = 1200.590 ± 0.040 mm"
    assert repr(r.parameters).startswith("Parameters(\n  x1P2  = -2099.3092 ± 0.0099 mm,\n")


def test_parameters_without_a_standard_error():
    fixed = Parameter("l3", 1200.0, 0.0, "mm", 1200.0, "fixed", free=False)
    assert repr(fixed) == "l3 = 1200 mm (fixed)"
    weak = Parameter("d3", 12.5, math.nan, "mm", 12.0, "not identifiable: d2 + d3")
    assert repr(weak) == "d3 = 12.5 mm (not identifiable: d2 + d3)"
    big = Parameter("x", 1234.5, 23.4, "mm", 1200.0)
    assert repr(big) == "x = 1234 ± 23 mm"                  # no decimals for an error above 10
    ps = Parameters.from_arrays(["a", "b"], [1.0, 2.0], [0.0, 0.5], ["mm", "rad"], [1.0, 1.5],
                                ["fixed", ""])
    assert [p.free for p in ps.values()] == [False, True]
    assert ps["b"].change == 0.5 and repr(ps["b"]) == "b = 2.00 ± 0.50 rad"
    assert repr(Parameters()) == "Parameters()"


def test_parameters_from_results_file_agree(example, tmp_path):
    """The same class built from the results dataset's variables gives the same items."""
    _, r, _ = example
    ds = r.dataset
    back = Parameters.from_arrays(list(ds["parameter"].values), ds["d"].values, ds["std_error"].values,
                                  ds["unit"].values, ds["d_nominal"].values, ds["std_error_note"].values)
    assert [repr(p) for p in back.values()] == [repr(p) for p in r.parameters.values()]
