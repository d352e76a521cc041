"""The reports of implicit and self-calibrated machines: what they headline, what they compare with the truth.

* The errors shown are those of the *measured outputs*: for the hexapod (legs
  as constraints) the measured platform pose against the pose the model
  gives for the measured leg readings (recomputed here by scipy's
  least_squares, pose by pose), the leg residuals only as a second table; for
  the Trijoint with an encoder on O54 and the spindle position unmeasured,
  only ``phi54``: xV, yV are never an error channel nor a ranking.
* The truth comparison of a self-calibration compares what the data
  determine: the parameters with a standard error and the gauge-invariant
  quantities (their true values computed here from ``d_true`` by hand); a
  mixed calibration (two data files, two truth files) is compared too.
* Every table of these reports parses (:mod:`_report_util`).

The data are simulated by ``mechcal simulate`` (in-process), with truth files.
"""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml
from _report_util import check_report, table, um, urad

import mechcal
from mechcal.core.units import small_length

DESIGNS = Path(mechcal.mechanisms.__file__).parent / "designs"
LEG_SIGMA = {f"s{i}": 0.001 for i in range(1, 8)}
POSE_SIGMA = {"x": 0.001, "y": 0.001, "z": 0.001, "phi_x": 5e-6, "phi_y": 5e-6, "phi_z": 5e-6}
HEX_KINDS = {**{n: "length" for n in ("x", "y", "z", "distance (3-D)")},
             **{n: "angle" for n in ("phi_x", "phi_y", "phi_z")},
             **{f"leg{i}": "length" for i in range(1, 8)}}
ENC_KINDS = {"xV": "length", "yV": "length", "distance (planar)": "length", "phi54": "angle"}


def simulate(*args):
    from mechcal.cli import main

    assert main(["simulate", *map(str, args)]) == 0


def design_with(folder: Path, name: str, pattern: str, line: str) -> Path:
    text, n = re.subn(pattern, line, (DESIGNS / name).read_text(encoding="utf-8"), flags=re.M)
    assert n == 1
    path = folder / name
    path.write_text(text, encoding="utf-8")
    return path


def run(pipe):
    from mechcal.errors import FitWarning, RankDeficiencyWarning
    from mechcal.pipeline.run import prepare, run_stages
    from mechcal.report import format_report

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FitWarning)
        warnings.simplefilter("ignore", RankDeficiencyWarning)
        prep = prepare(pipe)
        r, failed = run_stages(prep)
    assert failed is None
    return prep, r, format_report(r, mechanism=prep.mechanism, data=prep.run.data)


@pytest.fixture(scope="module")
def encoder(tmp_path_factory, mechcal_cache_dir):
    """The Trijoint with an encoder on O54: self-calibration from s12, s15, phi54; a measured grid."""
    d = tmp_path_factory.mktemp("encoder")
    design = design_with(d, "trijoint_900h.yaml", r"^encoder: none$", "encoder: O54")
    base = ["-m", "trijoint_900h", "--design", design, "--angle-noise", "5urad", "--machine-seed", "4"]
    simulate(*base, "--seed", "5", "--unmeasured", "xV,yV", "-o", d / "self.csv")
    simulate(*base, "--seed", "6", "--targets", "grid", "--nx", "7", "--ny", "5", "--noise", "2um",
             "-o", d / "validation.csv")
    pipe = {"mechanism": {"name": "trijoint_900h", "options": {"encoder": "O54"}},
            "data": {"calibration": {"file": str(d / "self.csv"), "unmeasured": "outputs"},
                     "validation": str(d / "validation.csv")},
            "weights": {"sigma": {"xV": 0.002, "yV": 0.002, "phi54": 5e-6}}}
    return (d, *run(pipe))


@pytest.fixture(scope="module")
def hexapod_files(tmp_path_factory, mechcal_cache_dir):
    """A seven-leg hexapod: legs only (150 poses, tilts ±0.3 rad), and 40 poses with the pose measured."""
    d = tmp_path_factory.mktemp("hexapod")
    design = design_with(d, "hexapod.yaml", r"^legs: 6 ", "legs: 7 ")
    base = ["-m", "hexapod", "--design", design, "--targets", "random", "--encoder-noise", "1um",
            "--machine-seed", "2"]
    simulate(*base, "--count", "150", "--unmeasured", "outputs", "--seed", "3", "-o", d / "legs.csv")
    simulate(*base, "--count", "40", "--noise", "1um", "--angle-noise", "5urad", "--seed", "4",
             "-o", d / "validation.csv")
    return d


@pytest.fixture(scope="module")
def hexapod(hexapod_files):
    d = hexapod_files
    pipe = {"mechanism": {"name": "hexapod", "options": {"legs": 7}},
            "data": {"calibration": {"file": str(d / "legs.csv"), "unmeasured": "outputs"},
                     "validation": str(d / "validation.csv")},
            "weights": {"sigma": {**LEG_SIGMA, **POSE_SIGMA}}}
    return (d, *run(pipe))


@pytest.fixture(scope="module")
def mixed(hexapod_files):
    """12 poses with the platform pose measured (labels 1000...) and the 150 legs-only poses."""
    d = hexapod_files
    design = d / "hexapod.yaml"
    simulate("-m", "hexapod", "--design", design, "--targets", "random", "--encoder-noise", "1um",
             "--machine-seed", "2", "--count", "12", "--noise", "1um", "--angle-noise", "5urad",
             "--seed", "7", "-o", d / "ext.csv")
    lines = (d / "ext.csv").read_text(encoding="utf-8").splitlines()
    head = next(i for i, x in enumerate(lines) if not x.startswith("#"))
    lines[head + 1:] = [f"{1000 + int(x.split(',')[0])},{x.split(',', 1)[1]}" for x in lines[head + 1:]]
    (d / "ext.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")
    pipe = {"mechanism": {"name": "hexapod", "options": {"legs": 7}},
            "data": {"calibration": [{"file": str(d / "ext.csv")},
                                     {"file": str(d / "legs.csv"), "unmeasured": "outputs"}]},
            "weights": {"sigma": {**LEG_SIGMA, **POSE_SIGMA}}}
    return (d, *run(pipe))


def model_pose(mech, d, S, V0):
    """The pose the model gives for leg readings ``S``: least squares over the legs (scipy), per pose."""
    from scipy.optimize import least_squares

    out = np.empty_like(V0)
    for j in range(len(S)):
        def legs(v, s=S[j:j + 1]):
            return mech.f(d, s, v[None])[0]

        out[j] = least_squares(legs, V0[j], xtol=1e-14, ftol=1e-14, gtol=1e-14, x_scale="jac").x
    return out


def rms(x):
    return float(np.sqrt(np.mean(np.square(x))))


# --------------------------------------------------------------------------- item 3: what is headlined
def test_hexapod_headlines_the_pose_errors(hexapod):
    """The validation poses' measured pose against the model's pose from the legs, not leg residuals."""
    d, prep, r, text = hexapod
    mech, val = prep.mechanism, prep.run.data["validation"]
    after = val.V - model_pose(mech, r.d, val.S, val.V)
    before = val.V - model_pose(mech, r.d_nominal, val.S, val.V)
    dist = [np.linalg.norm(e[:, :3], axis=1) for e in (before, after)]
    tables = check_report(text, HEX_KINDS, expect=("Errors (measured - the model's outputs at the measured "
                                                   "inputs", "Constraint residuals", "Worst poses"))
    t = table(tables, "Errors (measured - the model's outputs")
    assert "distance: the length of the 3-D error vector (x, y, z)" in t.title
    assert [row[0] for row in t.rows] == ["x", "y", "z", "phi_x", "phi_y", "phi_z", "distance (3-D)"]
    assert t.header == ["output", "RMS", "max", "RMS", "max"]     # the validation set alone: legs only
    for k, name in enumerate(("x", "y", "z")):
        row = t.row(name)
        assert um(row[1]) == pytest.approx(1000 * rms(before[:, k]), rel=5e-3)
        assert um(row[3]) == pytest.approx(1000 * rms(after[:, k]), rel=5e-3)
        assert um(row[4]) == pytest.approx(1000 * np.abs(after[:, k]).max(), rel=5e-3)
    assert urad(t.row("phi_x")[3]) == pytest.approx(1e6 * rms(after[:, 3]), rel=5e-3)
    row = t.row("distance (3-D)")
    assert um(row[1]) == pytest.approx(1000 * rms(dist[0]), rel=5e-3)
    assert um(row[3]) == pytest.approx(1000 * rms(dist[1]), rel=5e-3)
    assert f"Validation data (40 poses), distance RMS: {row[1]} at the design values, {row[3]} after " \
           f"calibration" in text
    assert "RMS of the length channels" not in text
    # the leg residuals: a second table, what the fit minimises
    legs = table(tables, "Constraint residuals")
    assert [row[0] for row in legs.rows] == [f"leg{i}" for i in range(1, 8)]
    assert um(legs.row("leg1")[3]) == pytest.approx(1000 * rms(r.residual[:, 0]), rel=5e-3)
    # the calibration poses measure no output: ranked by what they measure, the legs
    worst = table(tables, "Worst poses after calibration (by the largest constraint residual")
    assert worst.header == ["pose"] + [f"leg{i}" for i in range(1, 8)]
    order = np.argsort(-np.abs(r.residual).max(axis=1))[:5]
    assert [int(x) for x in worst.column("pose")] == list(r.pose[order])


def test_self_calibration_without_measured_outputs_says_so(hexapod):
    """No data set measures an output: the headline says so and gives the predicted positioning error."""
    from dataclasses import replace

    from mechcal.report import format_report

    d, prep, r, _ = hexapod
    alone = replace(r, validation=None)
    text = format_report(alone, mechanism=prep.mechanism, data={"calibration": prep.run.data["calibration"]})
    tables = check_report(text, HEX_KINDS)
    assert not any(t.title.startswith("Errors (measured - the model") for t in tables)
    t = table(tables, "Errors (measured - computed)")           # the legs, the only errors there are
    assert [row[0] for row in t.rows] == [f"leg{i}" for i in range(1, 8)]
    line = next(x for x in text.splitlines() if x.startswith("No output is measured (self-calibration)"))
    after = um(re.search(r"design values, (\S+ [µm]m) after", line)[1])
    assert after == pytest.approx(1000 * rms(r.residual), rel=5e-3)
    assert um(re.search(r"are (\S+ [µm]m) RMS at the design values", line)[1]) > 100 * after
    assert line.endswith(f"the calibrated model's positioning error is predicted to be "
                         f"{small_length(r.accuracy.calibrated, 'mm')} RMS.")


def test_encoder_self_calibration_never_shows_unmeasured_outputs(encoder):
    """xV, yV are not measured by the calibration poses: no error of theirs, no ranking by them."""
    d, prep, r, text = encoder
    tables = check_report(text, ENC_KINDS, expect=("Errors (measured - computed", "Worst poses"))
    t = table(tables, "Errors (measured - computed")
    assert [row[0] for row in t.rows] == ["xV", "yV", "phi54", "distance (planar)"]
    for name in ("xV", "yV", "distance (planar)"):
        assert t.row(name)[1:5] == ["-"] * 4, t.row(name)        # calibration data: not measured
        assert all(c != "-" for c in t.row(name)[5:])             # validation data: measured
    j = r.constraint_names.index("phi54")
    assert urad(t.row("phi54")[3]) == pytest.approx(1e6 * rms(r.residual[:, j]), rel=5e-3)
    worst = table(tables, "Worst poses after calibration (by |phi54|; calibration data)")
    assert worst.header == ["pose", "phi54"]
    order = np.argsort(-np.abs(r.residual[:, j]))[:5]
    assert [int(x) for x in worst.column("pose")] == list(r.pose[order])
    # the estimated outputs' ~1e-10 µm "errors" are gone
    assert not re.search(r"\de-\d+ µm", text), text
    # the validation measures the outputs: the headline, with the frames it cannot see said
    assert re.search(r"^Validation data \(35 poses\), distance RMS: .* after calibration \(in the "
                     r"instrument's frames", text, re.M)


def test_mixed_calibration_errors_over_the_measured_poses(mixed):
    """12 of 162 poses measure the pose: the outputs' errors are theirs, through the model."""
    d, prep, r, text = mixed
    tables = check_report(text, HEX_KINDS)
    t = table(tables, "Errors (measured - the model's outputs")
    assert t.header == ["output", "RMS", "max", "RMS", "max"]
    cal = prep.calibration
    ext = np.isfinite(cal.V).all(axis=1)
    assert ext.sum() == 12
    after = cal.V[ext] - model_pose(prep.mechanism, r.d, cal.S[ext], cal.V[ext])
    assert um(t.row("x")[3]) == pytest.approx(1000 * rms(after[:, 0]), rel=5e-3)
    assert um(t.row("distance (3-D)")[4]) == pytest.approx(
        1000 * np.linalg.norm(after[:, :3], axis=1).max(), rel=5e-3)
    assert "calibration (12 of 162 poses)" in text
    assert "Calibration data (12 of 162 poses), distance RMS:" in text


# --------------------------------------------------------------------------- item 4: against the truth
def _z_rows(t):
    return {row[0]: row for row in t.rows}


def test_encoder_truth_compares_the_invariants(encoder):
    d, prep, r, text = encoder
    true = yaml.safe_load((d / "self.truth.yaml").read_text(encoding="utf-8"))["d_true"]
    t = table(check_report(text, ENC_KINDS), "Identified vs true (simulated data: self.truth.yaml")
    assert [g for _, g in t.groups] == ["parameters the data determine", "gauge-invariant quantities"]
    rows = _z_rows(t)
    assert sorted(rows) == sorted(["l3", "l4", "e54", "beta2 - beta5", "|P2-P5|", "P2-P5 along guide 5",
                                   "P2-P5 across guide 5"])
    w = np.array([true["x1P2"] - true["x1P5"], true["y1P2"] - true["y1P5"]])
    b5 = true["beta5"]
    by_hand = {"beta2 - beta5": true["beta2"] - b5, "|P2-P5|": np.hypot(*w),
               "P2-P5 along guide 5": np.cos(b5) * w[0] + np.sin(b5) * w[1],
               "P2-P5 across guide 5": np.cos(b5) * w[1] - np.sin(b5) * w[0]}
    inv = r.invariants
    for name, value in by_hand.items():
        k = inv.names.index(name)
        assert float(rows[name][2]) == pytest.approx(value, rel=1e-9, abs=1e-12)
        assert float(rows[name][5]) == pytest.approx((inv.values[k] - value) / inv.std_error[k], abs=0.006)
    z = [float(row[5]) for row in t.rows]
    assert max(abs(x) for x in z) < 3.5            # the invariants' standard errors are honest here
    note = next(x for x in text.splitlines() if x.startswith("Not compared: 8 parameter(s)"))
    assert note.endswith("x1P2, y1P2, x1P5, y1P5, beta2, beta5, x4V, y4V")


def test_hexapod_truth_compares_the_invariants(hexapod):
    d, prep, r, text = hexapod
    true = yaml.safe_load((d / "legs.truth.yaml").read_text(encoding="utf-8"))["d_true"]
    t = table(check_report(text, HEX_KINDS), "Identified vs true (simulated data: legs.truth.yaml")
    rows = _z_rows(t)
    assert len(rows) == 7 + 42 and "b1_x" not in rows and all(row[5] != "-" for row in t.rows)
    inv = r.invariants
    for i, j, tag in ((1, 2, "b"), (3, 7, "a"), (5, 6, "a")):
        name = f"|{tag}{i}-{tag}{j}|"
        pi = np.array([true[f"{tag}{i}_{c}"] for c in "xyz"])
        pj = np.array([true[f"{tag}{j}_{c}"] for c in "xyz"])
        k = inv.names.index(name)
        assert float(rows[name][2]) == pytest.approx(np.linalg.norm(pi - pj), rel=1e-9)
        assert float(rows[name][5]) == pytest.approx(
            (inv.values[k] - np.linalg.norm(pi - pj)) / inv.std_error[k], abs=0.006)
    assert "Not compared: 42 parameter(s)" in text


def test_mixed_calibration_is_compared_with_its_truth(mixed, tmp_path):
    from dataclasses import replace

    from mechcal.report.truth import read_truth

    d, prep, r, text = mixed
    t = table(check_report(text, HEX_KINDS), "Identified vs true (simulated data: ext.truth.yaml + "
                                             "legs.truth.yaml")
    assert len(t.rows) == 49 + 42 and r.rank == 49     # full rank: every parameter, and the invariants
    # truth files of different machines: no comparison
    for name in ("ext", "legs"):
        (tmp_path / f"{name}.csv").write_text("", encoding="utf-8")
        (tmp_path / f"{name}.truth.yaml").write_text((d / f"{name}.truth.yaml").read_text(encoding="utf-8"),
                                                     encoding="utf-8")
    moved = replace(r, provenance={**r.provenance,
                                   "data_source": f"{tmp_path / 'ext.csv'} + {tmp_path / 'legs.csv'}"})
    assert read_truth(moved) is not None
    other = yaml.safe_load((tmp_path / "ext.truth.yaml").read_text(encoding="utf-8"))
    other["d_true"]["l0_1"] += 0.01
    (tmp_path / "ext.truth.yaml").write_text(yaml.safe_dump(other), encoding="utf-8")
    assert read_truth(moved) is None
    (tmp_path / "ext.truth.yaml").unlink()                   # one file without a truth: none either
    assert read_truth(moved) is None
