"""One YAML front end, one source of settings, one name validator, one mechanism contract.

* A key given twice in a pipeline, a design file or a mechanism file: exit 2,
  one line naming the file, the key and both lines, in ``validate`` and ``run``.
* ``1e-3`` is a number in all three kinds of file.
* A reserved name is refused with the same words by every route (a mechanism
  file, a symbolic class, a hand-written class).
* The Python API's keyword errors are the pipeline's, word for word.
* A hand-written mechanism (one method, mappings of names to kinds) passes
  ``mechcal plugins --check``; a stage added by a plugin runs in a pipeline.
* The ``mechcal.solver`` logger and the per-iteration callback.
"""

from __future__ import annotations

import logging
import re
import textwrap
from pathlib import Path

import numpy as np
import pytest
import yaml
from _cli_util import assert_user_error, copy_example, replace_text, snapshot

import mechcal
from mechcal.core.mechanism import Mechanism
from mechcal.errors import UserError
from mechcal.mechanisms.symbolic import SymbolicMechanism
from mechcal.plugins import check_mechanism_names

SLIDER_FILE = """\
name: slider
units: {length: mm, angle: rad}
parameters:
  x0: {value: 10.0, kind: length}
  phi: {value: 0.1, kind: angle}
inputs: {s: length}
outputs: {x: length, y: length}
constraints:
  x: x - (x0 + s*cos(phi))
  y: y - s*sin(phi)
"""


def _design_file(d):
    """A design file for the Trijoint beside the pipeline, named by it."""
    from importlib import resources

    text = (resources.files("mechcal.mechanisms") / "designs" / "trijoint_900h.yaml").read_text()
    (d / "design.yaml").write_text(text)
    replace_text(d / "pipeline.yaml", "  name: trijoint_900h ",
                 "  name: trijoint_900h\n  design: design.yaml ")


def _mechanism_file(d):
    (d / "mech.yaml").write_text(SLIDER_FILE)
    replace_text(d / "pipeline.yaml", "  name: trijoint_900h ", "  symbolic: mech.yaml ")


# --------------------------------------------------------------------------- duplicate keys
DUPLICATES = {
    "pipeline": (lambda d: (d / "pipeline.yaml").write_text(
        (d / "pipeline.yaml").read_text() + "\nsolver:\n  max_iterations: 3\n"),
        ["pipeline.yaml", "solver", "duplicate key 'solver'", re.compile(r"line \d+; first at line \d+")]),
    "design": (lambda d: (_design_file(d), (d / "design.yaml").write_text(
        (d / "design.yaml").read_text().replace("  l4: 700.0", "  l4: 700.0\n  l3: 1201.0"))),
        ["design.yaml", "nominal.l3", "duplicate key 'l3'", re.compile(r"line \d+; first at line \d+")]),
    "mechanism": (lambda d: (_mechanism_file(d), (d / "mech.yaml").write_text(
        SLIDER_FILE.replace("inputs: {s: length}", "inputs: {s: length}\ninputs: {s: angle}"))),
        ["mech.yaml", "inputs", "duplicate key 'inputs'", "line 7; first at line 6"]),
}


@pytest.mark.parametrize("command", ["validate", "run"])
@pytest.mark.parametrize("kind", sorted(DUPLICATES))
def test_duplicate_keys_are_errors(kind, command, cli, tmp_path):
    d = copy_example(tmp_path / "work")
    edit, needles = DUPLICATES[kind]
    edit(d)
    before = snapshot(d)
    args = ("validate", "pipeline.yaml")
    if command == "run":
        args = ("run", "pipeline.yaml", "--output", d / "out")
    proc = cli(*args, cwd=d)
    assert_user_error(proc, d, before, needles, outdir=d / "out" if command == "run" else None)


# --------------------------------------------------------------------------- 1e-3 is a number
def test_exponent_without_dot_is_a_number_in_every_file(tmp_path):
    from mechcal.io import yamlfile
    from mechcal.mechanisms.yaml_mechanism import read_mechanism_file

    assert yamlfile.load_text("a: 1e-3\nb: -2E+5\nc: .5e1\nd: 1e3x\n", "<t>").data == \
        {"a": 1e-3, "b": -2e5, "c": 5.0, "d": "1e3x"}
    # a design file
    design = {"nominal": {"x0": 1e-3, "phi": 0.1}}
    path = tmp_path / "design.yaml"
    path.write_text("nominal:\n  x0: 1e-3\n  phi: 1e-1\n")
    mech = mechcal.load_mechanism(symbolic=_write(tmp_path, SLIDER_FILE), design=path)
    assert mech.nominal.tolist() == [1e-3, 0.1]
    mech = mechcal.load_mechanism(symbolic=_write(tmp_path, SLIDER_FILE), design=design)
    assert mech.nominal.tolist() == [1e-3, 0.1]
    # a mechanism file
    spec = read_mechanism_file(_write(tmp_path, SLIDER_FILE.replace("10.0", "1e-3")))
    assert spec.parameters["x0"] == (1e-3, "length")
    # a pipeline
    from mechcal.pipeline.run import prepare

    d = copy_example(tmp_path / "work")
    replace_text(d / "pipeline.yaml", "ftol: 1.0e-10", "ftol: 1e-3")
    assert prepare(d / "pipeline.yaml").pipeline.solver.ftol == 1e-3


def _write(tmp_path, text, name="mech.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return path


# --------------------------------------------------------------------------- reserved names
class _Symbolic(SymbolicMechanism):
    name = "reserved_symbolic"
    parameters = {"J": "length", "b": "length"}
    inputs = {"s": "length"}
    outputs = {"x": "length"}


class _Hand(Mechanism):
    name = "reserved_hand"
    parameters = {"J": "length", "b": "length"}
    inputs = {"s": "length"}
    outputs = {"x": "length"}

    def evaluate(self, d, S, V):  # pragma: no cover - never built
        raise AssertionError


def test_reserved_name_refused_alike_by_every_route(tmp_path):
    from mechcal.mechanisms.yaml_mechanism import read_mechanism_file

    text = SLIDER_FILE.replace("  x0: {value", "  J: {value").replace("(x0 +", "(J +")
    with pytest.raises(UserError) as info:
        read_mechanism_file(_write(tmp_path, text))
    yaml_msg = info.value.bare_message
    assert info.value.key == "parameters.J" and info.value.line == 4
    messages = [yaml_msg]
    for cls in (_Symbolic, _Hand):
        with pytest.raises(TypeError) as err:
            check_mechanism_names(cls)
        messages.append(str(err.value))
    # The words of the code generator's reservation, the same for all three routes.
    assert all(m.startswith("parameter name 'J' is reserved by the symbolic helper's generated code")
               for m in messages), messages
    assert messages[1] == messages[2]


@pytest.mark.parametrize("name", ["_n", "_i", "_k"])
def test_the_generated_loops_counters_are_reserved(name):
    """The compiled loops' own counters cannot be overwritten by a mechanism's name."""
    from mechcal.core.names import name_problem

    assert "reserved by the symbolic helper's generated code" in name_problem(name, "parameter")
    assert "reserved" in name_problem(name, "output", expressions=True)


@pytest.mark.parametrize("name, read_as", [("ｌ3", "l3"), ("ｅ", "e"), ("ﬁx", "fix")])
def test_a_name_python_reads_as_another_is_refused(name, read_as):
    """Python reads identifiers in Unicode's normal form: ``ｌ3`` would be the parameter ``l3``, ``ｅ`` in a
    mechanism file Euler's number.  Every declared name is refused unless written in that form."""
    from mechcal.core.names import name_problem

    for group in ("parameter", "input", "intermediate", "constraint"):
        assert name_problem(name, group) == (f"{group} name {name!r} is not in Unicode's normal form: "
                                             f"Python reads it as {read_as!r} (write that, or another name)")
    assert name_problem("gelenk_ä", "parameter") is None and name_problem("जोड", "input") is None


# --------------------------------------------------------------------------- API == pipeline
API_VS_PIPELINE = [
    ({"max_iterations": 0}, "max_iterations: 20", "max_iterations: 0"),
    ({"max_iterations": "ten"}, "max_iterations: 20", "max_iterations: ten"),
    ({"ftol": 2.0}, "ftol: 1.0e-10", "ftol: 2.0"),
    ({"scaling": "rows"}, "scaling: columns", "scaling: rows"),
    ({"sigma": {"xV": -0.002, "yV": 0.002}}, "sigma: {xV: 0.002, yV: 0.002}",
     "sigma: {xV: -0.002, yV: 0.002}"),
]


@pytest.mark.parametrize("kwargs, old, new", API_VS_PIPELINE)
def test_api_keyword_errors_equal_the_pipeline_errors(kwargs, old, new, trijoint, tmp_path):
    from mechcal.pipeline.run import prepare

    d = copy_example(tmp_path / "work")
    data = mechcal.read_measurements(d / "calibration.csv", trijoint)
    with pytest.raises(UserError) as api:
        mechcal.calibrate(trijoint, data, **kwargs)
    replace_text(d / "pipeline.yaml", old, new)
    with pytest.raises(UserError) as pipe:
        prepare(d / "pipeline.yaml")
    assert api.value.bare_message == pipe.value.bare_message, (str(api.value), str(pipe.value))
    assert pipe.value.key.endswith(api.value.key) and pipe.value.line is not None


def test_optimizer_options_reach_the_optimizer(trijoint, tmp_path):
    from mechcal.simulation import pin_plate

    sim = mechcal.simulate(trijoint, pin_plate(trijoint), noise=0.002, machine_seed=3, seed=1)
    gn = mechcal.calibrate(trijoint, sim.data)
    small = dict(iterations=2, population=10, evaluations=60, seed=0, optimizer="nsga2")
    plain = mechcal.modified_calibration(trijoint, sim.data, gn, **small)
    tuned = mechcal.modified_calibration(trijoint, sim.data, gn, optimizer_options={"crossover_eta": 2.0},
                                         **small)
    assert not np.array_equal(plain.subspace.X, tuned.subspace.X)
    with pytest.raises(UserError, match=r"subspace.optimizer: optimizer 'nsga2': unknown option 'eta'"):
        mechcal.modified_calibration(trijoint, sim.data, gn, optimizer_options={"eta": 2.0}, **small)


# --------------------------------------------------------------------------- logging, callback
def test_logger_and_callback(trijoint, plate, caplog):
    sim = mechcal.simulate(trijoint, plate, noise=0.002, machine_seed=2, seed=1)
    seen = []
    with caplog.at_level(logging.DEBUG, logger="mechcal"):
        r = mechcal.calibrate(trijoint, sim.data, callback=seen.append)
    assert [i.iteration for i in seen] == list(range(len(r.history)))
    assert seen[-1].d.tolist() == r.d.tolist() and seen[0].step_norm == 0.0
    assert seen[-1].cost == r.history[-1].lin.rss and seen[-1].rank == 10
    lines = [rec.getMessage() for rec in caplog.records if rec.name == "mechcal.solver"]
    assert len(lines) == len(seen) and re.match(r"iteration 0: cost \S+, step 0, rank 10, condition \S+",
                                                lines[0]), lines


# --------------------------------------------------------------------------- plugins for real
HAND = '''
import numpy as np
from mechcal.plugin import Mechanism, hookimpl, load_design


class Pendulum(Mechanism):
    """A point at radius r on an arm turned by the measured angle s + t0, about (x0, y0)."""

    name = "pendulum"
    description = "a point on a turning arm, written by hand"
    parameters = {"x0": "length", "y0": "length", "r": "length", "t0": "angle"}
    inputs = {"s": "angle"}
    outputs = {"x": "length", "y": "length"}
    explicit = True

    @classmethod
    def default_design(cls):
        return load_design({"nominal": {"x0": 1.0, "y0": -2.0, "r": 50.0, "t0": 0.2}}, cls)

    def forward_kinematics(self, d, S):
        x0, y0, r, t0 = d
        return np.column_stack([x0 + r * np.cos(S[:, 0] + t0), y0 + r * np.sin(S[:, 0] + t0)])

    def evaluate(self, d, S, V):
        x0, y0, r, t0 = (np.asarray(d, float)[..., k, None] for k in range(4))
        a = S[:, 0] + t0
        c, s = np.cos(a), np.sin(a)
        f = np.stack([V[:, 0] - x0 - r * c, V[:, 1] - y0 - r * s], axis=-1)
        Jd = np.zeros(f.shape + (4,))
        Jd[..., 0, 0] = Jd[..., 1, 1] = -1.0
        Jd[..., 0, 2], Jd[..., 1, 2] = -c, -s
        Jd[..., 0, 3], Jd[..., 1, 3] = r * s, -r * c
        Js = Jd[..., 3:4].copy()
        Jv = np.broadcast_to(np.eye(2), f.shape + (2,)).copy()
        return f, Jd, Js, Jv


@hookimpl
def mechcal_register(registry):
    registry.add_mechanism(Pendulum)
'''

ECHO_STAGE = '''
from mechcal.plugin import DatasetPart, Model, Stage, hookimpl


class EchoSettings(Model):
    message: str = "hello"


class Echo(Stage):
    """A stage that records a message and the calibrated RMS (one module and its registration)."""

    name = "echo"
    description = "records a message in the results"
    settings_model = EchoSettings
    order = 50

    def check(self, run):
        if not self.settings.message:
            from mechcal.plugin import UserError
            raise run.locate(UserError("must not be empty", key="message"), "echo")

    def run(self, run):
        from dataclasses import replace
        outcome = {"message": self.settings.message, "rms": float(run.result.residual_rms[-1])}
        return replace(run.result, stages={**run.result.stages, "echo": outcome})

    @classmethod
    def dataset_part(cls, outcome, result):
        return DatasetPart(data_vars={"echo_rms": ((), outcome["rms"], {"units": result.length_unit})},
                           attrs={"echo_message": outcome["message"]})

    @classmethod
    def report_section(cls, outcome, result):
        return ["", f"Echo: {outcome['message']} (rms {outcome['rms']:.3g})"]


@hookimpl
def mechcal_register(registry):
    registry.add_stage(Echo)
'''


LONELY_STAGE = (ECHO_STAGE.replace('name = "echo"', 'name = "lonely"')
                .replace("class Echo(Stage):", "class Lonely(Stage):")
                .replace("registry.add_stage(Echo)", "registry.add_stage(Lonely)")
                .replace("    order = 50\n",
                         "    order = 50\n    conflicts = ('subspace',)\n    losses = ('linear', 'huber')\n")
                .replace('"echo"', '"lonely"').replace("echo_", "lonely_"))


@pytest.fixture
def plugin_dist(tmp_path, cli_env):
    """A distribution ``hand-plugins 1.0``: the modules ``hand_mech``, ``hand_stage``, ``hand_lonely``."""
    site = tmp_path / "site"
    info = site / "hand_plugins-1.0.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: hand-plugins\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text("[mechcal]\npendulum = hand_mech\necho = hand_stage\n"
                                           "lonely = hand_lonely\n")
    (site / "hand_mech.py").write_text(HAND)
    (site / "hand_stage.py").write_text(ECHO_STAGE)
    (site / "hand_lonely.py").write_text(LONELY_STAGE)
    return {**cli_env, "PYTHONPATH": str(site)}


@pytest.fixture
def _run(cli):
    """``_run(env, *args, cwd=DIR)``: the command line with the environment ``env``."""
    return lambda env, *args, cwd: cli(*args, cwd=cwd, env=env)


def test_hand_written_mechanism_passes_the_check(plugin_dist, _run, tmp_path):
    proc = _run(plugin_dist, "plugins", "--check", "pendulum", cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "(distribution hand-plugins 1.0), class hand_mech.Pendulum" in proc.stdout
    for label in ("shapes", "forward kinematics", "df/dd", "df/dv", "df/ds", "consistency"):
        assert re.search(rf"^  {re.escape(label)}\s+OK\s", proc.stdout, re.M), (label, proc.stdout)
    assert proc.stdout.rstrip().endswith("pendulum: OK")
    assert re.search(r"^echo\s+stage\s+hand-plugins\s+1\.0\s", proc.stdout, re.M), proc.stdout


@pytest.mark.slow
def test_a_plugin_stage_runs_in_a_pipeline(plugin_dist, _run, tmp_path):
    d = copy_example(tmp_path / "work")
    with open(d / "pipeline.yaml", "a") as fh:
        fh.write("\necho: {message: from a plugin}\n")
    proc = _run(plugin_dist, "run", "pipeline.yaml", "--output", "out", cwd=d)
    assert proc.returncode == 0, proc.stderr
    assert "Echo: from a plugin (rms" in proc.stdout
    import xarray as xr

    with xr.open_dataset(d / "out" / "results.nc") as ds:
        assert ds.attrs["echo_message"] == "from a plugin" and float(ds["echo_rms"]) > 0
    # its settings are checked like every other block, also its own check()
    replace_text(d / "pipeline.yaml", "echo: {message: from a plugin}", "echo: {mesage: x}")
    proc = _run(plugin_dist, "validate", "pipeline.yaml", cwd=d)
    assert proc.returncode == 2
    assert "echo.mesage: unknown key 'mesage' (did you mean 'message'?)" in proc.stderr
    replace_text(d / "pipeline.yaml", "echo: {mesage: x}", "echo: {message: ''}")
    proc = _run(plugin_dist, "validate", "pipeline.yaml", cwd=d)
    assert proc.returncode == 2 and "echo.message: must not be empty" in proc.stderr, proc.stderr


def test_a_plugin_stage_declares_its_conflicts_and_losses(plugin_dist, _run, tmp_path):
    """A stage's declarations are checked once, before anything runs, for validate and run alike."""
    d = copy_example(tmp_path / "work")
    with open(d / "pipeline.yaml", "a") as fh:
        fh.write("\nlonely: {message: alone}\nsubspace: {}\n")
    for command in ("validate", "run"):
        proc = _run(plugin_dist, command, "pipeline.yaml", cwd=d)
        assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
        assert "pipeline.yaml: lonely: the lonely stage cannot run with the subspace stage" in proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1
        assert not (d / "results").exists()
    replace_text(d / "pipeline.yaml", "subspace: {}", "")
    replace_text(d / "pipeline.yaml", "solver:\n", "solver:\n  loss: cauchy\n")
    proc = _run(plugin_dist, "validate", "pipeline.yaml", cwd=d)
    assert proc.returncode == 2
    assert "lonely: the lonely stage supports the losses linear, huber, not solver.loss 'cauchy'" \
        in proc.stderr


def test_subspace_refuses_a_robust_loss(tmp_path, cli):
    """solver: {loss: tukey} with a subspace block: one line before anything runs (its steps are least
    squares), for validate and run alike."""
    d = copy_example(tmp_path / "work")
    replace_text(d / "pipeline.yaml", "solver:\n", "solver:\n  loss: tukey\n")
    with open(d / "pipeline.yaml", "a") as fh:
        fh.write("\nsubspace: {}\n")
    for command in ("validate", "run"):
        proc = cli(command, "pipeline.yaml", cwd=d)
        assert proc.returncode == 2 and not (d / "results").exists()
        assert "subspace: the subspace stage supports the losses linear, not solver.loss 'tukey'" \
            in proc.stderr


@pytest.mark.parametrize("pipeline, stage", [("pipeline_subspace.yaml", "subspace"),
                                             ("pipeline_compensation.yaml", "compensation")])
def test_stages_whose_own_fits_leave_priors_out_refuse_them(tmp_path, cli, pipeline, stage):
    """parameters.prior with a stage that refits without it: one line naming the stage, before anything
    runs (its fits would answer another question than the calibration's)."""
    import shutil

    from _cli_util import EXAMPLE

    d = Path(shutil.copytree(EXAMPLE, tmp_path / "work", ignore=shutil.ignore_patterns("results*")))
    with open(d / pipeline, "a") as fh:
        fh.write("\nparameters: {prior: {sigma: {l3: 0.05}}}\n")
    proc = cli("validate", pipeline, cwd=d)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert f"the {stage} stage needs a calibration without priors" in proc.stderr, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_population_evaluation_equals_single_designs(trijoint, plate):
    S = trijoint.inverse(trijoint.nominal, plate)
    D = trijoint.nominal + np.random.default_rng(0).normal(0, 0.01, (3, 10))
    f, J, outside = trijoint.evaluate_f_dd(D, S, plate)
    for k in range(3):
        fk, Jk, _ = trijoint.evaluate_f_dd(D[k], S, plate)
        np.testing.assert_array_equal(f[k], fk)
        np.testing.assert_array_equal(J[k], Jk)
    assert textwrap.dedent("ok") == "ok" and yaml.safe_load("a: 1") == {"a": 1}
