"""The printed report of the Trijoint example as an engineer reads it, and ``result.parameters``.

Every number the report prints is recomputed here from the Result, the data
and the truth file by other code (numpy on the raw arrays, the YAML file read
with PyYAML), and compared with what the report says; every table is read
back by splitting its lines on runs of two or more spaces
(:mod:`_report_util`, not the formatter that wrote them).
"""

from __future__ import annotations

import math
import re
import shutil
from datetime import datetime, timedelta, timezone

import numpy as np
import pytest
import yaml
from _cli_util import EXAMPLE
from _report_util import check_report, parse_tables, table, um, urad

from mechcal.core.named_parameters import Parameter, Parameters
from mechcal.core.units import small_angle, small_error, small_length

FILES = ("pipeline.yaml", "calibration.csv", "calibration.truth.yaml", "validation.csv")
KINDS = {"xV": "length", "yV": "length", "distance (planar)": "length"}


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


@pytest.fixture(scope="module")
def tables(example):
    return check_report(example[2], KINDS, expect=(
        "Errors (measured - computed", "Worst poses", "Iterations", "Parameters", "Identified vs true"))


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


def test_quantity_to_a_resolution():
    """A value to the place of a standard error's second digit, in µm / mm / µrad as it falls."""
    from mechcal.stages.table import quantity, value_at, with_error

    assert quantity(0.435, "mm", 0.01) == "440 µm"                   # 10 µm steps
    assert quantity(2.1, "mm", 0.001) == "2.100 mm"
    assert quantity(0.6908, "mm", 1e-4) == "690.8 µm"
    assert quantity(-1.981e-4, "rad", 1e-7) == "-198.1 µrad"
    assert quantity(float("nan"), "mm") == "-"
    assert with_error(1200.58974, 0.0403, "mm") == ("1200.590", "40 µm")
    assert with_error(600.43, 1.36, "mm") == ("600.4", "1.4 mm")
    assert with_error(-0.1501980668, 3.56e-6, "rad") == ("-0.1501981", "3.6 µrad")
    assert with_error(12.5, float("nan"), "mm") == ("12.5", "-")
    assert value_at(1234.5, 23.4) == "1234"


def test_table_text_and_html():
    """Widths from the content, two spaces between columns, spanning headers, groups; the same
    table as HTML."""
    from mechcal.stages.table import Column, Table

    t = Table([Column("joint", align="left"), Column("RMS", groups=("calibration", "after")),
               Column("max", groups=("calibration", "after")), Column("note", align="left")],
              title="Errors:", notes=("a note",))
    t.group("arm 1")
    t.add("a very long name", "1.87 µm", "5.72 µm", "")
    t.add("b", "-", "12.3 mm", "two  spaces")
    lines = t.text()
    assert lines[0] == "Errors:" and lines[-1] == "a note"
    got = parse_tables("\n".join(lines))
    assert len(got) == 1 and got[0].header == ["joint", "RMS", "max", "note"]
    assert got[0].rows == [["a very long name", "1.87 µm", "5.72 µm", "-"],
                           ["b", "-", "12.3 mm", "two spaces"]]
    assert got[0].groups == [(0, "arm 1")]
    assert "calibration" in lines[1] and "after" in lines[2]
    html = t.html()
    assert "<th colspan='2' class='g'>calibration</th>" in html
    assert "<tr class='group'><th colspan='4' class='l'>arm 1</th></tr>" in html
    assert html.count("<tr>") == 3 + 2 and "<td class='l'>two spaces</td>" in html
    with pytest.raises(ValueError, match="a row of 2 cells in a table of 4 columns"):
        t.add("x", "y")
    with pytest.raises(ValueError, match="a row of 1 cells"):
        Table(t.columns, [("x",)])


# --------------------------------------------------------------------------- the report
def test_every_table_parses(tables):
    """Every row as many cells as its header, every cell inside its column, units where declared."""
    assert len(tables) == 5
    errors = table(tables, "Errors (measured - computed")
    assert errors.header == ["output"] + ["RMS", "max"] * 4
    assert [r[0] for r in errors.rows] == ["xV", "yV", "distance (planar)"]
    params = table(tables, "Parameters")
    assert params.header == ["name", "unit", "nominal", "identified", "± s.e.", "change", "change / s.e."]


def test_verdict_is_the_first_line_and_says_what_it_means(example):
    _, r, text = example
    lines = text.splitlines()
    assert lines[0] == f"Verdict: {r.verdict.text()}"
    assert "the fit explains the data" in lines[0]
    from mechcal.core.verdict import explains_limit

    limit = 1 + max(0.25, 3.5 / math.sqrt(r.dof))             # docs/method.md, "Is the fit good?"
    assert f"{explains_limit(r.dof):.3g}" == f"{limit:.3g}" and f"(limit {limit:.3g})" in lines[0]
    meaning = lines[1]
    assert meaning.startswith(f'  ("{r.verdict.scale:.3g} times the stated sigma": the residuals, divided by '
                              f"the measurement noise stated in weights.sigma")
    assert f"noise alone stays below {limit:.3g} with {r.dof} degrees of freedom" in meaning


def test_errors_before_and_after_in_one_table(example, tables):
    """Per output and distance, RMS and max, calibration and validation, before and after (in µm)."""
    prep, r, text = example
    mech, cal = prep.mechanism, prep.calibration
    before_cal = mech.f(r.d_nominal, cal.S, cal.V)            # mm (data and mechanism units agree)
    sets = [(before_cal, r.residual), (r.validation.residual_nominal, r.validation.residual)]
    t = table(tables, "Errors (measured - computed")
    assert "distance: the length of the planar error vector (xV, yV)" in t.title
    for label, column in (("xV", lambda e: e[:, 0]), ("yV", lambda e: e[:, 1]),
                          ("distance (planar)", lambda e: np.hypot(e[:, 0], e[:, 1]))):
        cells = t.row(label)[1:]
        expected = []
        for before, after in sets:
            for e in (before, after):
                x = column(e)
                expected += [np.sqrt(np.mean(x**2)), np.abs(x).max()]
        np.testing.assert_allclose([um(c) for c in cells], np.array(expected) * 1000, rtol=5e-3,
                                   err_msg=label)
    # small errors in µm, the design's in mm
    assert t.row("distance (planar)")[1].endswith(" mm") and t.row("distance (planar)")[3].endswith(" µm")


def test_headline_is_the_validation_distance(example):
    _, r, text = example
    v = r.validation
    rms = [np.sqrt(np.mean(np.sum(e**2, axis=1))) for e in (v.residual_nominal, v.residual)]
    assert (f"Validation data (357 poses), distance RMS: {small_length(rms[0], 'mm')} at the design values, "
            f"{small_length(rms[1], 'mm')} after calibration.") in text.splitlines()


def test_worst_poses(example, tables):
    _, r, _ = example
    t = table(tables, "Worst poses after calibration (by distance; calibration data)")
    assert t.header == ["pose", "xV", "yV", "distance"]
    dist = np.hypot(r.residual[:, 0], r.residual[:, 1])
    order = np.argsort(-dist)[:5]
    assert [int(row[0]) for row in t.rows] == list(r.pose[order])
    assert [row[3] for row in t.rows] == [small_length(x, "mm") for x in dist[order]]


def test_condition_numbers_one_headline(example):
    """One C in the headline (m and rad, the paper's convention), the others on the line below."""
    _, r, text = example
    lines = text.splitlines()
    i = next(k for k, x in enumerate(lines) if x.startswith("Calibrability"))
    c = r.calibrability
    assert lines[i].startswith(f"Calibrability C = cond(JᵀJ) = {c['si']:.3g} (lengths in m, angles in rad: "
                               f"the paper's convention")
    assert f"{c['own_units']:.3g}" not in lines[i] and f"{c['scaled']:.3g}" not in lines[i]
    others = lines[i + 1]
    assert others.startswith("  C in the parameters' own units (mm, rad): ")
    assert f"{c['own_units']:.3g}" in others and f"with unit-norm columns: {c['scaled']:.3g}" in others
    s = r.singular_values[-1]
    root = math.sqrt(s.max() / s.min())                       # cond(J) from the singular values of JᵀJ
    m = re.search(r"√C = cond\(J\) = (\d+): the data determine the weakest combination of parameters "
                  r"(\d+) times less well", others)
    assert m and int(m[1]) == int(m[2]) == round(root)
    assert abs(root**2 / c["scaled"] - 1) < 1e-9
    # docs/method.md calls the SI number the paper's convention: about 2·10⁶ on the pin plate
    assert 1e6 < c["si"] < 5e6


def test_iterations_in_micrometres(example, tables):
    _, r, _ = example
    t = table(tables, "Iterations")
    assert t.header == ["iteration", "RMS", "max"]
    assert [int(row[0]) for row in t.rows] == list(range(r.n_iterations + 1))
    assert [row[1] for row in t.rows] == [small_length(x, "mm") for x in r.residual_rms]
    assert [row[2] for row in t.rows] == [small_length(x, "mm") for x in r.residual_max]


def test_parameters_to_the_precision_of_their_standard_errors(example, tables):
    """Identified values to the place of the standard error's second significant digit; change and
    change / s.e. from the Result; the table says what change / s.e. means."""
    _, r, text = example
    t = table(tables, "Parameters")
    for name, nom, val, ch, se, unit, _ in r.parameter_table():
        row = t.row(name)
        assert row[1] == unit and float(row[2]) == pytest.approx(nom, rel=1e-8)
        place = 1 - math.floor(math.log10(se))               # two significant digits of the s.e.
        assert len(row[3].split(".")[1]) == place, row
        assert abs(float(row[3]) - val) <= 0.5 * 10.0**-place + 1e-12, row
        se_printed = um(row[4]) / 1000 if unit == "mm" else urad(row[4]) / 1e6
        assert abs(se_printed - se) <= 0.5 * 10.0**-place + 1e-15, row
        assert len(re.sub(r"[^\d]", "", row[4]).lstrip("0")) == 2, row        # two digits of the s.e.
        change = um(row[5]) / 1000 if unit == "mm" else urad(row[5]) / 1e6
        assert abs(change - ch) <= 0.5 * 10.0**-place + 1e-15, row
        assert float(row[6]) == pytest.approx(ch / se, rel=5e-3), row
    assert t.row("l3")[3:5] == ["1200.590", "40 µm"] and t.row("beta2")[4] == "3.6 µrad"
    flat = " ".join(text.split())
    assert ("change / s.e.: the change in standard errors; beyond about 3 the data say the machine "
            "differs") in flat


def test_identified_against_the_truth_file(example, tables):
    _, r, text = example
    truth = yaml.safe_load((EXAMPLE / "calibration.truth.yaml").read_text(encoding="utf-8"))
    t = table(tables, "Identified vs true (simulated data: calibration.truth.yaml; machine seed 7")
    zs = []
    for j, name in enumerate(r.parameter_names):
        diff = r.d[j] - truth["d_true"][name]
        z = diff / r.std_error[j]
        zs.append(z)
        row = t.row(name)
        assert float(row[5]) == pytest.approx(z, abs=0.006)
        assert float(row[2]) == pytest.approx(truth["d_true"][name], rel=1e-9)
    assert np.abs(zs).max() < 3          # the standard errors are honest on the example
    assert f"RMS {np.sqrt(np.mean(np.square(zs))):.2f}" in text


def test_predicted_error_excludes_the_noise_beside_a_validation_rms(example):
    _, r, text = example
    line = next(x for x in text.splitlines() if x.startswith("Predicted positioning error"))
    assert small_length(r.accuracy.calibrated, "mm") + " RMS" in line
    assert "from the parameters' uncertainty alone; it excludes the probing noise, which the measured " \
           "validation RMS above includes" in line
    from dataclasses import replace

    from mechcal.report import format_report

    alone = format_report(replace(r, validation=None))     # no validation: nothing to stand beside
    line = next(x for x in alone.splitlines() if x.startswith("Predicted positioning error"))
    assert line.endswith("from the parameters' uncertainty alone")


def test_report_date_and_time_utc(example):
    _, r, text = example
    m = re.search(r"; report of (\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ)$", text.splitlines()[2])
    assert m, text.splitlines()[2]
    when = datetime.strptime(m[1], "%Y-%m-%dT%H:%M:%SZ").replace(tzinfo=timezone.utc)
    assert abs(datetime.now(timezone.utc) - when) < timedelta(hours=1)
    from mechcal.report import format_report

    assert "; report of 2025-01-02T03:04:05Z" in format_report(r, now="2025-01-02T03:04:05Z")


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
    tables = check_report(text, KINDS)
    t = table(tables, "Errors (measured - computed")
    assert t.header == ["output"] + ["RMS", "max"] * 4
    row = t.row("distance (planar)")
    assert row[1:3] == ["-", "-"]                             # not recomputed without the data
    assert um(row[3]) == pytest.approx(1000 * np.sqrt(np.mean(np.sum(r.residual**2, axis=1))), rel=5e-3)
    assert any(x.startswith("-: not computed") for x in t_notes(text, t))


def t_notes(text, t):
    lines = text.splitlines()
    return lines[t.line + 1 + len(t.rows) + len(t.groups):][:3]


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
    tables = check_report(text, {"x": "length", "y": "length", "z": "length"})
    t = table(tables, "Errors (measured - computed")
    assert "distance: the length of the 3-D error vector (x, y, z)" in t.title
    row = t.row("distance (3-D)")
    dist = np.linalg.norm(r.residual, axis=1)
    assert um(row[3]) == pytest.approx(1000 * np.sqrt(np.mean(dist**2)), rel=5e-3)
    assert um(row[4]) == pytest.approx(1000 * dist.max(), rel=5e-3)


def _stand_in(mechanism, names, kinds):
    """Only what :func:`mechcal.report.evidence.collect` reads of a Result."""
    from types import SimpleNamespace

    n = 3
    return SimpleNamespace(mechanism=mechanism, constraint_names=names, constraint_kinds=kinds,
                           validation=None, outputs=None, residual=np.zeros((n, len(names))),
                           pose=np.arange(n), residual_rms=np.zeros(1), residual_max=np.zeros(1), stages={},
                           provenance={}, design=None)


def test_implicit_channels_have_no_distance():
    """Leg lengths are not coordinates of a point: the constraint residuals have no distance row."""
    from types import SimpleNamespace

    from mechcal.report.evidence import collect

    legs = tuple(f"leg{i}" for i in range(1, 7))
    hexapod = _stand_in("hexapod", legs, ("length",) * 6)
    mech = SimpleNamespace(explicit=False, output_names=("x", "y", "z"), output_kinds=("length",) * 3,
                           length_unit="mm")
    assert collect(hexapod, mech).columns == ()
    assert collect(hexapod).columns == ()             # without the mechanism: its registered class says so
    assert collect(hexapod).outputs.through_model and collect(hexapod).outputs.position == (0, 1, 2)
    # the registered class of an explicit mechanism: its outputs are the channels
    assert collect(_stand_in("trijoint_900h", ("xV", "yV"), ("length", "length"))).columns == (0, 1)
    assert collect(_stand_in("no_such_mechanism", ("xV", "yV"), ("length", "length"))).columns == ()


# --------------------------------------------------------------------------- the subspace stage
@pytest.fixture(scope="module")
def subspace_run(mechcal_cache_dir):
    """A short weak-subspace run on the example, choosing on lines (straightness), with validation."""
    from mechcal.pipeline.run import prepare, run_stages
    from mechcal.report import format_report

    pipe = {"mechanism": {"name": "trijoint_900h"},
            "data": {"calibration": str(EXAMPLE / "unmodelled_calibration.csv"),
                     "selection": str(EXAMPLE / "unmodelled_lines.csv"),
                     "validation": str(EXAMPLE / "unmodelled_validation.csv")},
            "weights": {"sigma": {"xV": 0.002, "yV": 0.002}},
            "subspace": {"iterations": 2, "free_directions": 1,
                         "objectives": [{"name": "mean_abs"}, {"name": "max_abs"}],
                         "optimizer": {"name": "weighted_sum_ga", "population": 12, "evaluations": 120,
                                       "seed": 1},
                         "select": "selection:straightness"}}
    import warnings

    from mechcal.errors import FitWarning

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FitWarning)
        prep = prepare(pipe)
        r, _ = run_stages(prep)
    return prep, r, format_report(r, mechanism=prep.mechanism, data=prep.run.data)


def test_subspace_tables_parse_in_micrometres(subspace_run):
    """The subspace stage's objectives in µm like the rest (no mm in e-notation), one table."""
    prep, r, text = subspace_run
    o = r.subspace
    tables = check_report(text, KINDS, expect=("Objectives of the solutions", "Per data set"))
    t = table(tables, "Objectives of the solutions")
    assert t.header == ["solution", *o.objective_labels] and "straightness" in o.objective_labels
    assert [label for _, label in t.groups] == [f"{w} data" for w in o.F]
    assert not re.search(r"\de-\d", "\n".join(" ".join(row) for row in t.rows))
    first = t.rows[0]                                         # calibration data, Gauss-Newton
    gn = o.F_gauss_newton["calibration"]
    assert [um(c) if c != "-" else np.nan for c in first[1:]] == pytest.approx(gn * 1000, rel=5e-3,
                                                                                  nan_ok=True)
    straight = table(tables, "Per data set")
    assert "straightness before" in straight.header
    assert straight.row("selection")[straight.header.index("straightness after")] != "-"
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


def test_parameters_grouped(example):
    """Parameters under group labels (as a serial arm's by joint), every row still parses."""
    from mechcal.stages.calibration.report import parameter_table

    _, r, _ = example
    groups = {n: ("arms" if n in ("l3", "l4") else "guides") for n in r.parameter_names if n[0] != "x"}
    t = parameter_table(r, groups)
    (parsed,) = parse_tables("\n".join(t.text()))
    assert [label for _, label in parsed.groups] == ["other", "guides", "arms"]   # as they first appear
    names = [row[0] for row in parsed.rows]
    assert sorted(names) == sorted(r.parameter_names) and names[:3] == ["x1P2", "x1P5", "x4V"]
    assert names[parsed.groups[2][0]:] == ["l3", "l4"]
