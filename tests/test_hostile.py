"""A sweep of hostile inputs through the real command line.

Every case builds a fresh folder (the example's data, examples/trijoint_900h,
with a pipeline written here), breaks one thing and runs
``python -m mechcal.cli ...`` in a process of its own (a fork of a server that
has imported mechcal's dependencies, tests/_forkcli.py; a fresh interpreter
where the case's environment changes what one reads at start-up).  The promise
checked for every user mistake:

* exit status 2;
* exactly one line on stderr, starting ``mechcal: error: ``, naming the file
  and the key or the row/line (or the command-line flag) and what is wrong;
* nothing on stdout, no ``Traceback`` anywhere;
* nothing written: the case's folder (file contents included) is unchanged,
  no ``--output`` folder appears, an existing results directory stays
  byte-identical;
* no hang (every command has a timeout; some cases must answer quickly).  Both
  are seconds of the command's own time: wall-clock time less the time it
  waited for a CPU, so that a busy machine does not make a case fail.

Ctrl-C (``MECHCAL_TEST_INTERRUPT_AT``) must give ``mechcal: interrupted``,
exit 130, nothing written.  A few cases are good inputs that must be accepted
(exit 0; warnings allowed).  A broken plugin may instead be a warning (exit 0,
the command done); a tampered code cache must not change the results (at most
a warning).

Outputs must never be inputs (10), a scheduler address must answer or fail within the
documented wait (11), tampered results and study records must not be used (12), what
user input makes mechcal read or compute is bounded (13), and a study's every axis value
is checked before anything runs (14).

The cases are grouped by category in :data:`CATEGORY`; ``pytest -s -k count``
prints how many there are per category.  The subprocesses of all selected
cases are run up front, in parallel (a module fixture), and each case then
checks its own outcome; ``MECHCAL_HOSTILE_DUMP=FILE`` writes every case's
time, exit status and stderr to FILE.  The quick subset (``-m "not slow"``)
runs the first case of every category.  This module does not duplicate
tests/test_bad_input.py: where a mistake is tested there, it is tested here by
another route (another command, file or column).
"""

from __future__ import annotations

import concurrent.futures
import hashlib
import json
import os
import random
import re
import shutil
import stat
import subprocess
import threading
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import pytest
from _cli_util import EXAMPLE, PREFIX, csv_layout, keep_rows, set_cell

WARNING = "mechcal: warning: "
INTERRUPTED = "mechcal: interrupted"
DATA_FILES = ("calibration.csv", "validation.csv")
SUBSPACE_FILES = ("unmodelled_calibration.csv", "unmodelled_lines.csv", "unmodelled_validation.csv")

# --------------------------------------------------------------------------- the inputs
# Written here, not copied from the examples, so that edits elsewhere do not move the cases.
PIPELINE = """\
mechanism:
  name: trijoint_900h
data:
  calibration: calibration.csv
  validation: validation.csv
parameters:
  free: all
weights:
  sigma: {xV: 0.002, yV: 0.002}
solver:
  max_iterations: 20
  ftol: 1.0e-10
  xtol: 1.0e-10
  scaling: columns
output:
  directory: results
report:
  correlation_threshold: 0.9
"""

SUBSPACE_PIPELINE = """\
mechanism:
  name: trijoint_900h
data:
  calibration: unmodelled_calibration.csv
  selection: unmodelled_lines.csv
  validation: unmodelled_validation.csv
weights:
  sigma: {xV: 0.002, yV: 0.002}
subspace:
  iterations: 3
  free_directions: 2
  freed: all
  bound_factor: 3.0
  objectives:
    - {name: mean_abs, weight: 1.0}
    - {name: max_abs, weight: 1.0}
  optimizer: {name: weighted_sum_ga, population: 40, evaluations: 2000, seed: 1}
  select: selection:straightness
output:
  directory: results_subspace
"""

DESIGN = """\
units: {length: mm, angle: rad}
parameters: [x1P2, y1P2, x1P5, y1P5, beta2, beta5, l3, l4, x4V, y4V]
nominal:
  x1P2: -2100.0
  y1P2: 1100.0
  x1P5: -1900.0
  y1P5: 50.0
  beta2: -0.15
  beta5: 0.0
  l3: 1200.0
  l4: 700.0
  x4V: -500.0
  y4V: 50.0
inputs: [s12, s15]
outputs: [xV, yV]
assembly_mode: +1
pin_plate:
  nx: 11
  ny: 9
  x: [-550.0, 550.0]
  y: [-450.0, 450.0]
manufacturing_errors:
  length_mm: [0.2, 1.0]
  angle_rad: [0.0002, 0.0005]
"""

MECHANISM = """\
name: trijoint_yaml
description: Trijoint 900H written in YAML
units: {length: mm, angle: rad}
parameters:
  x1P2:  {value: -2100.0, kind: length}
  y1P2:  {value: 1100.0,  kind: length}
  x1P5:  {value: -1900.0, kind: length}
  y1P5:  {value: 50.0,    kind: length}
  beta2: {value: -0.15,   kind: angle}
  beta5: {value: 0.0,     kind: angle}
  l3:    {value: 1200.0,  kind: length}
  l4:    {value: 700.0,   kind: length}
  x4V:   {value: -500.0,  kind: length}
  y4V:   {value: 50.0,    kind: length}
inputs: {s12: length, s15: length}
outputs: {xV: length, yV: length}
intermediates:
  O23x: x1P2 + s12*cos(beta2)
  O23y: y1P2 + s12*sin(beta2)
  O54x: x1P5 + s15*cos(beta5)
  O54y: y1P5 + s15*sin(beta5)
  Dx: O23x - O54x
  Dy: O23y - O54y
  r: sqrt(Dx**2 + Dy**2)
  cos_gamma: (l4**2 + r**2 - l3**2)/(2*l4*r)
  gamma: acos(cos_gamma)
  delta: atan2(cos(beta5)*Dy - sin(beta5)*Dx, cos(beta5)*Dx + sin(beta5)*Dy)
  theta: beta5 + delta - gamma
  a: l4 - x4V
  xV_model: O54x + a*cos(theta) + y4V*sin(theta)
  yV_model: O54y + a*sin(theta) - y4V*cos(theta)
constraints:
  xV: xV - xV_model
  yV: yV - yV_model
forward:
  xV: xV_model
  yV: yV_model
domain:
  - {expr: cos_gamma, low: -1, high: 1}
  - {expr: r, low: 1.0e-9}
initial_inputs: {s12: 900.0, s15: 750.0}
pin_plate: {nx: 11, ny: 9, x: [-550.0, 550.0], y: [-450.0, 450.0]}
manufacturing_errors:
  length_mm: [0.2, 1.0]
  angle_rad: [0.0002, 0.0005]
"""

# A plugin mechanism in plain numpy (as in tests/test_plugins.py), with a place for mischief.
SLIDER = '''
import sys
import numpy as np
import mechcal
from mechcal.plugin import Mechanism, load_design


class Slider(Mechanism):
    name = "slider"
    description = "a carriage on a tilted guide (hostile test plugin)"
    parameters = {"x0": "length", "y0": "length", "phi": "angle"}
    inputs = {"s": "length"}
    outputs = {"x": "length", "y": "length"}
    explicit = True

    @classmethod
    def default_design(cls):
        DESIGN_HOOK
        return load_design({"nominal": {"x0": 1.0, "y0": 2.0, "phi": 0.3}}, cls)

    def forward_kinematics(self, d, S):
        x0, y0, phi = d
        return np.column_stack([x0 + S[:, 0] * np.cos(phi), y0 + S[:, 0] * np.sin(phi)])

    def evaluate(self, d, S, V):
        EVALUATE_HOOK
        x0, y0, phi = (np.asarray(d, float)[..., k, None] for k in range(3))
        s = S[:, 0]
        c, sn = np.cos(phi) + 0 * s, np.sin(phi) + 0 * s
        f = np.stack([V[:, 0] - (x0 + s * c), V[:, 1] - (y0 + s * sn)], axis=-1)
        Jd = np.zeros(f.shape + (3,))
        Jd[..., 0, 0] = Jd[..., 1, 1] = -1.0
        Jd[..., 0, 2], Jd[..., 1, 2] = s * sn, -s * c
        Js = np.stack([-c, -sn], axis=-1)[..., None]
        Jv = np.broadcast_to(np.eye(2), f.shape + (2,)).copy()
        return f, Jd, Js, Jv


@mechcal.hookimpl
def mechcal_register(registry):
    REGISTER_HOOK
    registry.add_mechanism(Slider)

IMPORT_HOOK
'''


def plugin_source(import_hook="", register_hook="", design_hook="", evaluate_hook=""):
    text = SLIDER
    for name, code in (("IMPORT_HOOK", import_hook), ("REGISTER_HOOK", register_hook),
                       ("DESIGN_HOOK", design_hook), ("EVALUATE_HOOK", evaluate_hook)):
        text = text.replace(name, code or "pass")
    return text


# --------------------------------------------------------------------------- cases
@dataclass
class Spec:
    """What to run for a case and what its outcome must be.

    ``expect``: ``error`` (the one-line user error), ``ok`` (a good input),
    ``interrupt`` (Ctrl-C), ``interrupt_whole`` (Ctrl-C while files are renamed: exit 130, what
    was written is whole, ``check`` says what that means), ``error_or_warning`` (exit 2 as ``error``, or
    exit 0 with at least one warning line), ``plugin`` (a broken plugin:
    exit 2 as ``error``, or exit 0 with a warning line naming the plugin).
    """

    args: list
    needles: list = field(default_factory=list)
    expect: str = "error"
    env: dict = field(default_factory=dict)
    cwd: Path | None = None
    timeout: float = 60.0                 # a hang: no answer within this much of its own time
    max_seconds: float | None = None      # "refused quickly": at most this much of its own time
    outdir: Path | None = None            # must not appear (error cases)
    check: Callable | None = None         # check(outcome): further assertions
    skip: str | None = None


@dataclass
class Case:
    name: str
    category: str
    setup: Callable          # setup(d: Path, ctx: Context) -> Spec
    heavy: bool = False      # runs a calibration: started first

    @property
    def key(self) -> str:
        return f"{self.category}-{self.name}"


CATEGORY: dict[str, list[Case]] = {c: [] for c in (
    "1-yaml", "2-settings", "3-data", "4-mechanism-file", "5-design-file", "6-command-line",
    "7-interrupt", "8-code-cache", "9-plugins", "10-command-outputs", "11-scheduler", "12-tampered-results",
    "13-resource-bounds", "14-studies")}


def add(category, name, setup, heavy=False):
    assert name not in {c.name for c in CATEGORY[category]}, name
    assert "count" not in name
    CATEGORY[category].append(Case(name, category, setup, heavy))


def case(category, name=None, heavy=False):
    def deco(fn):
        add(category, name or fn.__name__, fn, heavy)
        return fn
    return deco


# --------------------------------------------------------------------------- helpers for the set-ups
def write(path: Path, text) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text, encoding="utf-8", newline="")
    return path


def replaced(text: str, old: str, new: str, count: int = 1) -> str:
    assert text.count(old) == count, f"{old!r} occurs {text.count(old)} times"
    return text.replace(old, new)


def work(d: Path, *edits, text=PIPELINE, name="pipeline.yaml", files=DATA_FILES) -> Path:
    """The example's data in ``d`` and a pipeline with ``edits`` (pairs old, new) applied."""
    d.mkdir(parents=True, exist_ok=True)
    for f in files:
        shutil.copyfile(EXAMPLE / f, d / f)
    for old, new in edits:
        text = replaced(text, old, new)
    return write(d / name, text)


def subspace(d: Path, *edits) -> Path:
    return work(d, *edits, text=SUBSPACE_PIPELINE, name="pipeline_subspace.yaml", files=SUBSPACE_FILES)


def with_design(d: Path, *edits, design_text=None) -> Path:
    """A pipeline whose mechanism has ``design: design.yaml`` (the built-in design, edited)."""
    work(d, ("  name: trijoint_900h\n", "  name: trijoint_900h\n  design: design.yaml\n"))
    text = DESIGN if design_text is None else design_text
    for old, new in edits:
        text = replaced(text, old, new)
    return write(d / "design.yaml", text)


def with_mechanism(d: Path, *edits, mech_text=None) -> Path:
    """A pipeline with ``mechanism: {symbolic: mech.yaml}`` (the Trijoint in YAML, edited)."""
    work(d, ("  name: trijoint_900h\n", "  symbolic: mech.yaml\n"))
    text = MECHANISM if mech_text is None else mech_text
    for old, new in edits:
        text = replaced(text, old, new)
    return write(d / "mech.yaml", text)


def term(expr: str):
    """Edit of the mechanism file: ``expr`` added to the intermediate ``a``."""
    return ("  a: l4 - x4V\n", f"  a: l4 - x4V + {expr}\n")


def validate(*needles, pipeline="pipeline.yaml", **kw) -> Spec:
    return Spec(["validate", pipeline], list(needles), **kw)


def run(d: Path, *needles, pipeline="pipeline.yaml", **kw) -> Spec:
    return Spec(["run", pipeline, "--output", "out"], list(needles), outdir=d / "out", **kw)


def simulate(*args, needles=(), **kw) -> Spec:
    return Spec(["simulate", "-m", "trijoint_900h", *args], list(needles), **kw)


def rewrite_rows(path: Path, fn) -> None:
    """Apply ``fn(cells) -> cells`` to every data row of a CSV."""
    lines, h, _ = csv_layout(path)
    out = lines[: h + 1] + [",".join(fn(line.split(","))) for line in lines[h + 1:] if line]
    write(path, "\n".join(out) + "\n")


def line_of_pose(path: Path, pose: int) -> int:
    lines, h, header = csv_layout(path)
    k = header.index("pose")
    for i in range(h + 1, len(lines)):
        if lines[i].split(",")[k].strip() == str(pose):
            return i + 1
    raise AssertionError(pose)


def bomb(levels=9, width=9) -> str:
    """A billion-laughs document body: ``levels`` anchors, each ``width`` aliases of the one before."""
    out = ['l0: &l0 "lol"']
    for k in range(1, levels + 1):
        out.append(f"l{k}: &l{k} [{', '.join([f'*l{k - 1}'] * width)}]")
    return "\n".join(out) + "\n"


def is_root_proof(path: Path, mode) -> bool:
    """Whether ``chmod`` really takes access away here (not for root)."""
    return not os.access(path, mode)


def nc_file(path: Path, **changes):
    """The calibration data as a netCDF file, with ``changes`` to its variables."""
    import numpy as np
    import xarray as xr

    lines, h, header = csv_layout(EXAMPLE / "calibration.csv")
    rows = [line.split(",") for line in lines[h + 1:] if line]
    cols = {name: np.array([float(r[k]) for r in rows]) for k, name in enumerate(header)}
    pose = changes.pop("pose", cols.pop("pose").astype(int))
    data = {name: ("pose", values, {"units": "mm"}) for name, values in cols.items()}
    for name, values in changes.items():
        data[name] = ("pose", values, {"units": "mm"})
    xr.Dataset(data, coords={"pose": pose}).to_netcdf(path, engine="h5netcdf")


# =========================================================================== 1. YAML front end
Y = "1-yaml"


@case(Y)
def duplicate_key_in_pipeline(d, ctx):
    work(d, ("  max_iterations: 20\n", "  max_iterations: 20\n  max_iterations: 5\n"))
    return validate("pipeline.yaml", "max_iterations", re.compile(r"duplicate key.*line 12.*line 11"))


@case(Y)
def duplicate_key_in_design(d, ctx):
    with_design(d, ("  l4: 700.0\n", "  l4: 700.0\n  l3: 1201.0\n"))
    return validate("design.yaml", "l3", re.compile(r"duplicate key.*line 12.*line 10"))


@case(Y)
def duplicate_key_in_mechanism(d, ctx):
    with_mechanism(d, ("  l4:    {value: 700.0,   kind: length}\n",
                       "  l4:    {value: 700.0,   kind: length}\n  l3: {value: 1.0, kind: length}\n"))
    return validate("mech.yaml", "l3", re.compile(r"duplicate key.*line 13.*line 11"))


@case(Y)
def alias_bomb_in_pipeline(d, ctx):
    work(d, ("report:\n", bomb() + "report:\n"))
    return validate("pipeline.yaml", re.compile(r"alias|expands"), max_seconds=15)


@case(Y)
def self_referencing_alias(d, ctx):
    work(d, ("  free: all\n", "  free: all\n  fixed: &loop [beta5, *loop]\n"))
    return validate("pipeline.yaml", "parameters.fixed", re.compile(r"recursive|itself|alias"))


@case(Y)
def nesting_2000_deep_list(d, ctx):
    work(d, ("  free: all\n", "  free: all\n  fixed: " + "[" * 2000 + "]" * 2000 + "\n"))
    return validate("pipeline.yaml", re.compile(r"line \d+"), re.compile(r"nest|deep"), max_seconds=15)


@case(Y)
def nesting_2000_deep_in_mechanism(d, ctx):
    with_mechanism(d, ("initial_inputs:", "extra: " + "[" * 2000 + "]" * 2000 + "\ninitial_inputs:"))
    return validate("mech.yaml", re.compile(r"line \d+"), re.compile(r"nest|deep"), max_seconds=15)


@case(Y)
def pipeline_10_mb(d, ctx):
    work(d, ("report:\n", ("# " + "x" * 1022 + "\n") * 10240 + "report:\n"))
    return validate("pipeline.yaml", re.compile(r"larger|size|MiB|too (big|large)"), max_seconds=15)


@case(Y)
def non_utf8_pipeline(d, ctx):
    p = work(d)
    write(p, p.read_bytes().replace(b"report:\n", b"# caf\xe9 \xff\xfe\nreport:\n"))
    return validate("pipeline.yaml", re.compile(r"UTF-8"), re.compile(r"line \d+|byte \d+"))


@case(Y)
def nul_bytes_in_pipeline(d, ctx):
    p = work(d)
    write(p, p.read_bytes().replace(b"report:\n", b"report:\x00\x00\n"))
    return validate("pipeline.yaml", re.compile(r"line \d+|byte \d+"), re.compile(r"YAML|character|NUL"))


def _pwned_check(path):
    def check(o):
        assert not path.exists(), f"{path} was created: YAML tag executed"
    return check


@case(Y)
def python_tag_in_pipeline(d, ctx):
    flag = d.parent / f"{d.name}.pwned"
    work(d, ("  free: all\n", f"  free: !!python/object/apply:os.system ['touch {flag}']\n"))
    return validate("pipeline.yaml", "line 7", re.compile(r"tag|python/object"), check=_pwned_check(flag))


@case(Y)
def python_tag_in_mechanism(d, ctx):
    flag = d.parent / f"{d.name}.pwned"
    with_mechanism(d, ("  a: l4 - x4V\n", f"  a: !!python/object/apply:os.system ['touch {flag}']\n"))
    return validate("mech.yaml", "line 29", re.compile(r"tag|python/object"), check=_pwned_check(flag))


@case(Y)
def empty_pipeline(d, ctx):
    work(d, text="")
    return validate("pipeline.yaml", re.compile(r"empty|mapping|nothing"))


@case(Y)
def empty_design(d, ctx):
    with_design(d, design_text="")
    return validate("design.yaml", re.compile(r"empty|mapping|nothing|nominal"))


@case(Y)
def design_is_a_list(d, ctx):
    with_design(d, design_text="- nominal\n- pin_plate\n")
    return validate("design.yaml", re.compile(r"mapping"))


@case(Y)
def mechanism_is_a_list(d, ctx):
    with_mechanism(d, mech_text="- name: trijoint_yaml\n- parameters: {}\n")
    return validate("mech.yaml", re.compile(r"mapping"))


@case(Y)
def tab_indentation_in_pipeline(d, ctx):
    work(d, ("  max_iterations: 20\n", "\tmax_iterations: 20\n"))
    return validate("pipeline.yaml", "line 11", re.compile(r"tab|\\t|character"))


@case(Y)
def pipeline_is_a_directory(d, ctx):
    work(d)
    (d / "pipes").mkdir()
    return validate("pipes", re.compile(r"directory|not a regular file"), pipeline="pipes")


@case(Y)
def unreadable_pipeline(d, ctx):
    p = work(d)
    p.chmod(0)
    if not is_root_proof(p, os.R_OK):
        p.chmod(0o644)
        return Spec([], skip="running as root: chmod 000 does not stop reading")
    return validate("pipeline.yaml", re.compile(r"cannot read|permission", re.I))


def _validate_ok(*needles):
    def check(o):
        for n in needles:
            assert n in o.proc.stdout, o.proc.stdout
    return Spec(["validate", "pipeline.yaml"], expect="ok", check=check)


@case(Y)
def good_exponent_numbers_in_pipeline(d, ctx):
    work(d, ("{xV: 0.002, yV: 0.002}", "{xV: 2e-3, yV: 2E-3}"), ("ftol: 1.0e-10", "ftol: 1e-10"),
         ("xtol: 1.0e-10", "xtol: 1e-10\n  rcond: 1e-10\n  outlier_factor: 1e2"),
         ("correlation_threshold: 0.9", "correlation_threshold: 9e-1"))
    return _validate_ok("OK")


@case(Y)
def good_exponent_numbers_in_design(d, ctx):
    with_design(d, ("beta2: -0.15", "beta2: -15e-2"), ("l3: 1200.0", "l3: 1.2e3"),
                ("x: [-550.0, 550.0]", "x: [-5.5e2, 5.5e+2]"), ("[0.0002, 0.0005]", "[2e-4, 5e-4]"))
    return _validate_ok("OK")


@case(Y)
def good_exponent_numbers_in_mechanism(d, ctx):
    with_mechanism(d, ("{value: 1200.0,  kind: length}", "{value: 1.2e3,  kind: length}"),
                   ("{expr: r, low: 1.0e-9}", "{expr: r, low: 1e-9}"),
                   ("initial_inputs: {s12: 900.0, s15: 750.0}", "initial_inputs: {s12: 9e2, s15: 7.5e2}"))
    return _validate_ok("OK", "trijoint_yaml")


# =========================================================================== 2. settings values
S = "2-settings"


def setting(category, name, old, new, *needles, maker=work, pipeline="pipeline.yaml"):
    def setup(d, ctx):
        maker(d, (old, new))
        return validate(pipeline, *needles, pipeline=pipeline)
    add(category, name, setup)


MI = "  max_iterations: 20\n"
for _name, _value, _what in (
        ("max_iterations_zero_validate", "0", re.compile(r">= 1|at least 1|greater than or equal to 1")),
        ("max_iterations_negative", "-1", "-1"),
        ("max_iterations_1e9_unbounded", "1e9", re.compile(r"integer|<= 10000|at most 10000")),
        ("max_iterations_true", "true", re.compile(r"integer|True|true|bool")),
        ("max_iterations_list", "[1]", re.compile(r"integer|\[1\]")),
):
    setting(S, _name, MI, f"  max_iterations: {_value}\n", "pipeline.yaml", "solver.max_iterations", _what)

setting(S, "max_iterations_ten_in_subspace_pipeline", "weights:\n",
        "solver: {max_iterations: ten}\nweights:\n", "pipeline_subspace.yaml", "solver.max_iterations",
        "'ten'", maker=subspace, pipeline="pipeline_subspace.yaml")

SC = "  scaling: columns\n"
for _name, _key, _value, _what in (
        ("ftol_1_5", "ftol", "1.5", "1.5"),
        ("ftol_negative", "ftol", "-1", "-1"),
        ("ftol_nan", "ftol", ".nan", re.compile("nan", re.I)),
        ("ftol_inf", "ftol", ".inf", re.compile("inf", re.I)),
        ("xtol_negative_exponent", "xtol", "-1e-3", "-0.001"),
        ("rcond_1", "rcond", "1", re.compile(r"less than 1|< 1|\[0, 1\)")),
        ("scaling_rows_validate", "scaling", "rows", "'rows'"),
        ("chunk_size_zero", "chunk_size", "0", re.compile(r">= 1|at least 1|greater than or equal to 1")),
        ("chunk_size_1e12", "chunk_size", "1000000000000", re.compile(r"10000000|10,000,000|10_000_000")),
        ("outlier_factor_negative", "outlier_factor", "-1", "-1"),
        ("loss_bogus", "loss", "bogus", "'bogus'"),
        # 'auto' or a positive number: the message must say so.
        ("loss_scale_zero", "loss_scale", "0", re.compile(r"(positive|> 0).* got 0\b")),
        ("loss_scale_negative", "loss_scale", "-1", re.compile(r"(positive|> 0).* got -1\b")),
        ("loss_scale_word", "loss_scale", "big", re.compile(r"(positive|> 0).* got 'big'")),
        ("loss_scale_inf", "loss_scale", ".inf", re.compile("inf", re.I)),
):
    if _key in ("ftol", "xtol"):
        _old, _new = f"  {_key}: 1.0e-10\n", f"  {_key}: {_value}\n"
    elif _key == "scaling":
        _old, _new = SC, f"  scaling: {_value}\n"
    else:
        _old, _new = SC, f"{SC}  {_key}: {_value}\n"
    setting(S, _name, _old, _new, "pipeline.yaml", f"solver.{_key}", _what)

for _name, _old, _new, _key, _what in (
        ("subspace_iterations_1e9", "  iterations: 3\n", "  iterations: 1000000000\n", "subspace.iterations",
         re.compile(r"50")),
        ("subspace_evaluations_1e12", "evaluations: 2000", "evaluations: 1000000000000",
         "subspace.optimizer.evaluations", re.compile(r"at most|less than|<=")),
        ("subspace_population_1", "population: 40", "population: 1", "subspace.optimizer.population",
         re.compile(r">= 2|at least 2")),
        ("subspace_seed_minus_1", "seed: 1}", "seed: -1}", "subspace.optimizer.seed", "-1"),
        ("subspace_unknown_optimizer_option", "seed: 1}", "seed: 1, options: {mutation_rat: 0.1}}",
         "subspace.optimizer", "mutation_rat"),
):
    setting(S, _name, _old, _new, "pipeline_subspace.yaml", _key, _what, maker=subspace,
            pipeline="pipeline_subspace.yaml")

SIG = "{xV: 0.002, yV: 0.002}"
for _name, _new, _key, _what in (
        ("sigma_negative", "{xV: -0.002, yV: 0.002}", "weights.sigma.xV", "-0.002"),
        ("sigma_nan", "{xV: .nan, yV: 0.002}", "weights.sigma.xV", re.compile("nan", re.I)),
        ("sigma_1e_300", "{xV: 1e-300, yV: 0.002}", "weights.sigma.xV", re.compile(r"1e-12|1e-300")),
        ("sigma_string", "{xV: small, yV: 0.002}", "weights.sigma.xV", "'small'"),
        ("sigma_parameter_name_as_channel", "{xV: 0.002, yV: 0.002, l3: 0.1}", "weights.sigma.l3",
         re.compile(r"channel")),
):
    setting(S, _name, SIG, _new, "pipeline.yaml", _key, _what)


@case(S, heavy=True)
def sigma_zero_on_explicit_output(d, ctx):
    """Known exactly (0) on an output of an explicit mechanism: refused, or accepted with a warning."""
    work(d, (SIG, "{xV: 0, yV: 0.002}"))
    return run(d, "pipeline.yaml", "weights.sigma.xV", expect="error_or_warning")


for _name, _old, _new, _key, _what in (
        ("free_nonexistent_validate", "  free: all\n", "  free: [nonexistent]\n", "parameters.free",
         "'nonexistent'"),
        ("free_duplicate_name", "  free: all\n", "  free: [l3, l3, l4]\n", "parameters.free",
         re.compile(r"l3.*(twice|more than once|duplicate)|(twice|more than once|duplicate).*l3")),
        ("fixed_every_parameter", "  free: all\n", "  free: all\n  fixed: [x1P2, y1P2, x1P5, y1P5, beta2, "
         "beta5, l3, l4, x4V, y4V]\n", "parameters", re.compile(r"no (free )?parameter|nothing|every|all")),
        ("assembly_mode_option_3", "  name: trijoint_900h\n", "  name: trijoint_900h\n  options: "
         "{assembly_mode: 3}\n", "assembly_mode", "3"),
        ("unknown_mechanism_option", "  name: trijoint_900h\n", "  name: trijoint_900h\n  options: "
         "{asembly_mode: 1}\n", "asembly_mode", re.compile(r"unknown|did you mean")),
        ("output_directory_empty_string", "  directory: results\n", "  directory: ''\n", "output.directory",
         re.compile(r"empty|''")),
):
    setting(S, _name, _old, _new, "pipeline.yaml", _key, _what)


def _untouched(path: Path, content: bytes):
    def check(o):
        assert path.read_bytes() == content, f"{path} changed"
    return check


@case(S, heavy=True)
def output_directory_is_a_file(d, ctx):
    work(d)
    content = b"my own notes, not results\n"
    write(d / "results", content)
    return Spec(["run", "pipeline.yaml"], ["results", re.compile(r"is a file|not a directory")],
                check=_untouched(d / "results", content))


@case(S, heavy=True)
def output_directory_holds_a_user_file(d, ctx):
    work(d)
    content = b"measurement log, keep me\n"
    write(d / "results" / "notes.txt", content)
    return Spec(["run", "pipeline.yaml"], ["results", "notes.txt"],
                check=_untouched(d / "results" / "notes.txt", content))


@case(S, heavy=True)
def output_directory_holds_a_user_figures_folder(d, ctx):
    """A user's ``figures/`` folder (no mechcal manifest lists it) must not vanish, though mechcal
    writes a ``figures/`` of its own beside report.html."""
    work(d)
    content = b"\x89PNG my plot\n"
    write(d / "results" / "figures" / "my_plot.png", content)
    return Spec(["run", "pipeline.yaml"], ["results", "figures"],
                check=_untouched(d / "results" / "figures" / "my_plot.png", content))


# =========================================================================== 3. data files
D = "3-data"
CAL = "calibration.csv"


def data_case(name, edit, *needles):
    """``edit(d)`` breaks the example's data; ``mechcal validate`` must name what ``needles`` say."""
    def setup(d, ctx):
        work(d)
        edit(d)
        return validate(*[n(d) if callable(n) else n for n in needles])
    add(D, name, setup)


data_case("header_only", lambda d: keep_rows(d / CAL, 0), CAL, re.compile(r"no data|no rows|empty"))


def _drop_header(d):
    lines, h, _ = csv_layout(d / CAL)
    del lines[h]
    write(d / CAL, "\n".join(lines) + "\n")


data_case("no_header", _drop_header, CAL, "line 4", re.compile(r"header|column"))


def _column_twice(d):
    rewrite_rows(d / CAL, lambda c: c + [c[3]])
    lines = (d / CAL).read_text().replace("pose,s12,s15,xV,yV\n", "pose,s12,s15,xV,yV,xV\n")
    write(d / CAL, lines)


data_case("column_twice", _column_twice, CAL, "line 4", "'xV'", re.compile(r"twice|more than once|duplicate"))


def _swap_header(d):
    write(d / CAL, replaced((d / CAL).read_text(), "pose,s12,s15,xV,yV\n", "pose,s12,s15,yV,xV\n"))


data_case("swapped_xV_yV_header", _swap_header, CAL, re.compile(r"swap"))


def _scale(factor):
    def edit(d):
        rewrite_rows(d / CAL, lambda c: [c[0]] + [repr(float(x) * factor) for x in c[1:]])
    return edit


data_case("metres_declared_as_mm", _scale(1e-3), CAL, re.compile(r"unit"))


def _declare(old, new):
    def edit(d):
        write(d / CAL, replaced((d / CAL).read_text(), old, new))
    return edit


data_case("mm_declared_as_metres", _declare("length=mm", "length=m"), CAL, re.compile(r"unit"))
data_case("two_conflicting_units_comments",
          _declare("# units: length=mm, angle=rad\n", "# units: length=mm, angle=rad\n# units: length=um\n"),
          CAL, "line 4", re.compile(r"disagree|conflict"))

for _name, _pose, _label in (("pose_label_1e20", 15, "1e20"), ("pose_label_fraction", 15, "1.5"),
                             ("pose_label_23_digits", 15, "99999999999999999999999"),
                             ("pose_label_empty", 30, ""), ("pose_label_nan", 31, "nan"),
                             ("pose_label_minus_inf", 32, "-inf"), ("pose_label_hex", 33, "0x7fff")):
    data_case(_name, lambda d, p=_pose, v=_label: set_cell(d / CAL, p, "pose", v) and None, CAL,
              lambda d, p=_pose: f"line {line_of_pose(EXAMPLE / CAL, p)}", "'pose'",
              re.compile(r"integer|label|empty"))

data_case("pose_minus_zero_duplicates_zero", lambda d: set_cell(d / CAL, 1, "pose", "-0") and None, CAL,
          re.compile(r"\b0\b.*(more than once|twice|duplicate)|(more than once|twice|duplicate).*\b0\b"))

for _name, _pose, _col, _value, _what in (
        ("inf_in_validation_s12", 40, "s12", "inf", "not a finite number"),
        ("overflow_1e400", 41, "xV", "1e400", "not a finite number"),
        ("field_200000_digits", 42, "yV", "1" * 200_000, re.compile(r"not a (finite )?number")),
):
    _file = "validation.csv" if _name.startswith("inf_in_validation") else CAL
    data_case(_name, lambda d, p=_pose, c=_col, v=_value, f=_file: set_cell(d / f, p, c, v) and None, _file,
              lambda d, p=_pose, f=_file: f"line {line_of_pose(EXAMPLE / f, p)}", f"'{_col}'", _what)


def _one_cell_too_many(d):
    lines = (d / CAL).read_text().splitlines()
    lines[9] += ",1.0"
    write(d / CAL, "\n".join(lines) + "\n")


data_case("one_cell_too_many", _one_cell_too_many, CAL, "line 10", re.compile(r"cells"))


data_case("binary_file", lambda d: write(d / CAL, random.Random(0).randbytes(4096)) and None, CAL,
          re.compile(r"UTF-8|binary|text"))
data_case("comments_only_file",
          lambda d: write(d / CAL, "# units: length=mm, angle=rad\n# nothing\n") and None,
          CAL, re.compile(r"empty|no header|no data"))
data_case("netcdf_named_csv", lambda d: nc_file(d / CAL), CAL, re.compile(r"netCDF|HDF|UTF-8|binary|text"))


def _nc(d, **changes):
    work(d, ("calibration: calibration.csv", "calibration: calibration.nc"))
    nc_file(d / "calibration.nc", **changes)


def _strings(d):
    import numpy as np

    _nc(d, s12=np.array([f"{x:.3f} mm" for x in range(99)], dtype=object))


def _fractional_pose(d):
    import numpy as np

    _nc(d, pose=np.arange(99) + 0.5)


for _name, _edit, _needles in (
        ("netcdf_string_channel", _strings, ["calibration.nc", "'s12'", re.compile(r"number|str|object")]),
        ("netcdf_fractional_pose", _fractional_pose, ["calibration.nc", "pose", re.compile(r"integer")]),
):
    add(D, _name, lambda d, ctx, e=_edit, n=_needles: (e(d), validate(*n))[1])


@case(D)
def data_file_is_a_fifo(d, ctx):
    work(d)
    (d / CAL).unlink()
    os.mkfifo(d / CAL)
    return validate(CAL, re.compile(r"regular file|pipe|FIFO"), timeout=20)


@case(D)
def data_file_is_a_directory(d, ctx):
    work(d)
    (d / CAL).unlink()
    (d / CAL).mkdir()
    return validate(CAL, re.compile(r"directory"))


@case(D)
def data_file_is_dev_zero(d, ctx):
    work(d, ("calibration: calibration.csv", "calibration: /dev/zero"))
    if not os.path.exists("/dev/zero"):
        return Spec([], skip="no /dev/zero")
    return validate("/dev/zero", re.compile(r"regular file|device"), timeout=20)


# =========================================================================== 4. mechanism files
M = "4-mechanism-file"


def mech_case(name, *edits, needles=(), timeout=60.0, max_seconds=None, check=None):
    def setup(d, ctx):
        with_mechanism(d, *edits)
        return validate("mech.yaml", *needles, timeout=timeout, max_seconds=max_seconds, check=check)
    add(M, name, setup)


PARAMS = "parameters:\n"
for _pname in ("J", "d", "S", "V", "pose", "sin"):
    mech_case(f"parameter_named_{_pname}", (PARAMS, f"{PARAMS}  {_pname}: {{value: 1.0, kind: length}}\n"),
              needles=[f"'{_pname}'", "parameters", re.compile(r"reserved|not allowed|function|constant")])


PWNED = Path("/tmp/pwned")


def _no_pwned(path):
    def check(o):
        assert not path.exists(), f"{path} was created: an expression was executed"
    return check


@case(M)
def import_os_system_expression(d, ctx):
    PWNED.unlink(missing_ok=True)
    with_mechanism(d, term("__import__('os').system('touch /tmp/pwned')"))
    return validate("mech.yaml", "intermediates.a", re.compile(r"not allowed"), check=_no_pwned(PWNED))


for _name, _expr, _what in (
        ("power_tower_50_deep", "**".join(["s12"] * 51), re.compile(r"power|nest")),
        ("constant_power_9_9_9", "9**9**9", re.compile(r"power|large|digits|too|range")),
        ("integer_400_digits", "1" * 400, re.compile(r"digits")),
        ("float_1e999", "1e999", re.compile(r"inf|range|finite")),
        ("expression_100_kb", "0*s12" + " + 0*s12" * 12_499, re.compile(r"longer|characters|long")),
        ("division_by_zero_constant", "1/0", re.compile(r"division by zero|infinite|undefined")),
        ("sqrt_of_minus_one", "sqrt(-1)", re.compile(r"not real|negative|complex")),
        ("exp_overflow_constant", "exp(1000)", re.compile(r"range|overflow|infinite|large")),
        ("lambda_call", "(lambda:1)()", re.compile(r"lambda.*not allowed")),
        ("attribute_access", "s12.real", re.compile(r"attribute access.*not allowed")),
        ("undeclared_name", "l5", re.compile(r"'l5' is not declared|undeclared|unknown name")),
        ("python_syntax_error", "(s12 +", re.compile(r"syntax|column")),
):
    mech_case(_name, term(_expr), needles=["intermediates.a", _what], timeout=30, max_seconds=25)


def _chain(n=40):
    lines = ["  c1: s12*s12\n"] + [f"  c{k}: c{k - 1}*c{k - 1} + c{k - 1}\n" for k in range(2, n + 1)]
    return "".join(lines)


mech_case("chained_intermediates_doubling_40", ("  a: l4 - x4V\n", _chain() + "  a: l4 - x4V + c40\n"),
          needles=[re.compile(r"intermediates\.c\d+|intermediates\.a"), re.compile(r"operations|size|large")],
          timeout=30, max_seconds=25)
for _name, _old, _new, _needles in (
        ("parameter_kind_unknown", "{value: 1200.0,  kind: length}", "{value: 1200.0,  kind: area}",
         ["parameters.l3", "'area'"]),
        ("missing_constraints_section", "constraints:\n  xV: xV - xV_model\n  yV: yV - yV_model\n", "",
         ["constraints", re.compile(r"missing|required")]),
):
    mech_case(_name, (_old, _new), needles=_needles)


# =========================================================================== 5. design files
G = "5-design-file"


def design_case(name, *edits, needles=(), command=None, timeout=60.0, max_seconds=None):
    def setup(d, ctx):
        with_design(d, *edits)
        if command is not None:
            return Spec(command, ["design.yaml", *needles], timeout=timeout, max_seconds=max_seconds)
        return validate("design.yaml", *needles)
    add(G, name, setup)


design_case("nominal_not_a_number", ("  l3: 1200.0\n", "  l3: abc\n"), needles=["nominal.l3", "'abc'"])
design_case("nominal_nan", ("  l3: 1200.0\n", "  l3: .nan\n"),
            needles=["nominal.l3", re.compile("nan|finite", re.I)])
design_case("pin_plate_nx_word", ("  nx: 11\n", "  nx: eleven\n"), needles=["pin_plate.nx", "'eleven'"])
design_case("unknown_key", ("pin_plate:\n", "tolerance: 0.01\npin_plate:\n"),
            needles=["tolerance", re.compile(r"unknown")])
design_case("assembly_mode_2", ("assembly_mode: +1\n", "assembly_mode: 2\n"), needles=["assembly_mode", "2"])
design_case("units_inch", ("units: {length: mm,", "units: {length: inch,"),
            needles=["units.length", "'inch'"])
design_case("missing_parameter", ("  y4V: 50.0\n", ""), needles=["y4V", re.compile(r"missing|lacks|must")])
design_case("missing_parameter_everywhere", ("  y4V: 50.0\n", ""), (", y4V]", "]"),
            needles=["y4V", re.compile(r"missing|lacks|must")])
design_case("extra_parameter", ("  y4V: 50.0\n", "  y4V: 50.0\n  z9: 1.0\n"),
            needles=["z9", re.compile(r"unknown|extra|not a parameter|must")])
design_case("parameters_list_reordered", ("[x1P2, y1P2, x1P5", "[y1P2, x1P2, x1P5"),
            needles=["parameters", re.compile(r"order|match|x1P2")])
design_case("nominal_is_a_list",
            (DESIGN[DESIGN.index("nominal:"):DESIGN.index("inputs:")],
             "nominal: [-2100.0, 1100.0, -1900.0, 50.0, -0.15, 0.0, 1200.0, 700.0, -500.0, 50.0]\n"),
            needles=["nominal", re.compile(r"mapping|dict")])
design_case("manufacturing_errors_reversed", ("length_mm: [0.2, 1.0]", "length_mm: [1.0, 0.2]"),
            needles=["manufacturing_errors", "length_mm"])
design_case("pin_plate_billion_pins_simulate",
            ("  nx: 11\n  ny: 9\n", "  nx: 1000000000\n  ny: 1000000000\n"),
            needles=[re.compile(r"pin_plate|nx|poses"), re.compile(r"at most|too many|large|<=")],
            command=["simulate", "-m", "trijoint_900h", "--design", "design.yaml", "-o", "sim.csv"],
            timeout=20, max_seconds=15)


@case(G)
def good_design_baseline(d, ctx):
    with_design(d)
    return _validate_ok("OK")


# =========================================================================== 6. command line
C = "6-command-line"


@case(C)
def simulate_output_empty(d, ctx):
    work(d)
    return simulate("-o", "", needles=[re.compile(r"--output|-o\b"), re.compile(r"empty|no file name")])


@case(C)
def simulate_output_existing_directory(d, ctx):
    work(d)
    (d / "out.csv").mkdir()
    return simulate("-o", "out.csv", needles=["out.csv", "directory"])


@case(C)
def simulate_output_dev_full(d, ctx):
    work(d)
    if not os.path.exists("/dev/full"):
        return Spec([], skip="no /dev/full")

    def check(o):
        assert stat.S_ISCHR(os.stat("/dev/full").st_mode), "/dev/full is no longer a character device"
    return simulate("-o", "/dev/full", needles=["/dev/full", re.compile(r"regular file|device")], check=check)


@case(C)
def simulate_output_through_symlink_good(d, ctx):
    work(d)
    write(d / "data" / "real.csv", "old content\n")
    (d / "link.csv").symlink_to(Path("data") / "real.csv")

    def check(o):
        link = d / "link.csv"
        assert link.is_symlink(), "the link was replaced by a file"
        assert os.readlink(link) == str(Path("data") / "real.csv"), os.readlink(link)
        target = d / "data" / "real.csv"
        assert target.is_file() and not target.is_symlink()
        text = target.read_text()
        assert text.startswith("# mechcal simulated measurements"), text[:100]
        assert "pose,s12,s15,xV,yV" in text
    return simulate("-o", "link.csv", expect="ok", check=check)


@case(C)
def simulate_seed_negative(d, ctx):
    work(d)
    return simulate("--seed", "-1", "-o", "x.csv", needles=["--seed", "-1"])


@case(C)
def simulate_nx_word(d, ctx):
    work(d)
    return simulate("--targets", "grid", "--nx", "eleven", "-o", "x.csv", needles=["--nx", "eleven"])


@case(C)
def simulate_grid_10_billion_points(d, ctx):
    work(d)
    return simulate("--targets", "grid", "--nx", "100000", "--ny", "100000", "-o", "x.csv",
                    needles=["10000000000", re.compile(r"at most")], timeout=20, max_seconds=10)


@case(C)
def simulate_unknown_mechanism(d, ctx):
    work(d)
    return Spec(["simulate", "-m", "nonexistent", "-o", "x.csv"],
                ["'nonexistent'", re.compile(r"unknown mechanism"), "trijoint_900h"])


for _name, _flag, _value, _what in (
        ("simulate_noise_negative", "--noise", "-2um", re.compile(r">= 0|negative|-2")),
        ("simulate_encoder_noise_wrong_kind", "--encoder-noise", "5urad", re.compile(r"urad|length|kind")),
):
    # --flag=value (a value starting with '-' is not taken for a flag); the message names the
    # flag, with or without its dashes.
    add(C, _name, lambda d, ctx, f=_flag, v=_value, w=_what: (work(d), simulate(
        f"{f}={v}", "-o", "x.csv", needles=[re.compile(f"{f}|{f[2:].replace('-', '[-_ ]')}"), w]))[1])


@case(C)
def simulate_truth_target_is_a_directory(d, ctx):
    """The data file and its truth file are written as a pair: neither, if the truth cannot be."""
    work(d)
    (d / "x.truth.yaml").mkdir()
    return simulate("-o", "x.csv", needles=["x.truth.yaml", "directory"])


@case(C)
def run_missing_pipeline_in_missing_folder(d, ctx):
    work(d)
    return Spec(["run", "no/such/dir/pipeline.yaml"], ["no/such/dir/pipeline.yaml", "not found"])


@case(C, heavy=True)
def run_output_empty_string(d, ctx):
    """``--output ''`` from an empty folder (where the results would replace the folder itself)."""
    work(d)
    (d / "here").mkdir()
    return Spec(["run", "../pipeline.yaml", "--output", ""], [re.compile(r"--output|-o\b|''"),
                re.compile(r"empty|no (file|directory) name")], cwd=d / "here")


@case(C, heavy=True)
def run_output_dev_full(d, ctx):
    work(d)
    if not os.path.exists("/dev/full"):
        return Spec([], skip="no /dev/full")

    def check(o):
        assert stat.S_ISCHR(os.stat("/dev/full").st_mode), "/dev/full is no longer a character device"
    return Spec(["run", "pipeline.yaml", "--output", "/dev/full"],
                ["/dev/full", re.compile(r"is a file|not a directory|device")], check=check)


@case(C)
def plugins_check_nonexistent(d, ctx):
    work(d)
    return Spec(["plugins", "--check", "nonexistent"], ["'nonexistent'", re.compile(r"unknown|not")])


# =========================================================================== 7. interrupts
INT = "7-interrupt"


def interrupt_case(name, at, args=("run", "pipeline.yaml", "--output", "out"), earlier_run=False,
                   heavy=True):
    def setup(d, ctx):
        work(d)
        if earlier_run:
            proc = ctx.cli(["run", "pipeline.yaml", "-q"], cwd=d)
            assert proc.returncode == 0, proc.stderr
            assert (d / "results" / "parameters.csv").is_file()
        outdir = d / "out" if "--output" in args else None
        return Spec(list(args), expect="interrupt", env={"MECHCAL_TEST_INTERRUPT_AT": at}, outdir=outdir)
    add(INT, name, setup, heavy=heavy)


for _at in ("start-up", "reading", "solving", "writing"):
    interrupt_case(f"run_{_at}", _at, heavy=_at in ("solving", "writing"))
for _at in ("solving", "writing"):
    interrupt_case(f"run_{_at}_over_earlier_results", _at, args=("run", "pipeline.yaml"), earlier_run=True)
interrupt_case("validate_reading", "reading", args=("validate", "pipeline.yaml"), heavy=False)
interrupt_case("simulate_start_up", "start-up", args=("simulate", "-m", "trijoint_900h", "-o", "x.csv"),
               heavy=False)


# =========================================================================== 8. generated-code cache
K = "8-code-cache"


class Reference:
    """A clean run in a fresh cache: its parameters.csv and the cache entry it uses (computed once).

    The cache starts with the session's entry of the Trijoint (made by the warm-up's validate;
    generation is deterministic, tests/test_symbolic_cache.py): the run then reads it instead of
    generating it once more, and the cache holds that one entry.
    """

    def __init__(self):
        self.lock = threading.Lock()
        self.value = None

    def get(self, ctx):
        with self.lock:
            if self.value is None:
                base = ctx.base / "cache-reference"
                cache = base / "cache"
                work(base / "work")
                import mechcal
                from mechcal.mechanisms import symbolic

                name = f"trijoint_900h_{symbolic.cache_key(mechcal.load_mechanism('trijoint_900h'))}.py"
                session = Path(ctx.env["MECHCAL_CACHE_DIR"]) / name
                if session.is_file():
                    cache.mkdir(parents=True)
                    shutil.copy2(session, cache / name)
                proc = ctx.cli(["run", "pipeline.yaml", "-q", "--output", "out"], cwd=base / "work",
                               env={"MECHCAL_CACHE_DIR": str(cache)})
                assert proc.returncode == 0 and proc.stderr == "", proc.stderr
                files = sorted(cache.glob("*.py"))
                assert len(files) == 1, files
                self.value = ((base / "work" / "out" / "parameters.csv").read_bytes(), cache, files[0].name,
                              files[0].read_bytes())
            return self.value


REFERENCE = Reference()


def cache_case(name, tamper, warning=False, restored=True):
    def setup(d, ctx):
        params, ref_cache, fname, original = REFERENCE.get(ctx)
        cache = ctx.base / f"cache-{name}"
        shutil.copytree(ref_cache, cache)
        reason = tamper(cache, cache / fname)
        if reason:
            return Spec([], skip=reason)
        work(d)

        def check(o):
            lines = o.proc.stderr.splitlines()
            assert (d / "out" / "parameters.csv").is_file(), "no parameters.csv: tampered code was executed?"
            assert (d / "out" / "parameters.csv").read_bytes() == params, \
                "parameters.csv differs from a clean run's: tampered code was executed"
            cache_lines = [x for x in lines if "cache" in x]
            if warning:
                assert len(lines) == 1 and len(cache_lines) == 1, \
                    f"expected one warning line about the cache, got:\n{o.proc.stderr}"
            if restored:
                assert (cache / fname).read_bytes() == original, "the tampered cache file was not replaced"

        def cleanup():
            for p in (cache, *cache.rglob("*")):
                if not p.is_symlink():
                    p.chmod(0o755 if p.is_dir() else 0o644)
        ctx.cleanups.append(cleanup)
        return Spec(["run", "pipeline.yaml", "-q", "--output", "out"], expect="ok", check=check,
                    env={"MECHCAL_CACHE_DIR": str(cache)})
    add(K, name, setup, heavy=True)


def _emptied(cache, f):
    f.write_bytes(b"")


def _number_edited(cache, f):
    text = f.read_text()
    edited = text.replace("(1/2)", "(1/3)", 1) if "(1/2)" in text else re.sub(r"\d", "7", text, count=1)
    assert edited != text
    f.write_text(edited)


def _exit_on_top(cache, f):
    f.write_text("raise SystemExit(0)\n" + f.read_text())


def _read_only(cache, f):
    f.write_bytes(b"")
    cache.chmod(0o555)
    if not is_root_proof(cache, os.W_OK):
        cache.chmod(0o755)
        return "running as root: chmod 555 does not stop writing"
    return None


cache_case("emptied_file", _emptied)
cache_case("number_edited", _number_edited)
cache_case("system_exit_on_top", _exit_on_top)
cache_case("read_only_cache_dir", _read_only, warning=True, restored=False)


@case(K, heavy=True)
def cache_dir_cannot_exist(d, ctx):
    """MECHCAL_CACHE_DIR below a regular file: nobody (root included) can create it."""
    params, *_ = REFERENCE.get(ctx)
    work(d)
    blocker = ctx.base / "cache-blocker-file"
    write(blocker, "a file, not a folder\n")

    def check(o):
        lines = o.proc.stderr.splitlines()
        assert (d / "out" / "parameters.csv").read_bytes() == params
        assert len(lines) == 1 and "cache" in lines[0], \
            f"expected one warning line about the cache, got:\n{o.proc.stderr}"
    return Spec(["run", "pipeline.yaml", "-q", "--output", "out"], expect="ok", check=check,
                env={"MECHCAL_CACHE_DIR": str(blocker / "cache")})


# =========================================================================== 9. plugins
P = "9-plugins"


def plugin_case(name, source, args, needles=()):
    """A fake distribution ``hostile-plugins 6.6`` (as tests/test_plugins.py builds ``fake_dist``) on
    PYTHONPATH whose one plugin, entry point ``name``, is module ``source``."""
    def setup(d, ctx):
        work(d)
        site = ctx.base / f"site-{name}"
        info = site / "hostile_plugins-6.6.dist-info"
        write(info / "METADATA", "Metadata-Version: 2.1\nName: hostile-plugins\nVersion: 6.6\n")
        write(info / "entry_points.txt", f"[mechcal]\n{name} = hp_{name}\n")
        write(site / f"hp_{name}.py", source)
        env = {"PYTHONPATH": os.pathsep.join([str(site)] + [p for p in [ctx.env.get("PYTHONPATH")] if p])}
        return Spec(list(args), list(needles), expect="plugin", env=env)
    add(P, name, setup)


EXIT0 = "sys.exit(0)"
plugin_case("exit_at_import", plugin_source(import_hook=EXIT0), ["plugins", "--check", "slider"],
            needles=[re.compile(r"exit_at_import|slider"), re.compile(r"sys\.exit|exit")])
plugin_case("exit_in_register_hook", plugin_source(register_hook="sys.exit(3)"),
            ["plugins", "--check", "slider"],
            needles=[re.compile(r"exit_in_register_hook|slider"), re.compile(r"sys\.exit|exit")])
plugin_case("exit_in_evaluate", plugin_source(evaluate_hook=EXIT0), ["plugins", "--check", "slider"],
            needles=[re.compile(r"exit_in_evaluate|slider"), re.compile(r"sys\.exit|exit")])
plugin_case("exit_in_default_design", plugin_source(design_hook=EXIT0), ["plugins", "--check", "slider"],
            needles=[re.compile(r"exit_in_default_design|slider"), re.compile(r"sys\.exit|exit")])
plugin_case("exit_at_import_listing", plugin_source(import_hook=EXIT0), ["plugins"],
            needles=["exit_at_import_listing"])
plugin_case("exit_in_hook_validate", plugin_source(register_hook="sys.exit(3)"),
            ["validate", "pipeline.yaml"],
            needles=["exit_in_hook_validate"])


# =========================================================================== additions to 2 and 6
# Degenerate settings that were taken (issue 19): each is refused with its bound or reason.
setting(S, "loss_scale_1e_300", SC, f"{SC}  loss: huber\n  loss_scale: 1e-300\n", "pipeline.yaml",
        "solver.loss_scale", ">= 0.1", "outliers")
setting(S, "gauge_hold_every_parameter", "report:\n", "gauge: {hold: [x1P2, y1P2, x1P5, y1P5, beta2, beta5, "
        "l3, l4, x4V, y4V]}\nreport:\n", "pipeline.yaml", "gauge.hold", "every free parameter")
setting(S, "assembly_mode_option_true", "  name: trijoint_900h\n", "  name: trijoint_900h\n  options: "
        "{assembly_mode: true}\n", "assembly_mode", "'true'")
setting(S, "assembly_mode_option_false", "  name: trijoint_900h\n", "  name: trijoint_900h\n  options: "
        "{assembly_mode: false}\n", "assembly_mode", "'false'")

for _name, _flag, _value, _what in (
        ("simulate_encoder_noise_1e308mm", "--encoder-noise", "1e308mm", "at most 1 m"),
        ("simulate_noise_1e308um", "--noise", "1e308um", "at most 1 m"),
        ("simulate_angle_noise_negative_without_angles", "--angle-noise", "-5urad", ">= 0"),
        ("simulate_drive_pitch_1e_300", "--drive-pitch", "1e-300mm", "at least 1 um"),
        ("simulate_guide_wave_pitch_zero", "--guide-wave-pitch", "0", "at least 1 um"),
        ("simulate_joint_play_1e308um", "--joint-play", "1e308um", "at most 1 m"),
):
    add(C, _name, lambda d, ctx, f=_flag, v=_value, w=_what: (work(d), simulate(
        f"{f}={v}", "-o", "x.csv", needles=[f, w]))[1])


@case(C)
def simulate_inputs_without_forward_solution(d, ctx):
    """Inputs where the true machine's arms cannot meet: named, not written as a row of NaN."""
    work(d)
    write(d / "inputs.csv", "# units: length=mm\npose,s12,s15\n1,500,500\n7,5000,-5000\n")
    return simulate("--inputs", "inputs.csv", "-o", "x.csv", needles=["inputs.csv", "no forward solution",
                                                                        "poses 7"])


# =========================================================================== shared set-ups of 10-14
class MadeOnce:
    """What a command makes once per test run (a results directory, a study's records); copied per case."""

    def __init__(self, make):
        self.lock, self.value, self.make = threading.Lock(), None, make

    def get(self, ctx):
        with self.lock:
            if self.value is None:
                self.value = self.make(ctx)
            return self.value


def _make_results(ctx) -> Path:
    base = ctx.base / "results-reference"
    work(base)
    proc = ctx.cli(["run", "pipeline.yaml", "-q", "--no-report", "--output", "res"], cwd=base)
    assert proc.returncode == 0, proc.stderr
    return base / "res"


RESULTS = MadeOnce(_make_results)
TARGETS = "# units: length=mm\nxV,yV\n0,0\n10,10\n-20,5\n"
#: Enough targets for a calibration of the Trijoint's 10 parameters (a 5 x 3 grid inside the plate).
PLATE_TARGETS = "# units: length=mm\nxV,yV\n" + "".join(f"{x},{y}\n" for x in (-400, -200, 0, 200, 400)
                                                      for y in (-300, 0, 300))


def with_results(d: Path, ctx, name="res") -> Path:
    """The example's data, a results directory of ``mechcal run`` (``d/name``) and targets.csv in ``d``."""
    work(d)
    shutil.copytree(RESULTS.get(ctx), d / name)
    write(d / "targets.csv", TARGETS)
    return d / name


def command(res="res", out="out.csv", *needles, **kw) -> Spec:
    return Spec(["command", res, "targets.csv", "-o", out], list(needles), **kw)


def export(fmt, out, *needles, res="res", extra=(), **kw) -> Spec:
    return Spec(["export", res, "-f", fmt, *extra, "-o", out], list(needles), **kw)


BASE = """\
mechanism:
  name: trijoint_900h
parameters:
  free: all
weights:
  sigma: {xV: 0.002, yV: 0.002}
solver:
  max_iterations: 20
"""
STUDY = """\
pipeline: base.yaml
simulate:
  targets: pin_plate
  noise: 2um
axes:
  simulate.noise: [1um, 2um]
metrics: [sigma_hat, verdict]
"""


def study(d: Path, *edits, text=STUDY, base=BASE) -> Path:
    """A study file (``study.yaml``, with ``edits``) over the base pipeline ``base.yaml``."""
    d.mkdir(parents=True, exist_ok=True)
    write(d / "base.yaml", base)
    for old, new in edits:
        text = replaced(text, old, new)
    return write(d / "study.yaml", text)


def run_study(*needles, args=(), **kw) -> Spec:
    return Spec(["study", "study.yaml", "--in-process", "-q", *args], list(needles), **kw)


def _make_study(ctx) -> Path:
    base = ctx.base / "study-reference"
    study(base)
    proc = ctx.cli(["study", "study.yaml", "--in-process", "-q"], cwd=base)
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    return base


STUDY_RUN = MadeOnce(_make_study)


def with_study_records(d: Path, ctx) -> list:
    """A study run once (its study.nc removed): the records in ``d/study.nc.work``, sorted."""
    shutil.copytree(STUDY_RUN.get(ctx), d)
    (d / "study.nc").unlink()
    return sorted((d / "study.nc.work").glob("*.json"))


def _study_value(d: Path, name="sigma_hat"):
    import xarray as xr

    with xr.open_dataset(d / "study.nc", engine="h5netcdf") as ds:
        return ds[name].values.copy()


# =========================================================================== 10. commands' outputs
OUT = "10-command-outputs"
REFUSED = re.compile(r"one of this command's inputs")


@case(OUT)
def command_output_is_results_nc(d, ctx):
    with_results(d, ctx)
    return command("res", "res/results.nc", "res/results.nc", REFUSED)


@case(OUT)
def command_output_is_parameters_csv_by_dotdot(d, ctx):
    with_results(d, ctx)
    return command("res", "res/../res/./parameters.csv", "parameters.csv", REFUSED)


@case(OUT)
def command_output_is_targets_by_absolute_path(d, ctx):
    with_results(d, ctx)
    return command("res", str(d / "targets.csv"), "targets.csv", REFUSED)


@case(OUT)
def command_output_symlink_to_results_nc(d, ctx):
    with_results(d, ctx)
    (d / "link.csv").symlink_to(Path("res") / "results.nc")
    return command("res", "link.csv", "link.csv", REFUSED)


@case(OUT)
def command_output_hard_link_of_targets(d, ctx):
    with_results(d, ctx)
    os.link(d / "targets.csv", d / "hard.csv")
    return command("res", "hard.csv", "hard.csv", "targets.csv", REFUSED)


@case(OUT)
def command_output_through_symlinked_folder(d, ctx):
    with_results(d, ctx)
    (d / "alias").symlink_to("res", target_is_directory=True)
    return command("res", "alias/results.nc", "alias/results.nc", REFUSED)


@case(OUT)
def command_output_good_beside_the_results(d, ctx):
    """Not every output near the inputs is refused: a new file in the results directory is fine."""
    with_results(d, ctx)

    def check(o):
        assert (d / "res" / "commands.csv").is_file()
        assert "predicted_error_um" in (d / "res" / "commands.csv").read_text()
    return command("res", "res/commands.csv", expect="ok", check=check)


@case(OUT)
def export_output_is_results_nc(d, ctx):
    with_results(d, ctx)
    return export("design", "res/results.nc", "res/results.nc", REFUSED)


@case(OUT)
def export_table_output_is_parameters_csv(d, ctx):
    with_results(d, ctx)
    return export("table", "res/parameters.csv", "res/parameters.csv", REFUSED, extra=("--nodes", "3"))


@case(OUT)
def export_output_given_as_the_results_file(d, ctx):
    """The results given as the file results.nc and the output as the directory's copy of the path."""
    with_results(d, ctx)
    return export("design", "./res/results.nc", "results.nc", REFUSED, res="res/results.nc")


@case(OUT)
def study_output_is_the_study_file(d, ctx):
    study(d)
    return run_study("study.yaml", REFUSED, args=("-o", "study.yaml"))


@case(OUT)
def study_output_is_its_base_pipeline(d, ctx):
    study(d)
    return run_study("base.yaml", REFUSED, args=("-o", "base.yaml"))


@case(OUT)
def study_output_is_its_targets_file(d, ctx):
    study(d, ("  targets: pin_plate\n", "  targets: t.csv\n"))
    write(d / "t.csv", PLATE_TARGETS)
    return run_study("t.csv", REFUSED, args=("-o", "t.csv"))


@case(OUT)
def study_output_key_is_its_design_file(d, ctx):
    """``output:`` in the study file naming the base pipeline's design file (a relative path)."""
    study(d, ("metrics:", "output: design.yaml\nmetrics:"),
          base=BASE.replace("  name: trijoint_900h\n", "  name: trijoint_900h\n  design: design.yaml\n"))
    write(d / "design.yaml", DESIGN)
    return run_study("design.yaml", REFUSED)


@case(OUT)
def study_work_folder_holds_an_input(d, ctx):
    """The work folder beside the output (``OUT.work/``) holding the base pipeline."""
    study(d, ("pipeline: base.yaml\n", "pipeline: out.nc.work/base.yaml\n"))
    (d / "out.nc.work").mkdir()
    shutil.move(d / "base.yaml", d / "out.nc.work" / "base.yaml")
    return run_study("out.nc.work", REFUSED, args=("-o", "out.nc"))


@case(OUT, heavy=True)
def design_select_output_is_the_pipeline(d, ctx):
    work(d)
    return Spec(["design", "select", "pipeline.yaml", "--count", "20", "-o", "pipeline.yaml"],
                ["pipeline.yaml", REFUSED])


@case(OUT, heavy=True)
def design_select_output_is_the_candidates(d, ctx):
    work(d)
    return Spec(["design", "select", "pipeline.yaml", "--count", "20", "--candidates", "validation.csv",
                 "-o", "./validation.csv"], ["validation.csv", REFUSED])


@case(OUT, heavy=True)
def design_select_output_is_the_calibration_data(d, ctx):
    work(d)
    return Spec(["design", "select", "pipeline.yaml", "--count", "20", "-o", "calibration.csv"],
                ["calibration.csv", REFUSED])


@case(OUT)
def simulate_output_is_its_targets_file(d, ctx):
    work(d)
    write(d / "t.csv", TARGETS)
    return simulate("--targets", "t.csv", "-o", "t.csv", needles=["t.csv", REFUSED])


@case(OUT)
def simulate_truth_would_replace_its_design(d, ctx):
    """``-o x.csv`` writes x.truth.yaml: here that is the design file it reads."""
    with_design(d)
    shutil.move(d / "design.yaml", d / "x.truth.yaml")
    return simulate("--design", "x.truth.yaml", "-o", "x.csv", needles=["x.truth.yaml", REFUSED])


@case(OUT)
def simulate_output_is_its_inputs_file(d, ctx):
    work(d)
    write(d / "inputs.csv", "# units: length=mm\ns12,s15\n500,500\n520,480\n")
    return simulate("--inputs", "inputs.csv", "-o", "inputs.csv", needles=["inputs.csv", REFUSED])


@case(OUT, heavy=True)
def run_output_is_the_pipelines_folder(d, ctx):
    work(d)
    return Spec(["run", "pipeline.yaml", "--output", "."], [re.compile(r"^mechcal: error: \.: "),
                re.compile(r"holds (pipeline\.yaml|calibration\.csv|validation\.csv)")])


@case(OUT, heavy=True)
def run_output_is_a_folder_of_its_data(d, ctx):
    work(d, ("calibration: calibration.csv", "calibration: data/calibration.csv"))
    (d / "data").mkdir()
    shutil.move(d / "calibration.csv", d / "data" / "calibration.csv")
    return Spec(["run", "pipeline.yaml", "--output", "data"], ["data", "calibration.csv", REFUSED])


@case(OUT, heavy=True)
def run_output_symlink_to_the_data_folder(d, ctx):
    work(d, ("calibration: calibration.csv", "calibration: data/calibration.csv"))
    (d / "data").mkdir()
    shutil.move(d / "calibration.csv", d / "data" / "calibration.csv")
    (d / "out").symlink_to("data", target_is_directory=True)
    return Spec(["run", "pipeline.yaml", "--output", "out"], ["out", "calibration.csv"])


def _pair_whole(d: Path, stem="x"):
    """The data file and its truth file: both there and of one simulation (the truth names its data)."""
    import yaml

    def check(o):
        data, truth = d / f"{stem}.csv", d / f"{stem}.truth.yaml"
        assert data.is_file() == truth.is_file(), f"half a pair: {sorted(p.name for p in d.iterdir())}"
        if data.is_file():
            rec = yaml.safe_load(truth.read_text())
            assert rec["data_sha256"] == hashlib.sha256(data.read_bytes()).hexdigest(), \
                "the truth file is not of the data file beside it"
    return check


@case(OUT)
def simulate_pair_names_its_data(d, ctx):
    work(d)
    return simulate("-o", "x.csv", expect="ok", check=_pair_whole(d))


@case(OUT)
def simulate_interrupted_between_the_renames(d, ctx):
    """Ctrl-C between the renames of the pair (an old pair there): the pair stays whole, then exit 130."""
    work(d)
    proc = ctx.cli(["simulate", "-m", "trijoint_900h", "--machine-seed", "3", "-o", "x.csv"], cwd=d)
    assert proc.returncode == 0, proc.stderr
    return simulate("-o", "x.csv", expect="interrupt_whole", env={"MECHCAL_TEST_INTERRUPT_AT": "renaming"},
                    check=_pair_whole(d))


# =========================================================================== 11. schedulers
H = "11-scheduler"


class FakeServer:
    """A TCP listener on 127.0.0.1 that is no Dask scheduler; it stops by itself after ``life`` s."""

    def __init__(self, mode: str, life: float = 60.0):
        import socket

        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(8)
        self.sock.settimeout(0.5)
        self.port = self.sock.getsockname()[1]
        self.mode, self.stop_at, self.conns = mode, time.monotonic() + life, []
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self):
        while time.monotonic() < self.stop_at:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                continue
            self.conns.append(conn)
            try:
                if self.mode == "garbage":
                    conn.sendall(b"SSH-2.0-OpenSSH_9.0\r\n" + b"\xff" * 4096)
                elif self.mode == "huge_length":
                    conn.sendall((1 << 62).to_bytes(8, "little"))
                elif self.mode == "closes":
                    conn.close()
            except OSError:
                pass
        self.close()

    def close(self):
        for c in self.conns:
            c.close()
        self.sock.close()


def scheduler_case(name, mode=None, address=None, needles=()):
    def setup(d, ctx):
        study(d)
        addr = address
        if mode is not None:
            server = FakeServer(mode)
            ctx.cleanups.append(server.close)
            addr = f"tcp://127.0.0.1:{server.port}"
        return Spec(["study", "study.yaml", "--scheduler", addr, "-q"], ["--scheduler", *needles],
                    timeout=45, max_seconds=25)
    add(H, name, setup)


scheduler_case("listener_that_never_speaks", "silent", needles=[re.compile(r"does not answer.*3 s")])
scheduler_case("server_that_speaks_first", "garbage", needles=[re.compile(r"Dask")])
scheduler_case("server_that_announces_4_exabytes", "huge_length", needles=[re.compile(r"Dask")])
scheduler_case("server_that_closes_at_once", "closes", needles=[re.compile(r"does not answer|Dask")])
for _scheme in ("http", "inproc", "ucx", "tls", "ws"):
    scheduler_case(f"{_scheme}_address", address=f"{_scheme}://127.0.0.1:8786",
                   needles=[f"{_scheme}://", "tcp://"])


# =========================================================================== 12. tampered results
T = "12-tampered-results"


def tampered(d, ctx, fn, keep_csv=False) -> Path:
    """Results whose results.nc ``fn(h5py.File)`` edited; parameters.csv removed (it would tell)."""
    import h5py

    res = with_results(d, ctx)
    with h5py.File(res / "results.nc", "r+") as h5:
        fn(h5)
    if not keep_csv:
        (res / "parameters.csv").unlink()
    return res


def _replace(h5, name, values):
    attrs = dict(h5[name].attrs)
    del h5[name]
    h5[name] = values
    for k, v in attrs.items():
        if k not in ("DIMENSION_LIST", "REFERENCE_LIST"):
            try:
                h5[name].attrs[k] = v
            except (TypeError, ValueError):
                pass


def _d_changed(h5):
    h5["d"][6] += 0.5


def _dummy_v_estimated(h5):
    h5["v_estimated"] = np.zeros(3)
    _d_changed(h5)


def _no_calibration_inputs(h5):
    del h5["calibration_inputs"]
    _d_changed(h5)


def _covariance(fn):
    def edit(h5):
        c = np.array(h5["covariance"][...])
        _replace(h5, "covariance", fn(c, np.array(h5["std_error"][...])))
    return edit


def _indefinite(c, se):
    out = np.diag(se ** 2)
    out[6, 7] = out[7, 6] = 10 * se[6] * se[7]        # a correlation of 10: no covariance
    return out


for _name, _fn, _needles in (
        ("dummy_v_estimated_and_d_changed", _dummy_v_estimated, ["results.nc", "reproduce"]),
        ("calibration_inputs_deleted_and_d_changed", _no_calibration_inputs,
         ["results.nc", "calibration_inputs"]),
        ("d_changed", _d_changed, ["results.nc", "reproduce"]),
        ("residual_doubled", lambda h5: h5["residual"].__setitem__(..., 2 * h5["residual"][...]),
         ["results.nc", "reproduce"]),
        ("covariance_nan", _covariance(lambda c, se: np.full_like(c, np.nan)), ["covariance", "finite"]),
        ("covariance_negative", _covariance(lambda c, se: -np.abs(c)), ["covariance"]),
        ("covariance_integer", _covariance(lambda c, se: c.astype(np.int64)), ["covariance", "int64"]),
        ("covariance_asymmetric", _covariance(lambda c, se: c + np.triu(np.abs(c), 1)), ["covariance",
         "symmetric"]),
        ("covariance_indefinite", _covariance(_indefinite), ["covariance", "positive semi-definite"]),
        ("covariance_wrong_shape", _covariance(lambda c, se: c[:3, :3]), ["covariance", "shape"]),
        ("std_error_negative", lambda h5: h5["std_error"].__setitem__(0, -1.0), ["std_error"]),
        ("calibrated_flag_2", lambda h5: h5["calibrated"].__setitem__(0, 2), ["calibrated"]),
):
    def _setup(d, ctx, fn=_fn, needles=_needles):
        tampered(d, ctx, fn)
        return command("res", "out.csv", *needles)
    add(T, _name, _setup)


@case(T)
def export_of_results_with_a_nan_covariance(d, ctx):
    tampered(d, ctx, _covariance(lambda c, se: np.full_like(c, np.nan)))
    return export("design", "x.yaml", "covariance")


def _record_edit(fn, needle):
    """A study whose first record ``fn`` edits: run again, the case is recomputed (a warning names the
    record) and study.nc holds what the case computes, not the edit."""
    def setup(d, ctx):
        records = with_study_records(d, ctx)
        reference = _study_value(STUDY_RUN.get(ctx))
        rec = json.loads(records[0].read_text())
        text = fn(rec)
        records[0].write_text(text if isinstance(text, str) else json.dumps(text))

        def check(o):
            lines = o.proc.stderr.splitlines()
            assert len(lines) == 1 and lines[0].startswith(WARNING) and records[0].name in lines[0] \
                and needle in lines[0], o.proc.stderr
            assert np.array_equal(_study_value(d), reference), "study.nc holds an edited record's value"
        return run_study(expect="ok", check=check)
    return setup


def _edited_metric(rec):
    rec["metrics"]["sigma_hat"] = 123.0
    return rec


for _name, _fn, _needle in (
        ("study_record_metric_edited", _edited_metric, "seal"),
        ("study_record_without_run_time", lambda r: {k: v for k, v in r.items() if k != "run_time"}, "seal"),
        ("study_record_metrics_a_word", lambda r: {**r, "metrics": "abc"}, "seal"),
        ("study_record_truncated", lambda r: json.dumps(r)[:40], "JSON"),
        ("study_record_other_metric", lambda r: {**r, "metrics": {"validation_rms": 1.0}}, "seal"),
):
    add(T, _name, _record_edit(_fn, _needle))


@case(T)
def study_record_resealed_with_a_missing_field(d, ctx):
    """A record whose seal was made again after a field was removed: its fields are still checked."""
    def fn(rec):
        from mechcal.study.records import seal

        body = {k: v for k, v in rec.items() if k not in ("run_time", "record_sha256")}
        return seal(body)
    return _record_edit(fn, "run_time")(d, ctx)


# =========================================================================== 13. resource bounds
B = "13-resource-bounds"


@case(B)
def results_nc_is_a_fifo_command(d, ctx):
    res = with_results(d, ctx)
    (res / "results.nc").unlink()
    os.mkfifo(res / "results.nc")
    return command("res", "out.csv", "results.nc", "not a regular file", timeout=30, max_seconds=20)


@case(B)
def results_nc_is_a_fifo_export(d, ctx):
    res = with_results(d, ctx)
    (res / "results.nc").unlink()
    os.mkfifo(res / "results.nc")
    return export("design", "x.yaml", "results.nc", "not a regular file", timeout=30, max_seconds=20)


@case(B)
def results_nc_links_to_dev_zero(d, ctx):
    res = with_results(d, ctx)
    (res / "results.nc").unlink()
    (res / "results.nc").symlink_to("/dev/zero")
    return command("res", "out.csv", "results.nc", "not a regular file", timeout=30, max_seconds=20)


@case(B)
def parameters_csv_is_a_fifo(d, ctx):
    res = with_results(d, ctx)
    (res / "parameters.csv").unlink()
    os.mkfifo(res / "parameters.csv")
    return command("res", "out.csv", "parameters.csv", "not a regular file", timeout=30, max_seconds=20)


@case(B)
def targets_file_is_a_fifo(d, ctx):
    with_results(d, ctx)
    (d / "targets.csv").unlink()
    os.mkfifo(d / "targets.csv")
    return command("res", "out.csv", "targets.csv", "not a regular file", timeout=30, max_seconds=20)


@case(B)
def design_file_is_a_fifo(d, ctx):
    with_design(d)
    (d / "design.yaml").unlink()
    os.mkfifo(d / "design.yaml")
    return validate("design.yaml", "not a regular file", timeout=30, max_seconds=20)


@case(B)
def results_nc_sparse_3_gib(d, ctx):
    """A results.nc of 3 GiB (sparse): refused by its size, not read."""
    res = d / "res"
    res.mkdir(parents=True)
    with open(res / "results.nc", "wb") as fh:
        fh.truncate(3 * 2**30)
    work(d)
    write(d / "targets.csv", TARGETS)
    return command("res", "out.csv", "results.nc", re.compile(r"3 GiB.*2 GiB"), timeout=30, max_seconds=20)


@case(B)
def study_record_is_a_fifo(d, ctx):
    records = with_study_records(d, ctx)
    records[0].unlink()
    os.mkfifo(records[0])

    def check(o):
        assert any(records[0].name in x for x in o.proc.stderr.splitlines()), o.proc.stderr
    return run_study(expect="ok", check=check, timeout=60, max_seconds=45)


for _name, _edit, _needles in (
        ("study_validation_grid_1e4_by_1e4",
         ("  noise: 2um\n", "  noise: 2um\n  validation: {targets: grid, nx: 10000, ny: 10000}\n"),
         ["simulate.validation", "at most 1000000"]),
        ("study_lines_1e4_by_1e6", ("  targets: pin_plate\n", "  targets: lines\n  lines_h: 10000\n"
                                    "  line_points: 1000000\n"), ["simulate", "at most 1000000"]),
        ("study_axis_of_huge_grids",
         ("  simulate.noise: [1um, 2um]\n", "  grid:\n    zip: {simulate.targets: [grid, grid], simulate.nx: "
          "[10, 10000], simulate.ny: [10, 10000]}\n"), ["axes.grid", "label 1", "at most 1000000"]),
):
    def _setup(d, ctx, edit=_edit, needles=_needles):
        study(d, edit)
        return run_study("study.yaml", *needles, timeout=30, max_seconds=20)
    add(B, _name, _setup)


for _name, _args, _needles in (
        ("simulate_random_1e7_targets", ("--targets", "random", "--n", "10000000"), ["at most 1000000"]),
        ("simulate_lines_1_3e6", ("--targets", "lines", "--lines-h", "10", "--line-points", "100000"),
         ["at most 1000000"]),
):
    add(B, _name, lambda d, ctx, a=_args, n=_needles: (work(d), simulate(
        *a, "-o", "x.csv", needles=["--targets", *n], timeout=20, max_seconds=10))[1])

for _name, _expr, _expect in (("power_tower_of_integers", "((((2**64)**64)**64)**64)**64", "error"),
                              ("power_tower_of_floats", "((((2.0**64)**64)**64)**64)**64", "error"),
                              ("power_tower_of_integers_minus_itself",
                               "((((2**64)**64)**64)**64)**64 - ((((2**64)**64)**64)**64)**64", "ok"),
                              ("power_tower_of_a_fraction", "((((1/3)**64)**64)**64)**64", "ok")):
    def _setup(d, ctx, expr=_expr, expect=_expect):
        """A tower of exact powers: refused (beyond floating point) or taken, within seconds either way."""
        with_mechanism(d, term(expr))
        if expect == "error":
            return validate("mech.yaml", "intermediates.a", re.compile(r"floating-point range"), timeout=40,
                            max_seconds=20)
        return validate("mech.yaml", expect="ok", timeout=180)     # (the model's code is generated)
    add(B, _name, _setup)


@case(B)
def export_spacing_1e_300(d, ctx):
    with_results(d, ctx)
    return export("table", "t.csv", "--spacing", "at most 2000000", extra=("--spacing", "1e-300"),
                  timeout=30, max_seconds=20)


@case(B)
def export_nodes_1e23(d, ctx):
    with_results(d, ctx)
    return export("table", "t.csv", "--nodes", "at most 2000000",
                  extra=("--nodes", "100000000000000000000000"), timeout=30, max_seconds=20)


@case(B)
def data_file_name_251_characters_run(d, ctx):
    """A data file whose name is near the system's limit: its truth file name would not fit; fine."""
    name = "c" * 247 + ".csv"
    work(d, ("calibration: calibration.csv", f"calibration: {name}"))
    shutil.move(d / "calibration.csv", d / name)

    def check(o):
        assert (d / "out" / "results.nc").is_file()
    return Spec(["run", "pipeline.yaml", "--output", "out", "--no-report"], expect="ok", check=check)


@case(B)
def study_file_name_250_characters(d, ctx):
    """Its output's work folder (``<study>.nc.work``) would be longer than a name may be: said first."""
    study(d)
    name = "s" * 250 + ".yaml"
    shutil.move(d / "study.yaml", d / name)
    return Spec(["study", name, "--in-process", "-q"], ["at most 255", re.compile(r"\.nc")])


@case(B)
def simulate_output_name_250_characters(d, ctx):
    work(d)
    name = "x" * 246 + ".csv"
    return simulate("-o", name, needles=[".truth.yaml", re.compile(r"at most 255")])


# =========================================================================== 14. studies
ST = "14-studies"
for _name, _axis, _needles in (
        ("noise_negative", "simulate.noise: [1um, -2um]", ["'-2um'", ">= 0"]),
        ("sigma_nan", "weights.sigma.xV: [0.002, .nan]", ["weights.sigma.xV", "nan"]),
        ("nominal_nan", "design.nominal.l3: [1200.0, .nan]", ["nominal.l3", "finite"]),
        ("assembly_mode_0", "mechanism.options.assembly_mode: [1, 0]", ["assembly_mode", "0"]),
        ("assembly_mode_true", "mechanism.options.assembly_mode: [1, true]", ["assembly_mode", "true"]),
        ("unknown_free_parameter", "parameters.free: [all, [l3, l9]]", ["parameters.free", "'l9'"]),
        ("encoder_noise_word", "simulate.encoder_noise: [0, abc]", ["encoder_noise", "'abc'"]),
        ("encoder_noise_of_an_angle", "simulate.encoder_noise: [0, 5urad]", ["encoder_noise", "urad"]),
        ("targets_not_a_csv", "simulate.targets: [pin_plate, base.yaml]", ["base.yaml", "column"]),
        ("targets_missing_file", "simulate.targets: [pin_plate, none.csv]", ["none.csv", "not found"]),
        ("drive_pitch_1e_300", "simulate.unmodelled: [null, {drive_error: 1um, drive_pitch: 1e-300mm}]",
         ["drive_pitch", "at least 1 um"]),
        ("unmodelled_amplitude_negative", "simulate.unmodelled: [null, {guide_bow: -1um}]",
         ["guide_bow", ">= 0"]),
        ("loss_scale_1e_300", "solver.loss_scale: [1e-300]", ["loss_scale", ">= 0.1"]),
        ("gauge_holding_everything", "gauge: [{hold: [x1P2, y1P2, x1P5, y1P5, beta2, beta5, l3, l4, x4V, "
         "y4V]}]", ["gauge.hold", "every free parameter"]),
):
    def _setup(d, ctx, axis=_axis, needles=_needles):
        study(d, ("  simulate.noise: [1um, 2um]\n", f"  {axis}\n"))

        def check(o):
            assert not (d / "study.nc.work").exists(), "cases ran before the error"
        return run_study("study.yaml", "axes.", *needles, check=check, timeout=60, max_seconds=40)
    add(ST, _name, _setup)

for _name, _edit, _needles in (
        ("base_encoder_noise_word", ("  noise: 2um\n", "  noise: 2um\n  encoder_noise: abc\n"),
         ["encoder_noise", "'abc'"]),
        ("base_validation_noise_negative", ("  noise: 2um\n", "  noise: 2um\n  validation: {targets: grid, "
                                            "nx: 5, ny: 5, noise: -1um}\n"), ["noise", "-1um"]),
        ("base_targets_not_a_csv", ("  targets: pin_plate\n", "  targets: base.yaml\n"), ["base.yaml"]),
):
    def _setup(d, ctx, edit=_edit, needles=_needles):
        study(d, edit)
        return run_study("study.yaml", *needles, timeout=60, max_seconds=40)
    add(ST, _name, _setup)


@case(ST)
def good_study_runs(d, ctx):
    """The checks of every axis value do not refuse a good study."""
    study(d)

    def check(o):
        assert (d / "study.nc").is_file()
        assert list(_study_value(d)) == list(_study_value(STUDY_RUN.get(ctx)))
    return run_study(expect="ok", check=check)


@case(ST)
def local_cluster_leaves_no_scratch(d, ctx):
    """On Dask's LocalCluster the workers' scratch folder (lock files) goes with the study."""
    pytest.importorskip("distributed")
    study(d, ("  simulate.noise: [1um, 2um]\n", "  simulate.noise: [1um]\n"))
    tmp = d / "tmp"
    tmp.mkdir()

    def check(o):
        left = sorted(p.name for p in tmp.rglob("*"))
        assert not left, f"left in the temporary folder: {left}"
    return Spec(["study", "study.yaml", "--workers", "1", "-q"], expect="ok", check=check,
                env={"TMPDIR": str(tmp)}, timeout=120)


# =========================================================================== running the cases
CASES = {c.key: c for cases in CATEGORY.values() for c in cases}
#: Environment variable naming a file to write each case's time, exit status and stderr to.
DUMP = "MECHCAL_HOSTILE_DUMP"


def snapshot(folder: Path) -> dict:
    """Every entry below ``folder``: its type, mode and (for files) content hash; FIFOs are not opened."""
    out = {}
    for root, dirs, files in os.walk(folder):
        for name in dirs + files:
            p = Path(root) / name
            st = os.lstat(p)
            rel = str(p.relative_to(folder))
            if stat.S_ISLNK(st.st_mode):
                out[rel] = ("link", os.readlink(p))
            elif stat.S_ISDIR(st.st_mode):
                out[rel] = ("dir", stat.S_IMODE(st.st_mode))
            elif stat.S_ISREG(st.st_mode):
                if os.access(p, os.R_OK):
                    h = hashlib.sha256()
                    with open(p, "rb") as fh:
                        for block in iter(lambda: fh.read(1 << 20), b""):
                            h.update(block)
                    out[rel] = ("file", stat.S_IMODE(st.st_mode), h.hexdigest())
                else:
                    out[rel] = ("file", stat.S_IMODE(st.st_mode), st.st_size, st.st_mtime_ns)
            else:
                out[rel] = ("other", st.st_mode)
    return out


@dataclass
class Outcome:
    case: Case
    d: Path
    spec: Spec | None = None
    proc: subprocess.CompletedProcess | None = None
    timed_out: str = ""             # why it was stopped
    seconds: float = 0.0            # its own time (wall-clock time less its waits for a busy CPU)
    wall: float = 0.0
    before: dict | None = None
    after: dict | None = None
    setup_error: str | None = None


class Context:
    def __init__(self, base: Path, env: dict, runner):
        self.base, self.env, self.runner = base, env, runner
        self.cleanups = []

    def cli(self, args, cwd, env=None, timeout=120):
        """``python -m mechcal.cli ARGS`` (tests/_forkcli.py): ``timeout`` and the result's ``own`` are
        seconds of the command's own time (wall-clock time less its waits for a busy CPU)."""
        return self.runner.run(args, cwd=cwd, env={**self.env, **(env or {})}, timeout=timeout,
                               errors="replace")


def execute(c: Case, ctx: Context) -> Outcome:
    d = ctx.base / c.key
    o = Outcome(c, d)
    try:
        o.spec = spec = c.setup(d, ctx)
        if spec.skip:
            return o
        o.before = snapshot(d)
        t0 = time.monotonic()
        try:
            o.proc = ctx.cli(spec.args, cwd=spec.cwd or d, env=spec.env, timeout=spec.timeout)
            o.seconds = o.proc.own
        except subprocess.TimeoutExpired as exc:
            o.timed_out = str(exc)
        o.wall = time.monotonic() - t0
        o.after = snapshot(d)
    except Exception:
        o.setup_error = traceback.format_exc()
    return o


@pytest.fixture(scope="module")
def outcomes(request, tmp_path_factory, cli_env, cli_runner):
    """Run every selected case's subprocess, in parallel, before the first case checks its own."""
    keys = [item.callspec.params["key"] for item in request.session.items
            if getattr(item, "originalname", None) == "test_hostile" and hasattr(item, "callspec")]
    selected = [CASES[k] for k in dict.fromkeys(keys)]
    ctx = Context(tmp_path_factory.mktemp("hostile"), dict(cli_env), cli_runner)
    # Generate the code that many cases need once, before many processes would each generate it:
    # the Trijoint and the variants that a failed fit tries as likely causes (its other assembly
    # mode, ...), all made by one validate of data with swapped columns.  A few cases (the quick
    # subset): the Trijoint's alone (a plain validate); a case that needs a variant makes it.
    workers = (os.cpu_count() or 2) + 1
    warm = ctx.base / "warm-up"
    work(warm)
    many = len(selected) > 4 * workers
    if many:
        _swap_header(warm)
    proc = ctx.cli(["validate", "pipeline.yaml"], cwd=warm)
    assert proc.returncode == (2 if many else 0) and (not many or "swapped" in proc.stderr), proc.stderr
    results = {}
    with concurrent.futures.ThreadPoolExecutor(workers) as pool:
        if any(c.category == K for c in selected):
            pool.submit(REFERENCE.get, ctx)
        order = sorted(selected, key=lambda c: (not c.heavy, c.category == K))
        futures = {pool.submit(execute, c, ctx): c.key for c in order}
        for fut in concurrent.futures.as_completed(futures):
            results[futures[fut]] = fut.result()
    if os.environ.get(DUMP):
        with open(os.environ[DUMP], "w", encoding="utf-8") as fh:
            for k, o in sorted(results.items(), key=lambda kv: -kv[1].seconds):
                rc = "hang" if o.timed_out else "skip" if o.proc is None else o.proc.returncode
                err = "" if o.proc is None else " | ".join(o.proc.stderr.splitlines())[:1500]
                cpu = o.proc.cpu if o.proc is not None else 0.0
                fh.write(f"{o.seconds:6.2f}s ({o.wall:6.2f}s wall, {cpu:6.2f}s CPU)  exit {rc}  {k}\n"
                         f"        {err}\n")
    yield results
    for fn in ctx.cleanups:
        fn()


def _needle_ok(needle, msg):
    return needle.search(msg) is not None if isinstance(needle, re.Pattern) else needle in msg


def _describe(o: Outcome) -> str:
    p = o.proc
    return (f"exit status {p.returncode} after {o.seconds:.1f}s (own time; {o.wall:.1f}s wall)\n"
            f"--- stdout ---\n{p.stdout[:3000]}\n--- stderr ---\n{p.stderr[:3000]}")


def check_nothing_written(o: Outcome):
    assert o.after == o.before, "files were written or changed: " + ", ".join(
        sorted(k for k in set(o.before) | set(o.after) if o.before.get(k) != o.after.get(k))[:10])
    if o.spec.outdir is not None:
        assert not o.spec.outdir.exists(), f"{o.spec.outdir} was created"


def check_user_error(o: Outcome, report_allowed=False):
    """The one-line error; ``report_allowed``: stdout may hold a check's report (plugins --check)."""
    p = o.proc
    everything = p.stdout + p.stderr
    assert "Traceback" not in everything, _describe(o)
    assert p.returncode == 2, _describe(o)
    lines = p.stderr.splitlines()
    assert len(lines) == 1, f"expected one line on stderr, got {len(lines)}:\n{_describe(o)}"
    assert lines[0].startswith(PREFIX), _describe(o)
    if not report_allowed:
        assert p.stdout == "", _describe(o)
    missing = [n.pattern if isinstance(n, re.Pattern) else n for n in o.spec.needles
               if not _needle_ok(n, lines[0])]
    assert not missing, f"message lacks {missing}: {lines[0][:2000]}"
    check_nothing_written(o)


def check_good(o: Outcome):
    p = o.proc
    assert "Traceback" not in p.stdout + p.stderr, _describe(o)
    assert p.returncode == 0, _describe(o)
    other = [x for x in p.stderr.splitlines() if not x.startswith(WARNING)]
    assert not other, f"stderr lines that are not warnings:\n{_describe(o)}"


def check_interrupt(o: Outcome):
    p = o.proc
    assert "Traceback" not in p.stdout + p.stderr, _describe(o)
    assert p.returncode == 130, _describe(o)
    assert p.stderr.splitlines() == [INTERRUPTED], _describe(o)
    assert p.stdout == "", _describe(o)
    check_nothing_written(o)


#: The quick subset (``-m "not slow"``) has the first case of every category; the others are marked slow.
QUICK = {cases[0].key for cases in CATEGORY.values() if cases}


@pytest.mark.parametrize("key", [k if k in QUICK else pytest.param(k, marks=pytest.mark.slow) for k in CASES])
def test_hostile(key, outcomes):
    o = outcomes[key]
    if o.setup_error:
        pytest.fail(f"set-up of the case failed:\n{o.setup_error}")
    spec = o.spec
    if spec.skip:
        pytest.skip(spec.skip)
    assert not o.timed_out, f"a hang: {o.timed_out}"
    if spec.max_seconds is not None:
        assert o.seconds <= spec.max_seconds, f"took {o.seconds:.1f} s, not refused quickly\n{_describe(o)}"
    if spec.expect == "error":
        check_user_error(o)
    elif spec.expect == "ok":
        check_good(o)
    elif spec.expect == "interrupt":
        check_interrupt(o)
    elif spec.expect == "interrupt_whole":      # interrupted after a pair was written whole: check says
        p = o.proc
        assert p.returncode == 130 and p.stderr.splitlines() == [INTERRUPTED] and p.stdout == "", _describe(o)
    elif spec.expect == "error_or_warning":
        assert o.proc.returncode in (0, 2), _describe(o)
        if o.proc.returncode == 2:
            check_user_error(o)
        else:
            check_good(o)
            assert any(x.startswith(WARNING) for x in o.proc.stderr.splitlines()), \
                f"accepted without a warning:\n{_describe(o)}"
    elif spec.expect == "plugin":
        assert o.proc.returncode in (0, 2), _describe(o)
        if o.proc.returncode == 2:
            check_user_error(o, report_allowed=True)
        else:
            check_good(o)
            name = o.case.name
            assert any(x.startswith(WARNING) and name in x for x in o.proc.stderr.splitlines()), \
                f"exit 0 without a warning naming plugin {name!r}:\n{_describe(o)}"
            assert o.proc.stdout.strip(), "exit 0 and nothing done"
            check_nothing_written(o)
    else:
        raise AssertionError(spec.expect)
    if spec.check is not None:
        spec.check(o)


def test_count_per_category():
    """``pytest -s -k count``: the number of cases in each category."""
    width = max(map(len, CATEGORY))
    print()
    print(f"{'category':<{width}}  cases")
    for name, cases in CATEGORY.items():
        print(f"{name:<{width}}  {len(cases):5d}")
    total = sum(map(len, CATEGORY.values()))
    print(f"{'total':<{width}}  {total:5d}")
    assert total >= 150
    assert all(CATEGORY.values())
