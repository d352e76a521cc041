"""A pose is identified by its file and its label: combined files may each number their poses from 0."""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pytest
import xarray as xr

import mechcal
from mechcal.core.data import combine
from mechcal.errors import UserError

PIPELINE = """\
mechanism: {name: planar_4rpr}
data:
  calibration:
    - {file: tracker.csv}
    - {file: legs.csv, unmeasured: outputs}
  validation: [check_a.csv, check_b.csv]
weights:
  sigma: {s1: 0.001, s2: 0.001, s3: 0.001, s4: 0.001, x: 0.002, y: 0.002, theta: 5.0e-6}
output: {directory: results}
"""


@pytest.mark.slow
def test_mixed_calibration_of_simulated_files_whose_labels_restart_at_0(cli, tmp_path):
    sim = ["simulate", "-m", "planar_4rpr", "--targets", "random", "--encoder-noise", "1um"]
    for name, extra in (("tracker", ["--count", "20", "--seed", "1"]),
                        ("legs", ["--count", "150", "--seed", "2", "--unmeasured", "outputs"]),
                        ("check_a", ["--count", "10", "--seed", "3"]),
                        ("check_b", ["--count", "10", "--seed", "4"])):
        proc = cli(*sim, *extra, "-o", f"{name}.csv", cwd=tmp_path)
        assert proc.returncode == 0, proc.stderr
    (tmp_path / "pipeline.yaml").write_text(PIPELINE)
    proc = cli("run", "pipeline.yaml", "--no-report", "-q", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    ds = xr.open_dataset(tmp_path / "results" / "results.nc")
    assert ds["pose"].values.tolist() == list(range(20)) + list(range(150))       # labels as in the files
    files = [str(f).rsplit("/", 1)[-1] for f in ds["source_file"].values]
    assert files == ["tracker.csv"] * 20 + ["legs.csv"] * 150
    vfiles = [str(f).rsplit("/", 1)[-1] for f in ds["validation_source_file"].values]
    assert vfiles == ["check_a.csv"] * 10 + ["check_b.csv"] * 10
    pairs = set(zip(files, ds["pose"].values.tolist()))
    assert len(pairs) == 170                                                     # (file, label) unique
    ds.close()


def test_reused_labels_change_nothing_but_the_labels(mechcal_cache_dir):
    """The same poses with labels 0.. in both sets, or with the second set's shifted: the same fit."""
    mech = mechcal.load_mechanism("planar_4rpr")
    rng = np.random.default_rng(0)
    ext = mechcal.simulate(mech, mech.random_poses(15, rng), noise=0.002, encoder_noise=0.001,
                           machine_seed=1, seed=1).data
    own = mechcal.simulate(mech, mech.random_poses(120, rng), encoder_noise=0.001, machine_seed=1, seed=2,
                           unmeasured="outputs").data
    assert ext.pose[0] == own.pose[0] == 0 and ext.source == own.source == "<simulated>"
    sigma = {"s1": 1e-3, "s2": 1e-3, "s3": 1e-3, "s4": 1e-3, "x": 2e-3, "y": 2e-3, "theta": 5e-6}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a = mechcal.calibrate(mech, [ext, own], sigma=sigma)
        b = mechcal.calibrate(mech, [ext, replace(own, pose=own.pose + 1000)], sigma=sigma)
    assert np.array_equal(a.d, b.d)
    files = a.dataset["source_file"].values.tolist()
    assert files == ["<simulated> [1]"] * 15 + ["<simulated> [2]"] * 120


def test_the_same_data_twice_is_still_an_error(mechcal_cache_dir):
    mech = mechcal.load_mechanism("planar_4rpr")
    data = mechcal.simulate(mech, mech.random_poses(10, np.random.default_rng(1)), machine_seed=1).data
    with pytest.raises(UserError, match="given twice"):
        combine([data, data])
    assert combine([data]).source_file.tolist() == ["<simulated>"] * 10
