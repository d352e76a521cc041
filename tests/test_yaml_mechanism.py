"""Mechanisms written in YAML (mechcal.mechanisms.yaml_mechanism).

* examples/trijoint_900h_symbolic.yaml is the Trijoint 900H: f, the three
  Jacobians and the forward kinematics equal the built-in plugin's on the 99
  pins (1e-12 relative), its inverse kinematics (Newton from the file's start
  values) and simulation equal the built-in's closed form, and a calibration
  on the built-in's simulated data gives the same d (1e-9) and standard errors
  (1e-8).
* The Jacobians of a YAML mechanism using every whitelisted function agree
  with Richardson-extrapolated central differences to 1e-7 relative.
* Bad files are one-line UserErrors naming the file, the key and the
  construct (with line and column); nothing in an expression is ever run.
* A warm start loads the generated code from the cache without importing sympy.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import uuid
from pathlib import Path

import numpy as np
import pytest

import mechcal
from mechcal.errors import UserError
from mechcal.mechanisms import symbolic
from mechcal.mechanisms.yaml_mechanism import (
    load_symbolic_mechanism,
    read_mechanism_file,
    symbolic_mechanism_class,
)
from mechcal.testing import richardson

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "examples" / "trijoint_900h_symbolic.yaml"

SLIDER = """\
name: slider
description: a carriage on a tilted guide
units: {length: mm, angle: rad}
parameters:
  x0: {value: 10.0, kind: length}
  y0: {value: -5.0, kind: length}
  phi: {value: 0.1, kind: angle}
inputs: {s: length}
outputs: {x: length, y: length}
intermediates:
  cx: cos(phi)
constraints:
  x: x - (x0 + s*cx)
  y: y - (y0 + s*sin(phi))
"""


def write(tmp_path, text, name="mech.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def slider_with(y_expr):
    """The slider with the y constraint replaced by ``y_expr`` (YAML text after 'y: ')."""
    return SLIDER.replace("  y: y - (y0 + s*sin(phi))", f"  y: {y_expr}")


def rejected(tmp_path, text) -> str:
    with pytest.raises(UserError) as info:
        load_symbolic_mechanism(write(tmp_path, text))
    msg = str(info.value)
    assert "\n" not in msg, msg
    assert "mech.yaml" in msg, msg
    return msg


@pytest.fixture(scope="module")
def yaml_trijoint(mechcal_cache_dir):
    return load_symbolic_mechanism(EXAMPLE)


# --------------------------------------------------------------------------- the Trijoint 900H
def test_trijoint_shape_and_metadata(yaml_trijoint, trijoint):
    y, b = yaml_trijoint, trijoint
    assert y.name == "trijoint_yaml"
    for attr in ("parameter_names", "parameter_kinds", "input_names", "input_kinds", "output_names",
                 "output_kinds", "constraint_names", "constraint_kinds", "parameter_units"):
        assert getattr(y, attr) == getattr(b, attr), attr
    assert y.explicit and b.explicit
    np.testing.assert_array_equal(y.nominal, b.nominal)
    assert y.design.extras["pin_plate"] == b.design.extras["pin_plate"]


@pytest.mark.parametrize("which", ["nominal", "perturbed"])
def test_trijoint_f_and_jacobians_equal_builtin(yaml_trijoint, trijoint, plate, which):
    from conftest import perturbed_design

    d = trijoint.nominal if which == "nominal" else perturbed_design(trijoint, seed=3)
    S = trijoint.inverse(d, plate)
    V = plate + 0.01          # off the model: f is not zero
    for a, b in zip(yaml_trijoint.derivatives(d, S, V), trijoint.derivatives(d, S, V)):
        assert a.shape == b.shape
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * np.abs(b).max())
    f, J = yaml_trijoint.f_and_df_dd(d, S, V)
    np.testing.assert_allclose(J, trijoint.df_dd(d, S, V), rtol=1e-12, atol=1e-12 * np.abs(J).max())
    np.testing.assert_allclose(yaml_trijoint.forward(d, S), trijoint.forward(d, S), rtol=1e-12)


def test_trijoint_inverse_domain_and_simulation(yaml_trijoint, trijoint, plate):
    d = trijoint.nominal
    np.testing.assert_allclose(yaml_trijoint.inverse(d, plate), trijoint.inverse(d, plate), atol=1e-9)
    # The domain bounds are the built-in's: the same poses are out, by row.
    S = trijoint.inverse(d, plate[:5])
    S[2] = [0.0, 3000.0]              # carriages too far apart: arccos argument beyond 1
    with pytest.raises(mechcal.DomainError) as got:
        yaml_trijoint.f(d, S, plate[:5])
    assert got.value.poses == (2,)
    # The file's pin plate and manufacturing errors reach the simulator.
    sim_y = mechcal.simulate(yaml_trijoint, plate, noise=0.002, machine_seed=4, seed=5)
    sim_b = mechcal.simulate(trijoint, plate, noise=0.002, machine_seed=4, seed=5)
    np.testing.assert_array_equal(sim_y.d_true, sim_b.d_true)
    np.testing.assert_allclose(sim_y.data.S, sim_b.data.S, atol=1e-9)
    np.testing.assert_array_equal(sim_y.data.V, sim_b.data.V)


def test_trijoint_same_calibration(yaml_trijoint, trijoint, plate):
    sim = mechcal.simulate(trijoint, plate, noise=0.002, machine_seed=7, seed=8)
    rb = mechcal.calibrate(trijoint, sim.data)
    ry = mechcal.calibrate(yaml_trijoint, sim.data)
    assert ry.success and rb.success and ry.rank == rb.rank == 10
    np.testing.assert_allclose(ry.d, rb.d, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(ry.std_error, rb.std_error, rtol=1e-8)
    np.testing.assert_allclose(ry.residual, rb.residual, rtol=1e-6, atol=1e-12)
    # ... and a real calibration: from errors of up to 1 mm down to the 2 um noise.
    assert np.abs(sim.data.V - trijoint.forward(trijoint.nominal, sim.data.S)).max() > 0.1
    assert np.sqrt(np.mean(ry.residual**2)) < 0.003


# --------------------------------------------------------------------------- finite differences
ALL_FUNCTIONS = """\
name: every_function
units: {length: mm, angle: rad}
parameters:
  a: {value: 100.0, kind: length}
  b: {value: 50.0, kind: length}
  k: {value: 5.0, kind: length}
  c: {value: 0.2, kind: angle}
inputs: {t1: angle, t2: length}
outputs: {x: length, y: length, z: angle}
options: {gain: {default: 2, choices: [2, 3]}}
intermediates:
  u: a*cos(t1 + c) + t2*sin(c)
  w: sqrt(u**2 + b**2)
constraints:
  f1: x - u - k*tanh(y/b)
  f2: y*exp(x/(10*a)) - w + log(b/a)*abs(k) + gain*atan2(y, x)
  f3: {expr: z - atan(y/(x + 2*a)) - asin(k/(4*b)) + acos(c/pi) + tan(c)/e + sinh(c) - cosh(c*t1),
       kind: angle}
domain:
  - {expr: k/(4*b), low: -1, high: 1}
"""


def test_jacobians_against_finite_differences(tmp_path):
    mech = load_symbolic_mechanism(write(tmp_path, ALL_FUNCTIONS))
    assert not mech.explicit and mech.constraint_kinds == ("length", "length", "angle")
    rng = np.random.default_rng(0)
    n = 20
    S = np.column_stack([rng.uniform(0.0, 1.0, n), rng.uniform(0.0, 20.0, n)])
    V = np.column_stack([rng.uniform(80, 120, n), rng.uniform(10, 40, n), rng.uniform(-0.5, 0.5, n)])
    d = mech.nominal + np.array([0.3, -0.2, 0.1, 1e-3])
    f, Jd, Js, Jv = mech.derivatives(d, S, V)
    steps = {"length": 1e-2, "angle": 1e-4}
    for analytic, x, kinds, fun in (
            (Jd, d, mech.parameter_kinds, lambda x: mech.f(x, S, V)),
            (Jv, V, mech.output_kinds, lambda x: mech.f(d, S, x)),
            (Js, S, mech.input_kinds, lambda x: mech.f(d, x, V))):
        numeric = np.stack([richardson(fun, x.copy(), j, steps[k]) for j, k in enumerate(kinds)],
                           axis=-1)
        scale = np.abs(analytic).max(axis=(0, 1))
        assert (scale > 0).all()
        rel = np.abs(analytic - numeric).max(axis=(0, 1)) / scale
        assert rel.max() < 1e-7, rel
    # The option's value is part of the model (and of the cache key).
    other = load_symbolic_mechanism(tmp_path / "mech.yaml", {"gain": 3})
    assert symbolic.cache_key(other) != symbolic.cache_key(mech)
    df2 = other.f(d, S, V)[:, 1] - f[:, 1]
    np.testing.assert_allclose(df2, np.arctan2(V[:, 1], V[:, 0]), rtol=1e-9)
    with pytest.raises(UserError, match=r"gain: must be one of 2, 3, got 4"):
        load_symbolic_mechanism(tmp_path / "mech.yaml", {"gain": 4})
    with pytest.raises(UserError, match=r"unknown option 'gian'"):
        load_symbolic_mechanism(tmp_path / "mech.yaml", {"gian": 3})


def test_explicit_forward_derived_from_constraints(tmp_path):
    """Constraints 'output - g(d, s)' without a forward section: forward is g, in closed form."""
    mech = load_symbolic_mechanism(write(tmp_path, SLIDER))
    assert mech.explicit and mech._code.forward is not None
    S = np.array([[0.0], [100.0]])
    d = mech.nominal
    expected = np.column_stack([d[0] + S[:, 0] * np.cos(d[2]), d[1] + S[:, 0] * np.sin(d[2])])
    np.testing.assert_allclose(mech.forward(d, S), expected, rtol=1e-14)
    assert mech.name == "slider" and mech.description == "a carriage on a tilted guide"


def test_separate_design_file(tmp_path):
    design = write(tmp_path, "units: {length: m, angle: rad}\nnominal: {x0: 0.5, y0: 0.0, phi: 0.2}\n",
                   "design.yaml")
    mech = load_symbolic_mechanism(write(tmp_path, SLIDER), design=design)
    np.testing.assert_allclose(mech.nominal, [500.0, 0.0, 0.2])     # converted to the file's mm


# --------------------------------------------------------------------------- rejected
@pytest.mark.parametrize("expr, needles", [
    ("__import__('os')", ["constraints.y", "call of '__import__' is not allowed", "line 14, column 6"]),
    ("os.system('x')", ["constraints.y", "attribute access '.system'"]),
    ("y.real", ["constraints.y", "attribute access '.real'"]),
    ('"lambda: 1"', ["constraints.y", "lambda is not allowed"]),
    ("y - undeclared", ["constraints.y", "name 'undeclared' is not declared", "column 10"]),
    ("y - phii", ["name 'phii' is not declared (did you mean 'phi'?)"]),
    ("eval('1')", ["constraints.y", "call of 'eval' is not allowed"]),
    ("y - atan2(y=1, x=2)", ["constraints.y", "keyword argument 'y=' is not allowed"]),
    ("y - 'abc'", ["constraints.y", "string constant 'abc' is not allowed"]),
    ("y - s[0]", ["constraints.y", "subscript is not allowed"]),
    ("y - (s < 1)", ["constraints.y", "comparison is not allowed"]),
    ("y - sin(1, 2)", ["constraints.y", "sin takes 1 argument, got 2"]),
    ("y - atan2(s)", ["atan2 takes 2 arguments, got 1"]),
    ("y - True", ["boolean constant True is not allowed"]),
    ("y - 2j", ["complex number 2j is not allowed"]),
    ("y - s ^ 2", ["operator ^ is not allowed (use ** for powers)"]),
    ("y - s // 2", ["operator // is not allowed"]),
    ("y - (s if s else 1)", ["conditional expression (if/else) is not allowed"]),
    ("y - (s and 1)", ["boolean operator (and/or) is not allowed"]),
    ("y - sum([s for s in phi])", ["call of 'sum' is not allowed"]),
    ("y - sin(*s)", ["starred argument"]),
    ("y - f'{s}'", ["f-string is not allowed"]),
    ("y - (s := 1)", ["assignment expression (:=) is not allowed"]),
    ("y - sin", ["function 'sin' used as a value"]),
    ("y - 1e999", ["the number 1e999 is not finite"]),
    ("y - 1/0", ["constraints.y", "infinite or undefined"]),
    ("y - sqrt(-1)", ["constraints.y", "not real"]),
])
def test_forbidden_expressions(tmp_path, expr, needles):
    msg = rejected(tmp_path, slider_with(expr))
    for needle in needles:
        assert needle in msg, msg


def test_python_syntax_error_line_and_column(tmp_path):
    text = SLIDER.replace("  cx: cos(phi)", "  cx: x0 +* 2")
    msg = rejected(tmp_path, text)
    # '*' is column 11 of line 11 of the file, column 5 of the expression.
    assert "intermediates.cx: syntax error in expression" in msg, msg
    assert "line 11, column 11; column 5 of the expression" in msg, msg
    # In a literal block the line and column are those of the file, too.
    text = SLIDER.replace("  cx: cos(phi)", "  cx: |\n    (cos(phi)\n       + x0 +* 2)")
    msg = rejected(tmp_path, text)
    assert "line 13, column 14" in msg, msg


def test_yaml_syntax_error_line_and_column(tmp_path):
    msg = rejected(tmp_path, SLIDER.replace("inputs: {s: length}", "inputs: {s: length"))
    assert "not valid YAML at line 9, column 8" in msg, msg     # where the '}' is found missing
    msg = rejected(tmp_path, SLIDER + "pin_plate: !!python/object/apply:os.system ['true']\n")
    assert "not valid YAML at line 15, column 12" in msg and "constructor" in msg, msg


@pytest.mark.parametrize("change, needles", [
    (lambda t: t.replace("  phi: {value", "  x0: {value: 1.0, kind: length}\n  phi: {value"),
     ["parameters.x0", "duplicate key 'x0'", "first at line 5"]),
    (lambda t: t.replace("inputs: {s: length}", "inputs: {s: length, phi: angle}"),
     ["inputs.phi", "duplicate name 'phi': already declared in parameters"]),
    (lambda t: t.replace("  cx: cos(phi)", "  s: cos(phi)"),
     ["intermediates.s", "duplicate name 's': already declared in inputs"]),
    (lambda t: t.split("constraints:")[0], ["required section 'constraints' missing"]),
    (lambda t: t.replace("inputs: {s: length}\n", ""), ["required section 'inputs' missing"]),
    (lambda t: t.replace("kind: angle", "kind: angel"),
     ["parameters.phi.kind", "unknown kind 'angel' (did you mean 'angle'?)", "line 7"]),
    (lambda t: t.replace("{s: length}", "{s: metre}"), ["inputs.s", "unknown kind 'metre'"]),
    (lambda t: t + "constraint: {}\n", ["unknown section 'constraint' (did you mean 'constraints'?)"]),
    (lambda t: t.replace("{value: 0.1, kind: angle}", "{kind: angle}"),
     ["parameters.phi", "'value' missing"]),
    (lambda t: t.replace("0.1, kind: angle", "abc, kind: angle"),
     ["parameters.phi.value", "expected a finite number, got 'abc'"]),
    (lambda t: t.replace("  phi:", "  e:").replace("phi)", "e)"), ["parameters.e", "'e' is reserved"]),
    (lambda t: t.replace("name: slider", "name: my slider"), ["name: expected an identifier"]),
    (lambda t: t.replace("  cx: cos(phi)", "  cx: cy + 1\n  cy: 2"),
     ["intermediates.cx", "'cy' is an intermediate defined at or after this one"]),
    (lambda t: t + "forward:\n  x: x\n  y: s\n", ["forward.x", "uses the output 'x'"]),
    (lambda t: t + "forward:\n  x: s\n", ["forward", "missing y"]),
    (lambda t: t + "domain:\n  - {expr: s, low: 2, high: 1}\n", ["domain.0", "low 2.0 is above high 1.0"]),
    (lambda t: t + "domain:\n  - {expr: s.imag, low: 0}\n", ["domain.0.expr", "attribute access"]),
    (lambda t: t.replace("units: {length: mm, angle: rad}", "units: {length: inch}"),
     ["units.length", "'inch' is not a length unit"]),
])
def test_bad_files(tmp_path, change, needles):
    msg = rejected(tmp_path, change(SLIDER))
    for needle in needles:
        assert needle in msg, msg


def test_nothing_is_evaluated(tmp_path):
    target = Path("/tmp") / f"pwned_{uuid.uuid4().hex}"
    payload = f"__import__('os').system('touch {target}')"
    texts = [
        slider_with(payload),
        SLIDER.replace("  cx: cos(phi)", f"  cx: {payload}"),
        SLIDER + f"domain:\n  - {{expr: \"{payload}\", low: 0}}\n",
        SLIDER + f"forward:\n  x: {payload}\n  y: s\n",
        slider_with(f"(lambda: {payload})()"),
        slider_with(f"[c for c in ()].__class__.__base__.__subclasses__() or {payload}"),
        SLIDER + f"pin_plate: !!python/object/apply:os.system ['touch {target}']\n",
    ]
    for text in texts:
        with pytest.raises(UserError):
            load_symbolic_mechanism(write(tmp_path, text))
        with pytest.raises(UserError):
            read_mechanism_file(tmp_path / "mech.yaml")
    assert not target.exists()


# --------------------------------------------------------------------------- the cache
def test_cache_key_follows_the_expressions(tmp_path, monkeypatch):
    monkeypatch.setenv("MECHCAL_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(symbolic.cache, "_loaded", {})
    a = load_symbolic_mechanism(write(tmp_path, SLIDER, "a.yaml"))
    # Comments, layout and nominal values do not change the generated code: same entry.
    same = SLIDER.replace("10.0", "12.5").replace("x0 + s*cx", "x0+s*cx   ") + "# note\n"
    b = load_symbolic_mechanism(write(tmp_path, same, "b.yaml"))
    assert symbolic.cache_key(a) == symbolic.cache_key(b)
    assert b.nominal[0] == 12.5
    # Another expression is another entry.
    c = load_symbolic_mechanism(write(tmp_path, slider_with("y - (y0 + s*sin(2*phi))"), "c.yaml"))
    assert symbolic.cache_key(c) != symbolic.cache_key(a)
    assert len(list((tmp_path / "cache").glob("slider_*.py"))) == 2
    assert symbolic_mechanism_class(tmp_path / "a.yaml") is type(a)


PROBE = """
import json, sys
from mechcal.mechanisms.yaml_mechanism import load_symbolic_mechanism
m = load_symbolic_mechanism(sys.argv[1])
V = m.forward(m.nominal, [[900.0, 700.0]])
print(json.dumps({"sympy": "sympy" in sys.modules, "V": V.tolist()}))
"""


def test_warm_start_does_not_import_sympy(yaml_trijoint, mechcal_cache_dir, tmp_path):
    # The fixture's entry is there (other tests of the session may have made others of this name);
    # copied to a cache of this test's own (other pytest-xdist workers write to the session's).
    for entry in mechcal_cache_dir.glob("trijoint_yaml_*.py"):
        shutil.copy2(entry, tmp_path / entry.name)
    mechcal_cache_dir = tmp_path
    before = sorted(p.name for p in mechcal_cache_dir.glob("trijoint_yaml_*.py"))
    assert before
    env = {**os.environ, "MECHCAL_CACHE_DIR": str(mechcal_cache_dir)}
    out = subprocess.run([sys.executable, "-c", PROBE, str(EXAMPLE)], env=env, capture_output=True,
                         text=True, check=True)
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got["sympy"] is False
    np.testing.assert_allclose(got["V"], yaml_trijoint.forward(yaml_trijoint.nominal, [[900.0, 700.0]]))
    assert sorted(p.name for p in mechcal_cache_dir.glob("trijoint_yaml_*.py")) == before
