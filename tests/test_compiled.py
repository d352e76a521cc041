"""The loop variant of the generated code, and the numba-compiled evaluator built on it.

The loops run as plain Python everywhere (slow, on a few poses): they compute
what the vectorised numpy functions compute.  Where numba is installed
(``pip install mechcal[fast]``) the compiled evaluator agrees with numpy to
1e-12 relative (max|a - b| <= 1e-12 max|a|) on f and every Jacobian, for the
Trijoint, a YAML mechanism, the serial arm and the URDF arm; without numba
those tests skip and say so.
"""

from __future__ import annotations

import types
from pathlib import Path

import numpy as np
import pytest

import mechcal
from mechcal.errors import UserError
from mechcal.mechanisms.chain_code import helpers
from mechcal.mechanisms.symbolic import compiled
from mechcal.mechanisms.symbolic.compiled import evaluator, loop_functions

REPO = Path(__file__).resolve().parents[1]
HAVE_NUMBA = compiled.numba_available()
needs_numba = pytest.mark.skipif(not HAVE_NUMBA, reason="numba is not installed (pip install mechcal[fast]): "
                                 "the compiled evaluator is not tested here, its loop code is (plain Python)")

CASES = ("trijoint", "yaml", "serial", "urdf")


def build(case):
    if case == "trijoint":
        return mechcal.load_mechanism("trijoint_900h")
    if case == "yaml":
        return mechcal.load_mechanism(symbolic=REPO / "examples" / "trijoint_900h_symbolic.yaml")
    if case == "serial":
        return mechcal.load_mechanism("serial_mdh", measure="pose")
    return mechcal.load_mechanism("urdf", REPO / "examples/urdf_arm/arm6.urdf", base="base_link", tip="tool0")


@pytest.fixture(scope="module", params=CASES)
def case(request, mechcal_cache_dir):
    mech = build(request.param)
    rng = np.random.default_rng(3)
    if request.param in ("trijoint", "yaml"):
        data = mechcal.read_measurements(REPO / "examples/trijoint_900h/calibration.csv", mech)
        S, V = np.asarray(data.S, float)[:7], np.asarray(data.V, float)[:7]
    else:
        S = rng.uniform(-np.pi, np.pi, (7, len(mech.input_names)))
        S[0] = 0.0                         # the rotation vector's small-angle branch
        V = mech.forward_kinematics(mech.nominal, S) + rng.normal(0, 1e-4, (7, len(mech.output_names)))
    d = np.asarray(mech.nominal, float) * (1 + rng.normal(0, 1e-3, len(mech.nominal)))
    return mech, getattr(mech._code, "numpy_module", mech._code), d, S, V


def calls(module):
    out = ["f", "f_dd", "f_dv", "f_ds", "jacobians", "forward"]
    return out + (["_domain_values"] if hasattr(module, "_domain_values") else [])


def agree(got, ref, rtol=1e-12):
    got = got if isinstance(got, tuple) else (got,)
    ref = ref if isinstance(ref, tuple) else (ref,)
    assert len(got) == len(ref)
    for a, b in zip(got, ref):
        assert a.shape == b.shape
        scale = np.max(np.abs(b)) if b.size else 0.0
        assert np.max(np.abs(a - b), initial=0.0) <= rtol * scale, (np.max(np.abs(a - b)), scale)


def arguments(name, d, S, V):
    return (d, S) if name == "forward" else (d, S, V)


def test_loops_as_plain_python_match_numpy(case):
    """The loop code (helpers replaced by their scalar twins) computes what the numpy code does."""
    _, module, d, S, V = case
    loops = loop_functions(module, lambda fn: fn)
    assert set(calls(module)) <= set(loops)
    for name in calls(module):
        agree(loops[name](*arguments(name, d, S, V)), getattr(module, name)(*arguments(name, d, S, V)))


def test_population_loops_as_plain_python_match_numpy(case):
    """The population's loops give, design by design, what the vectorised code gives a population
    ``(p, P, 1)``: outputs ``(P, n, ...)``."""
    _, module, d, S, V = case
    loops = loop_functions(module, lambda fn: fn)
    D = np.stack([d, d * (1 + 1e-3), d * (1 - 2e-3)])
    for name in calls(module):
        got = loops[f"pop_{name}"](*arguments(name, D, S, V))
        agree(got, getattr(module, name)(*arguments(name, D.T[:, :, None], S, V)))
        assert (got if isinstance(got, tuple) else (got,))[0].shape[0] == len(D)
    with pytest.raises(ValueError, match="d: expected"):
        loops["pop_f"](D[:, :-1], S, V)


@pytest.mark.parametrize("u", [0.0, 1e-9, 0.05, 0.0999, 0.1, 0.3, 2.0, 9.0])
def test_scalar_rodrigues_twins(u):
    assert helpers._rod_da__scalar(u) == pytest.approx(float(helpers._rod_da(u)), rel=1e-14, abs=1e-16)
    assert helpers._rod_db__scalar(u) == pytest.approx(float(helpers._rod_db(u)), rel=1e-14, abs=1e-16)


def test_scalar_rotation_vector_twin():
    """Every branch of Shepperd's method: small, general and half-turn rotations."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(5)
    axes = rng.normal(size=(40, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.concatenate([[0.0, 1e-9, 1e-6], rng.uniform(0, np.pi, 30), np.pi - np.logspace(-9, -3, 7)])
    R = Rotation.from_rotvec(axes * angles[:, None]).as_matrix()
    for Rk in np.concatenate([R, [np.diag([1.0, -1, -1]), np.diag([-1.0, 1, -1]), np.diag([-1.0, -1, 1])]]):
        entries = Rk.ravel()
        got = np.array(helpers._rotation_vector__scalar(*entries))
        ref = np.array([float(x) for x in helpers._rotation_vector(*entries)])
        np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12)


@needs_numba
def test_compiled_matches_numpy(case):
    """numba's compiled loops agree with the numpy code to 1e-12 on f and every Jacobian."""
    _, module, d, S, V = case
    fast = evaluator(module, "compiled")
    for name in calls(module):
        args = arguments(name, d, S, V)
        agree(getattr(fast, name)(*args), getattr(module, name)(*args))
    if hasattr(module, "domain"):
        values, low, high = fast.domain(d, S, V)
        agree(values, module.domain(d, S, V)[0])
        assert low is module.DOMAIN_LOW and high is module.DOMAIN_HIGH


@needs_numba
def test_compiled_population_and_layouts(case):
    """A population runs the population's compiled loop and agrees with numpy to 1e-12; non-contiguous,
    integer-free inputs give the same numbers."""
    mech, module, d, S, V = case
    fast = evaluator(module, "compiled")
    pop = np.stack([d, d * (1 + 1e-4), d * (1 - 1e-3)]).T[:, :, None]           # (p, P, 1)
    for name in calls(module):
        args = arguments(name, pop, S, V)
        agree(getattr(fast, name)(*args), getattr(module, name)(*args))
    one = np.ascontiguousarray(pop[:, 1, 0])
    agree(fast.f_dd(pop, S, V)[1][1], fast.f_dd(one, S, V)[1], rtol=0.0)   # one design's loop, bit for bit
    Sf, Vf = np.asfortranarray(S), np.asfortranarray(V)
    agree(fast.jacobians(list(d), Sf, Vf), module.jacobians(d, S, V))


@needs_numba
def test_compiled_fast_path_after_the_first_call(case):
    """Once a function has compiled, the solver's own arrays go straight to the machine code: the same
    numbers as the first (converting) call; other layouts and dtypes are still converted."""
    _, module, d, S, V = case
    fast = evaluator(module, "compiled")
    first = fast.f_dd(list(d), np.asfortranarray(S), V)
    agree(fast.f_dd(np.ascontiguousarray(d), np.ascontiguousarray(S), np.ascontiguousarray(V)), first,
          rtol=0.0)
    agree(fast.f_dd(tuple(d), S.tolist(), V), first, rtol=0.0)
    agree(fast.f_dd(d, np.asfortranarray(S), np.asfortranarray(V)), first, rtol=0.0)


@needs_numba
def test_compiled_shapes_checked(case):
    """Too few columns fail (as numpy's S[:, j] does) instead of reading past the array."""
    _, module, d, S, V = case
    fast = evaluator(module, "compiled")
    with pytest.raises(IndexError, match="S: expected"):
        fast.f_dd(d, S[:, :-1], V)
    with pytest.raises(IndexError, match="V: expected"):
        fast.f_dd(d, S, V[:, :-1])
    with pytest.raises(ValueError, match="d: expected"):
        fast.f_dd(d[:-1], S, V)
    agree(fast.f(d, S, V[:1]), module.f(d, S, V[:1]), rtol=0.0)      # broadcast rows: numpy's


@needs_numba
def test_mechanism_uses_compiled_evaluator(monkeypatch, mechcal_cache_dir):
    monkeypatch.setenv(compiled.ENV, "compiled")
    mech = mechcal.load_mechanism("trijoint_900h")
    assert isinstance(mech._code, compiled.Evaluator)
    data = mechcal.read_measurements(REPO / "examples/trijoint_900h/calibration.csv", mech)
    monkeypatch.setenv(compiled.ENV, "numpy")
    ref = mechcal.load_mechanism("trijoint_900h")
    assert isinstance(ref._code, types.ModuleType)
    for a, b in zip(mech.evaluate(mech.nominal, data.S, data.V), ref.evaluate(ref.nominal, data.S, data.V)):
        agree(a, b)


@needs_numba
def test_code_numba_cannot_compile_falls_back_to_numpy():
    module = types.ModuleType("mechcal_generated_untypable")
    source = ("import numpy\n"
              "def f(d, S, V):\n    return numpy.zeros((S.shape[0], 1)) + d[0]\n"
              "_LOOP_f = 'def _loop_f(d, S, V):\\n    return {1: object()}\\n'\n")
    exec(compile(source, "<untypable>", "exec"), module.__dict__)  # noqa: S102 - test's own text
    fast = evaluator(module, "compiled")
    with pytest.warns(RuntimeWarning, match="cannot compile"):
        out = fast.f(np.array([2.0]), np.zeros((3, 0)), np.zeros((3, 0)))
    np.testing.assert_array_equal(out, np.full((3, 1), 2.0))
    again = fast.f(np.array([1.0]), np.zeros((2, 0)), np.zeros((2, 0)))     # numpy now, no new warning
    np.testing.assert_array_equal(again, np.ones((2, 1)))


@needs_numba
def test_population_loop_numba_cannot_compile_leaves_the_one_design_loop():
    """A population's loop that numba cannot compile: populations on numpy (one warning), one design
    still compiled."""
    module = types.ModuleType("mechcal_generated_untypable_population")
    source = ("import numpy\n"
              "def f(d, S, V):\n"
              "    return numpy.zeros(numpy.broadcast_shapes(numpy.shape(d[0]), (S.shape[0],)) + (1,))"
              " + d[0][..., None]\n"
              "_LOOP_f = ('def _loop_f(d, S, V):\\n    return numpy.zeros((S.shape[0], 1)) + d[0]\\n'\n"
              "           'def _loop_pop_f(d, S, V):\\n    return {1: object()}\\n')\n")
    exec(compile(source, "<untypable population>", "exec"), module.__dict__)  # noqa: S102 - test's own text
    fast = evaluator(module, "compiled")
    pop = np.array([[2.0, 3.0]])                                   # (p, P, 1): two designs of one parameter
    with pytest.warns(RuntimeWarning, match="cannot compile a population's loop.*numpy for populations"):
        out = fast.f(pop[:, :, None], np.zeros((3, 0)), np.zeros((3, 0)))
    np.testing.assert_array_equal(out, np.broadcast_to([[[2.0]], [[3.0]]], (2, 3, 1)))
    assert not fast._failed
    one = fast.f(np.array([4.0]), np.zeros((2, 0)), np.zeros((2, 0)))
    np.testing.assert_array_equal(one, np.full((2, 1), 4.0))


def test_choice(monkeypatch):
    monkeypatch.setenv(compiled.ENV, "numpy")
    assert compiled.choice() == "numpy"
    monkeypatch.setenv(compiled.ENV, "fastest")
    with pytest.raises(UserError, match="MECHCAL_EVALUATOR.*unknown evaluator 'fastest'"):
        compiled.choice()
    monkeypatch.setattr(compiled, "numba_available", lambda: False)
    monkeypatch.setenv(compiled.ENV, "auto")
    assert compiled.choice() == "numpy"                # without numba nothing fails
    monkeypatch.setenv(compiled.ENV, "compiled")
    with pytest.raises(UserError, match=r"needs numba.*mechcal\[fast\]"):
        compiled.choice()
    monkeypatch.delenv(compiled.ENV)
    monkeypatch.setattr(compiled, "numba_available", lambda: True)
    assert compiled.choice() == "numpy"                # the default, numba or not (start-up cost)
    monkeypatch.setenv(compiled.ENV, " Auto ")
    assert compiled.choice() == "compiled"


@pytest.mark.parametrize("value,message", [
    ("fastest", "MECHCAL_EVALUATOR: unknown evaluator 'fastest' (known: auto, numpy, compiled)"),
    ("compiled", "MECHCAL_EVALUATOR=compiled needs numba"),
])
def test_command_line_bad_choice_one_line(tmp_path, cli_env, value, message):
    """A bad choice is the user's error (exit 2, one line), not a rejected plugin."""
    import subprocess
    import sys

    blocked = tmp_path / "blocked" / "numba"           # numba not importable in the child
    blocked.mkdir(parents=True)
    (blocked / "__init__.py").write_text("raise ImportError('numba blocked by the test')\n")
    env = {**cli_env, "MECHCAL_EVALUATOR": value, "PYTHONPATH": str(blocked.parent)}
    pipeline = REPO / "examples/trijoint_900h/pipeline.yaml"
    command = [sys.executable, "-m", "mechcal.cli", "run", str(pipeline), "-o", str(tmp_path / "out")]
    out = subprocess.run(command, env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 2, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and "rejected" not in lines[0], out.stderr
    assert not (tmp_path / "out").exists()
