"""Results directories shared by test_results_load.py, test_command.py and test_export.py.

Not a test module: the session fixtures here are imported by tests/conftest.py
(so that each is made once per test run).
"""

from __future__ import annotations

import os
import shutil

import numpy as np
import pytest
from _cli_util import EXAMPLE

#: A small mechanism file: an x-y table with scale errors and out-of-squareness (closed-form model).
XY_TABLE = """\
name: xy_table
units: {length: mm, angle: rad}
parameters:
  x0: {value: 10.0, kind: length}
  y0: {value: -5.0, kind: length}
  kx: {value: 1.0, kind: length}
  ky: {value: 1.0, kind: length}
  gamma: {value: 0.0, kind: angle}
inputs: {s1: length, s2: length}
outputs: {x: length, y: length}
constraints:
  x: x - (x0 + kx*s1 + s2*sin(gamma))
  y: y - (y0 + ky*s2*cos(gamma))
initial_inputs: {s1: 0.0, s2: 0.0}
"""

PIPELINE = """\
mechanism: {mech}
data: {{calibration: calibration.csv}}
parameters: {{free: {free}}}
solver: {{max_iterations: 30}}
output: {{directory: results}}
"""


def built_once(tmp_path_factory, name, build):
    """A folder ``build(folder)`` fills once per test run: under pytest-xdist once for every worker
    (the first takes a lock and builds, the others wait and read what it built; the folders are
    only read).  Returns the folder."""
    try:
        import fcntl
    except ImportError:             # (no advisory locks: each worker builds its own)
        fcntl = None
    if not os.environ.get("PYTEST_XDIST_WORKER") or fcntl is None:
        folder = tmp_path_factory.mktemp(name)
        build(folder)
        return folder
    root = tmp_path_factory.getbasetemp().parent
    folder = root / name
    with open(root / f"{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (root / f"{name}.built").exists():
            shutil.rmtree(folder, ignore_errors=True)       # (a worker that failed half-way)
            folder.mkdir()
            build(folder)
            (root / f"{name}.built").touch()
    return folder


@pytest.fixture(scope="session")
def example_results(tmp_path_factory, cli):
    """``mechcal run examples/trijoint_900h/pipeline.yaml -o DIR``, once per test run: DIR."""
    def build(folder):
        proc = cli("run", EXAMPLE / "pipeline.yaml", "-o", folder / "results", "-q", cwd=folder, timeout=600)
        assert proc.returncode == 0, proc.stderr

    return built_once(tmp_path_factory, "example", build) / "results"


def copy_results(src, dst):
    """A copy of a results directory (to tamper with)."""
    shutil.copytree(src, dst)
    return dst


def _pipeline_results(folder, mech, data, spec, free="all"):
    import mechcal
    from mechcal.io.measurements import write_measurements_csv

    write_measurements_csv(folder / "calibration.csv", mech, data)
    (folder / "pipeline.yaml").write_text(PIPELINE.format(mech=spec, free=free))
    result = mechcal.run_pipeline(folder / "pipeline.yaml")
    return folder / "results", result


@pytest.fixture(scope="session")
def xy_table_results(tmp_path_factory):
    """A pipeline on a mechanism written in YAML (``mechanism: {symbolic: FILE}``): (dir, folder, result)."""
    import mechcal
    from mechcal.core.data import from_arrays

    folder = tmp_path_factory.mktemp("xy_table")
    (folder / "xy_table.yaml").write_text(XY_TABLE)
    nominal = mechcal.load_mechanism(symbolic=folder / "xy_table.yaml")
    rng = np.random.default_rng(5)
    S = np.column_stack([np.repeat(np.linspace(0, 400, 6), 5), np.tile(np.linspace(0, 300, 5), 6)])
    truth = nominal.nominal + np.array([0.3, -0.2, 2e-4, -3e-4, 1e-4])
    V = nominal.forward(truth, S) + rng.normal(0.0, 1e-3, (len(S), 2))
    res, result = _pipeline_results(folder, nominal, from_arrays(nominal, S, V), "{symbolic: xy_table.yaml}")
    return res, folder, result


@pytest.fixture(scope="session")
def serial_results(tmp_path_factory):
    """A UR10-like arm measured in position (6 joints, 3 outputs), calibrated: (dir, truth inputs)."""
    import mechcal

    Q = np.random.default_rng(3).uniform(-1.2, 1.2, (60, 6))

    def build(folder):
        mech = mechcal.load_mechanism("serial_mdh")
        sim = mechcal.simulate(mech, None, inputs=Q, noise=0.005, machine_seed=4, seed=5)
        _pipeline_results(folder, mech, sim.data, "{name: serial_mdh}", free="identifiable")

    return built_once(tmp_path_factory, "serial", build) / "results", Q


@pytest.fixture(scope="session")
def compensated_results(tmp_path_factory):
    """The unmodelled example calibrated and compensated by an output-space residual map: its folder."""
    import mechcal
    from mechcal.io.results import write_results

    def build(folder):
        mech = mechcal.load_mechanism("trijoint_900h")
        data = mechcal.read_measurements(str(EXAMPLE / "unmodelled_calibration.csv"), mech)
        sigma = {"xV": 0.002, "yV": 0.002}
        with pytest.warns(mechcal.FitWarning):
            result = mechcal.calibrate(mech, data, sigma=sigma)
        result = mechcal.compensate(mech, data, result, method="residual_map", folds=2,
                                    residual_map={"smoothing": 1e-3}, sigma=sigma)
        write_results(result, folder / "results")

    return built_once(tmp_path_factory, "compensated", build) / "results"


def stored_map(loaded, T):
    """The residual map ``e(T)`` of loaded results, rebuilt independently from its stored centres and
    values (scipy's RBFInterpolator, as the map is defined)."""
    from scipy.interpolate import RBFInterpolator

    ds = loaded.dataset
    rbf = RBFInterpolator(ds["map_centres"].values, ds["map_values"].values, kernel="thin_plate_spline",
                          degree=1, smoothing=float(ds.attrs["map_smoothing_selected"]))
    return rbf((T - ds["map_offset"].values) / ds["map_scale"].values)
