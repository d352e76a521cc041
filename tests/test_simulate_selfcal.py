"""``mechcal simulate`` writes self-calibration data; ``mechcal.simulate`` leaves outputs unmeasured.

* ``--unmeasured outputs`` (or a list) writes the inputs and the measured
  outputs only, with the truth file beside it; the file reads back with
  ``read_measurements(..., unmeasured="outputs")`` and self-calibrates: the
  seven-leg hexapod's 12 gauge motions, the Trijoint encoder's 3.
* ``--targets random --count N`` draws from the mechanism's workspace
  (``random_poses``), seeded; ``--x``/``--y`` are refused there.
* The channels that stay measured are those of the fully measured simulation
  of the same seeds; bad ``--unmeasured`` values are one-line errors.
* The Python side: per-channel noise, NaN only for derived outputs (an
  encoder's reading), the readings of a machine with unmodelled errors.
"""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml

import mechcal
import mechcal.mechanisms
from mechcal.errors import RankDeficiencyWarning, UserError
from mechcal.simulation import UnmodelledErrors

DESIGNS = Path(mechcal.mechanisms.__file__).parent / "designs"


def design_with(folder: Path, name: str, pattern: str, line: str) -> Path:
    """A copy of the packaged design ``name`` with the option line ``pattern`` replaced by ``line``."""
    text, n = re.subn(pattern, line, (DESIGNS / name).read_text(encoding="utf-8"), flags=re.M)
    assert n == 1
    path = folder / name
    path.write_text(text, encoding="utf-8")
    return path


def header(path: Path) -> list[str]:
    line = next(x for x in path.read_text(encoding="utf-8").splitlines() if not x.startswith("#"))
    return line.split(",")


def calibrate(mech, data, sigma):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RankDeficiencyWarning)
        return mechcal.calibrate(mech, data, sigma=sigma)


def test_hexapod_self_calibration_file(cli, tmp_path):
    design = design_with(tmp_path, "hexapod.yaml", r"^legs: 6\b.*$", "legs: 7")
    args = ["simulate", "-m", "hexapod", "--design", design, "--targets", "random", "--count", "250",
            "--encoder-noise", "1um", "--unmeasured", "outputs", "--machine-seed", "2", "--seed", "3"]
    proc = cli(*args, "-o", "hex.csv", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert header(tmp_path / "hex.csv") == ["pose"] + [f"s{i}" for i in range(1, 8)]
    truth = yaml.safe_load((tmp_path / "hex.truth.yaml").read_text(encoding="utf-8"))
    assert truth["unmeasured"] == ["x", "y", "z", "phi_x", "phi_y", "phi_z"]
    assert truth["targets"]["kind"] == "random" and truth["targets"]["n"] == 250
    assert truth["targets"]["workspace"]["z"] == [620.0, 780.0] and len(truth["d_true"]) == 49

    mech = mechcal.load_mechanism("hexapod", design)
    data = mechcal.read_measurements(tmp_path / "hex.csv", mech, unmeasured="outputs")
    assert data.unmeasured == mech.output_names and np.isnan(data.V).all() and data.n == 250
    r = calibrate(mech, data, {f"s{i}": 1e-3 for i in range(1, 8)})
    # The design's workspace tilts by ±0.1 rad only: 250 such poses calibrate the hexapod no better
    # than its nominal (docs/selfcal.md), and the verdict says so.
    assert r.rank == 37 and r.verdict.code == "warning", r.verdict.reasons
    assert any("not clearly better than the nominal" in why for why in r.verdict.reasons)
    assert [nd.text for nd in r.null_space] == [
        f"gauge: {frame} {what} {axis}" for frame in ("base", "platform")
        for what in ("translation", "rotation") for axis in "xyz"]
    true = mech.invariants(np.array(list(truth["d_true"].values())))
    inv = r.invariants
    z = [(v - true[n][0]) / se for n, v, se in zip(inv.names, inv.values, inv.std_error)]
    assert np.abs(z).max() < 4.0

    # Seeded: the same seed gives the same file.
    again = cli(*args, "-o", "again.csv", cwd=tmp_path)
    assert again.returncode == 0, again.stderr
    strip = [line for line in (tmp_path / "again.csv").read_text().splitlines() if not line.startswith("#")]
    assert strip == [line for line in (tmp_path / "hex.csv").read_text().splitlines()
                     if not line.startswith("#")]


def test_trijoint_encoder_file(cli, tmp_path):
    design = design_with(tmp_path, "trijoint_900h.yaml", r"^encoder: none$", "encoder: O54")
    base = ["simulate", "-m", "trijoint_900h", "--design", design, "--angle-noise", "5urad",
            "--machine-seed", "4", "--seed", "5"]
    proc = cli(*base, "--unmeasured", "xV,yV", "-o", "self.csv", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert header(tmp_path / "self.csv") == ["pose", "s12", "s15", "phi54"]
    full = cli(*base, "-o", "full.csv", cwd=tmp_path)
    assert full.returncode == 0, full.stderr
    assert header(tmp_path / "full.csv") == ["pose", "s12", "s15", "xV", "yV", "phi54"]

    mech = mechcal.load_mechanism("trijoint_900h", design)
    data = mechcal.read_measurements(tmp_path / "self.csv", mech, unmeasured="outputs")
    same = mechcal.read_measurements(tmp_path / "self.csv", mech, unmeasured=["yV", "xV"])
    assert data.unmeasured == same.unmeasured == ("xV", "yV")
    ref = mechcal.read_measurements(tmp_path / "full.csv", mech)
    # What stays measured is what the fully measured simulation of the same seeds measured.
    assert np.array_equal(data.S, ref.S) and np.array_equal(data.V[:, 2], ref.V[:, 2])
    assert np.isnan(data.V[:, :2]).all()
    r = calibrate(mech, data, {"phi54": 5e-6})
    assert r.rank == 6 and r.verdict.code == "explains", r.verdict.reasons
    assert [nd.text for nd in r.null_space][:3] == [
        "gauge: translation x", "gauge: translation y", "gauge: rotation"]
    truth = [yaml.safe_load((tmp_path / f"{n}.truth.yaml").read_text()) for n in ("self", "full")]
    assert truth[0]["d_true"] == truth[1]["d_true"] and truth[0]["unmeasured"] == ["xV", "yV"]
    assert truth[0]["noise"]["outputs"] == {"xV": 0.002, "yV": 0.002, "phi54": pytest.approx(5e-6)}


@pytest.mark.parametrize("extra, needle", [
    (["--unmeasured", "xV,zV"], "--unmeasured"),
    (["--unmeasured", ","], "--unmeasured"),
    (["-m", "hexapod", "--targets", "random", "--x", "0", "1"], "--x and --y"),
    (["-m", "hexapod"], "use --targets random"),
])
def test_bad_requests_are_one_line(cli, tmp_path, extra, needle):
    args = ["simulate", "-m", "trijoint_900h", *extra, "-o", "x.csv"]
    # The last -m wins in argparse: the hexapod cases name it after the Trijoint.
    proc = cli(*args, cwd=tmp_path)
    assert proc.returncode == 2 and len(proc.stderr.splitlines()) == 1, proc.stderr
    assert needle in proc.stderr and "Traceback" not in proc.stderr
    assert not list(tmp_path.iterdir())


# --------------------------------------------------------------------------- the Python side
def test_unmeasured_keeps_the_streams(trijoint, plate):
    full = mechcal.simulate(trijoint, plate, noise=2e-3, encoder_noise=1e-3, machine_seed=1, seed=2)
    part = mechcal.simulate(trijoint, plate, noise=2e-3, encoder_noise=1e-3, machine_seed=1, seed=2,
                            unmeasured=["yV"])
    assert part.data.unmeasured == ("yV",) and part.truth["unmeasured"] == ["yV"]
    assert np.array_equal(part.data.S, full.data.S)
    assert np.array_equal(part.data.V[:, 0], full.data.V[:, 0]) and np.isnan(part.data.V[:, 1]).all()
    assert full.truth["noise"] == {"outputs": 0.002, "inputs": 0.001} and "unmeasured" not in full.truth
    per = mechcal.simulate(trijoint, plate, noise=[2e-3, 2e-3], encoder_noise=1e-3, machine_seed=1, seed=2)
    assert np.array_equal(per.data.V, full.data.V)
    assert per.truth["noise"]["outputs"] == {"xV": 0.002, "yV": 0.002}
    with pytest.raises(UserError, match="unknown channel 'zV'"):
        mechcal.simulate(trijoint, plate, noise={"zV": 1.0})
    with pytest.raises(UserError, match="noise: must be >= 0"):
        mechcal.simulate(trijoint, plate, noise=[1.0, -1.0])
    with pytest.raises(UserError, match="unknown output 'x'"):
        mechcal.simulate(trijoint, plate, unmeasured=["x"])
    bad = plate.copy()
    bad[3, 1] = np.nan
    with pytest.raises(UserError, match=r"target 'yV' is not finite in rows 3 \(only none may be NaN\)"):
        mechcal.simulate(trijoint, bad)


def test_encoder_readings_of_a_machine_with_unmodelled_errors(mechcal_cache_dir):
    mech = mechcal.load_mechanism("trijoint_900h", encoder="O54")
    targets = mechcal.simulation.pin_plate(mech)
    sim = mechcal.simulate(mech, targets, machine_seed=1, seed=2, unmodelled=UnmodelledErrors.suggested())
    # Sent to the plate's xV, yV; the reading is what the true (bowed, wavy) machine reads there.
    np.testing.assert_allclose(sim.targets[:, :2], targets[:, :2], atol=1e-9)
    reached = mech.forward_unmodelled(sim.d_true, sim.S_true, sim.unmodelled)
    np.testing.assert_allclose(reached, sim.targets, atol=1e-9)
    plain = mechcal.simulate(mech, targets, machine_seed=1, seed=2)
    assert 0 < np.abs(sim.targets[:, 2] - plain.targets[:, 2]).max() < 1e-4
    lines, labels = mechcal.simulation.lines(mech, 1, 1, 5, (-500, 500), (-400, 400))
    assert lines.shape == (10, 3) and np.isnan(lines[:, 2]).all() and labels[0] == "h0"


# --------------------------------------------------------------------------- bad self-calibration input
def _hexapod_files(folder: Path, legs: int) -> Path:
    """``ext.csv`` (legs and the pose, 40 poses) and ``legs.csv`` (legs only) of a simulated hexapod."""
    design = design_with(folder, "hexapod.yaml", r"^legs: 6\b.*$", f"legs: {legs}")
    mech = mechcal.load_mechanism("hexapod", design)
    sim = mechcal.simulate(mech, mech.random_poses(40, np.random.default_rng(0)), noise=1e-3,
                           encoder_noise=1e-3, machine_seed=1, seed=2)
    text = mechcal.io.measurements.measurements_csv(mech, sim.data).decode()
    (folder / "ext.csv").write_text(text, encoding="utf-8")
    rows = [line.split(",") for line in text.splitlines()]
    keep = [j for j, name in enumerate(next(r for r in rows if r[0] == "pose"))
            if name not in mech.output_names]
    (folder / "legs.csv").write_text("\n".join(",".join(r[j] for j in keep) if r[0][:1] != "#"
                                               else ",".join(r) for r in rows) + "\n", encoding="utf-8")
    return design


def _partly_empty_x(folder: Path):
    lines = (folder / "ext.csv").read_text(encoding="utf-8").splitlines()
    col = next(x for x in lines if x.startswith("pose,")).split(",").index("x")
    cells = lines[-3].split(",")
    cells[col] = ""
    lines[-3] = ",".join(cells)
    (folder / "ext.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")


@pytest.mark.parametrize("legs, entry, edit, needle", [
    (6, "{file: legs.csv, unmeasured: outputs}", None,
     r"legs\.csv: 6 unmeasured output\(s\) and 6 constraint\(s\) per pose: these poses say nothing"),
    (7, "{file: ext.csv}", _partly_empty_x, r"ext\.csv: line \d+: empty cell in column 'x'"),
    (7, "{file: ext.csv, unmeasured: [x]}", None, r"ext\.csv: .*column 'x' is declared unmeasured but the "
                                                  r"file has it"),
    (7, "{file: legs.csv, unmeasured: [x, y]}", None, r"legs\.csv: missing column\(s\) 'z'"),
    (7, "{file: legs.csv, unmeasured: [x, y, z, phi_x, phi_y, phi_z, q]}", None,
     r"pipeline\.yaml: data\.calibration\.unmeasured: unknown output 'q'"),
])
def test_bad_self_calibration_input_is_one_line(cli, tmp_path, legs, entry, edit, needle):
    """No redundant sensor, a partly empty output column, channel sets that do not match the
    declaration: one line naming the file, exit 2, nothing written."""
    design = _hexapod_files(tmp_path, legs)
    if edit is not None:
        edit(tmp_path)
    sigma = ", ".join(f"s{i}: 0.001" for i in range(1, legs + 1))
    (tmp_path / "pipeline.yaml").write_text(
        f"mechanism: {{name: hexapod, design: {design.name}}}\ndata:\n  calibration: [{entry}]\n"
        f"weights: {{sigma: {{{sigma}, x: 0.001, y: 0.001, z: 0.001, phi_x: 5.0e-6, phi_y: 5.0e-6, "
        f"phi_z: 5.0e-6}}}}\noutput: {{directory: out}}\n", encoding="utf-8")
    before = sorted(p.name for p in tmp_path.iterdir())
    proc = cli("run", "pipeline.yaml", cwd=tmp_path)
    assert proc.returncode == 2 and len(proc.stderr.splitlines()) == 1, proc.stderr
    assert re.search(needle, proc.stderr) and "Traceback" not in proc.stderr, proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == before
