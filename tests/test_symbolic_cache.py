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
    for a, b in zip(fresh.jacobians(trijoint.nominal, S, plate),
                    trijoint._code.jacobians(trijoint.nominal, S, plate)):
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
