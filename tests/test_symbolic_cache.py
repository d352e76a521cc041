"""The generated-code cache: a warm start derives nothing and does not import sympy."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

PROBE = """
import json, sys, time
t = time.perf_counter()
import mechcal
m = mechcal.load_mechanism("trijoint_900h")
print(json.dumps({"sympy": "sympy" in sys.modules, "seconds": time.perf_counter() - t}))
"""


def _start(cache):
    env = {**os.environ, "MECHCAL_CACHE_DIR": str(cache)}
    out = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True, text=True,
                         check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.slow          # two fresh interpreters, one generating code
def test_cold_then_warm_start(tmp_path):
    cold = _start(tmp_path)
    files = sorted(p.name for p in tmp_path.glob("*.py"))
    assert cold["sympy"] is True            # derived from the sympy expressions
    assert len(files) == 1 and files[0].startswith("trijoint_900h_")
    warm = _start(tmp_path)
    assert warm["sympy"] is False           # loaded from the cache
    assert sorted(p.name for p in tmp_path.glob("*.py")) == files


@pytest.mark.slow
def test_cached_code_equals_fresh_derivation(tmp_path, trijoint, plate):
    """The module loaded from disk computes what a fresh derivation computes."""
    import types

    from mechcal.mechanisms.symbolic import generate_source

    fresh = types.ModuleType("fresh")
    exec(compile(generate_source(trijoint), "<fresh>", "exec"), fresh.__dict__)
    S = trijoint.inverse(trijoint.nominal, plate)
    cached = getattr(trijoint._code, "numpy_module", trijoint._code)      # numpy's, whatever the evaluator
    d = trijoint.nominal
    for a, b in zip(fresh.jacobians(d, S, plate), cached.jacobians(d, S, plate)):
        np.testing.assert_array_equal(a, b)


def _session_entry(trijoint, mechcal_cache_dir, folder):
    """The session cache's entry of the Trijoint, copied to ``folder`` (a derivation the test needs not
    pay for again)."""
    from mechcal.mechanisms import symbolic

    name = f"trijoint_900h_{symbolic.cache_key(trijoint)}.py"
    return Path(shutil.copy2(mechcal_cache_dir / name, folder / name))


@pytest.mark.slow
def test_corrupt_cache_entry_is_regenerated(tmp_path, trijoint, mechcal_cache_dir):
    _session_entry(trijoint, mechcal_cache_dir, tmp_path)
    assert _start(tmp_path)["sympy"] is False           # the copied entry is this one's
    (entry,) = tmp_path.glob("*.py")
    entry.write_text("this is not python(")
    warm = _start(tmp_path)
    assert warm["sympy"] is True
    compile(entry.read_text(), str(entry), "exec")   # rewritten, valid again


@pytest.mark.slow
def test_assembly_mode_has_its_own_cache_entry(tmp_path, monkeypatch, trijoint, mechcal_cache_dir):
    import mechcal
    from mechcal.mechanisms import symbolic

    _session_entry(trijoint, mechcal_cache_dir, tmp_path)       # the default mode's entry
    monkeypatch.setenv("MECHCAL_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(symbolic.cache, "_loaded", {})
    plus = mechcal.load_mechanism("trijoint_900h")
    minus = mechcal.load_mechanism("trijoint_900h", assembly_mode=-1)
    assert symbolic.cache_key(plus) != symbolic.cache_key(minus)
    assert len(list(tmp_path.glob("*.py"))) == 2
    S = np.array([[900.0, 700.0]])
    V_plus = plus.forward(plus.nominal, S)
    V_minus = minus.forward(minus.nominal, S)
    assert np.abs(V_plus - V_minus).max() > 10.0     # the other branch is elsewhere


@pytest.mark.slow
def test_intermediates_freed_after_last_use_change_no_bit(trijoint, plate, monkeypatch):
    """The generated code drops each intermediate after its last use and writes an output entry as soon
    as it can: bit for bit what the code in the given order computes, for one design and a population."""
    import types

    from mechcal.mechanisms.symbolic import codegen, generate_source

    def as_given(assignments, outputs):
        return ([f"{name} = {text}" for name, text in assignments]
                + [f"{name} = numpy.zeros(shape + {tuple(shape)!r})" for name, shape, _ in outputs]
                + [f"{name}[..., {', '.join(map(str, idx))}] = {text}"
                   for name, _, items in outputs for idx, text in items])

    monkeypatch.setattr(codegen, "_ordered_body", as_given)
    plain = types.ModuleType("plain")
    exec(compile(generate_source(trijoint), "<plain>", "exec"), plain.__dict__)
    ordered = getattr(trijoint._code, "numpy_module", trijoint._code)     # numpy's, whatever the evaluator
    assert "del _c" in Path(ordered.__file__).read_text()
    S = trijoint.inverse(trijoint.nominal, plate)
    D = trijoint.nominal * (1 + np.linspace(-1e-3, 1e-3, 4))[:, None]
    for d in (trijoint.nominal, D.T[:, :, None]):
        for name in ("f", "f_dd", "f_dv", "f_ds", "jacobians"):
            got, ref = getattr(ordered, name)(d, S, plate), getattr(plain, name)(d, S, plate)
            got, ref = (x if isinstance(x, tuple) else (x,) for x in (got, ref))
            for a, b in zip(got, ref, strict=True):
                np.testing.assert_array_equal(a, b)


def test_ordered_body_deletes_each_intermediate_once_after_its_last_use():
    """Run line by line: every intermediate alive after a line (and the deletions that follow it) is
    read by a later line, each is deleted once, and the outputs are those of the plain order."""
    import re

    from mechcal.mechanisms.symbolic.codegen import _ordered_body

    assignments = [("_c0", "a*2"), ("_c1", "_c0 + b"), ("_c2", "_c1*_c0"), ("_c3", "b*3"), ("_c4", "a - 1")]
    outputs = [("f", (2,), [((0,), "_c1"), ((1,), "_c2 + _c3")]),
               ("J", (1, 2), [((0, 0), "2"), ((0, 1), "_c3")])]
    lines = _ordered_body(assignments, outputs)
    names = {n for n, _ in assignments}
    deleted = [x.strip() for line in lines if line.startswith("del ") for x in line[4:].split(",")]
    assert sorted(deleted) == sorted(names)
    a, b = np.arange(3.0), np.ones(3)
    space = {"numpy": np, "a": a, "b": b, "shape": (3,)}
    for k, line in enumerate(lines):
        exec(line, space)
        if k + 1 < len(lines) and lines[k + 1].startswith("del "):
            continue
        read_later = set(re.findall(r"_c\d+", " ".join(x for x in lines[k + 1:] if not x.startswith("del "))))
        assert names & set(space) <= read_later, (line, names & set(space) - read_later)
    np.testing.assert_array_equal(space["f"], np.stack([2 * a + b, (2 * a + b) * 2 * a + 3 * b], -1))
    np.testing.assert_array_equal(space["J"], np.broadcast_to([[2.0, 3.0]], (3, 1, 2)))


def test_ordered_body_keeps_an_assignment_sequence_that_reuses_a_name_as_given():
    """A name assigned twice (a hand-written sequence) cannot be reordered by its reads: as given."""
    from mechcal.mechanisms.symbolic.codegen import _ordered_body

    assignments = [("_t", "a + 1"), ("_u", "_t*2"), ("_t", "_u - a")]
    outputs = [("f", (2,), [((0,), "_t"), ((1,), "_u")])]
    lines = _ordered_body(assignments, outputs)
    assert lines == ["_t = a + 1", "_u = _t*2", "_t = _u - a", "f = numpy.zeros(shape + (2,))",
                     "f[..., 0] = _t", "f[..., 1] = _u"]
    space = {"numpy": np, "a": np.arange(3.0), "shape": (3,)}
    exec("\n".join(lines), space)
    np.testing.assert_array_equal(space["f"], np.stack([np.arange(3.0) + 2, 2 * np.arange(3.0) + 2], -1))


@pytest.mark.parametrize("name, read_as", [("_wä", "_wä"), ("_wＳ", "_wS")])
def test_ordered_body_sees_the_reads_of_non_ascii_names(name, read_as):
    """Tape names carry users' names (a URDF joint ``gelenk_ä``): a non-ASCII intermediate stays alive
    until the entry that reads it, also where it is read in another spelling Python takes as the same
    name (NFKC: fullwidth ``Ｓ`` is ``S``)."""
    from mechcal.mechanisms.symbolic.codegen import _ordered_body

    lines = _ordered_body([(name, "a + 1.0"), ("_c1", "a*3")],
                          [("f", (2,), [((0,), f"2.0*{read_as}"), ((1,), "_c1")])])
    a = np.arange(3.0)
    space = {"numpy": np, "a": a, "shape": (3,)}
    exec("\n".join(lines), space)          # the test's own generated text
    np.testing.assert_array_equal(space["f"], np.stack([2 * (a + 1), 3 * a], -1))
