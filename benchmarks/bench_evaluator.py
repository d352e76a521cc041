"""Benchmark: the generated numpy code against its numba-compiled loop (mechcal.mechanisms.symbolic.compiled).

In one run, for the Trijoint (its 99 calibration pins, repeated to n), the
6-axis serial arm (``serial_mdh``, random joint angles) and the URDF arm
(examples/urdf_arm/arm6.urdf, base_link to tool0), at n = 50, 100, 1000,
10^4 poses, one design:

* per call, medians of interleaved repetitions: the numpy generated ``f``,
  ``f_dd`` and ``jacobians`` beside the compiled loop (ratio compiled / numpy);
  and the floor of any numpy variant built from the same operations with
  ``out=`` buffers: the function's number of numpy operations times the time of
  one ``numpy.multiply(a, b, out=c)`` on n elements (a lower bound: it counts
  no allocation, no indexing, no transcendental function);
* agreement: max|compiled - numpy| / max|numpy| over every output;
* with ``--cold``: fresh subprocesses loading each mechanism (generated code
  cached) with ``MECHCAL_EVALUATOR=numpy``, compiled with an empty numba cache,
  compiled with numba's cache warm; ``import numba`` alone; the installed size
  of numba and llvmlite.

Run from the repository root (needs numba: ``pip install -e '.[fast]'``)::

    python benchmarks/bench_evaluator.py [--repeat 30] [--cold]
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(HERE))

from _common import git_state  # noqa: E402

from mechcal.mechanisms.symbolic.compiled import evaluator  # noqa: E402

CASES = {
    "trijoint": "mechcal.load_mechanism('trijoint_900h')",
    "serial_mdh": "mechcal.load_mechanism('serial_mdh')",
    "urdf": (f"mechcal.load_mechanism('urdf', {str(ROOT / 'examples/urdf_arm/arm6.urdf')!r}, "
             f"base='base_link', tip='tool0')"),
}
SIZES = (50, 100, 1000, 10_000)
FUNCTIONS = ("f", "f_dd", "jacobians")


def load(case):
    import mechcal  # noqa: F401 - used by the expression

    return eval(CASES[case])  # noqa: S307 - our own constant text


def poses(case, mech, n, rng):
    if case == "trijoint":
        import mechcal

        data = mechcal.read_measurements(ROOT / "examples/trijoint_900h/calibration.csv", mech)
        S, V = np.asarray(data.S, float), np.asarray(data.V, float)
        idx = np.resize(np.arange(len(S)), n)
        return S[idx], V[idx]
    S = rng.uniform(-np.pi, np.pi, (n, len(mech.input_names)))
    V = mech.forward_kinematics(mech.nominal, S) + rng.normal(0, 1e-5, (n, len(mech.output_names)))
    return S, V


def median_time(fn, repeat):
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def operations(module, name) -> int:
    """numpy operations in a generated function: arithmetic operators and calls (a rough count)."""
    text = Path(module.__file__).read_text()
    body = text[text.index(f"\ndef {name}("):]
    body = body[:body.find("\n_LOOP_", 1)]          # the loop variant's text follows each function
    return len(re.findall(r"\*\*|[-+*/]|numpy\.\w+\(", body))


def per_call(repeat):
    """Print the table; ``{(case, n): ratio of f_dd}``."""
    rng = np.random.default_rng(0)
    ratios = {}
    print(f"{'case':<11}{'n':>6} {'function':<10}{'numpy ms':>10}{'compiled ms':>12}{'ratio':>7}"
          f"{'out= floor ms':>14}{'agree':>10}")
    for case in CASES:
        mech = load(case)
        numpy_code = mech._code.numpy_module if hasattr(mech._code, "numpy_module") else mech._code
        fast = evaluator(numpy_code, "compiled")
        d = np.asarray(mech.nominal, float)
        for n in SIZES:
            S, V = poses(case, mech, n, rng)
            a, b, c = np.ones(n), np.ones(n), np.empty(n)
            one_op = median_time(lambda a=a, b=b, c=c: np.multiply(a, b, out=c), repeat * 20)
            for name in FUNCTIONS:
                slow_fn, fast_fn = getattr(numpy_code, name), getattr(fast, name)
                fast_fn(d, S, V)                                    # compile / load once
                t_np, t_nb = [], []
                for _ in range(repeat):                             # interleaved
                    t_np.append(median_time(lambda f=slow_fn, d=d, S=S, V=V: f(d, S, V), 3))
                    t_nb.append(median_time(lambda f=fast_fn, d=d, S=S, V=V: f(d, S, V), 3))
                t_np, t_nb = float(np.median(t_np)), float(np.median(t_nb))
                ref, got = slow_fn(d, S, V), fast_fn(d, S, V)
                ref = ref if isinstance(ref, tuple) else (ref,)
                got = got if isinstance(got, tuple) else (got,)
                agree = max(float(np.max(np.abs(x - y))) / max(float(np.max(np.abs(y))), 1e-300)
                            for x, y in zip(got, ref) if y.size)
                floor = operations(numpy_code, name) * one_op
                print(f"{case:<11}{n:>6} {name:<10}{t_np * 1e3:>10.4f}{t_nb * 1e3:>12.4f}"
                      f"{t_nb / t_np:>7.3f}{floor * 1e3:>14.4f}{agree:>10.1e}")
                if name == "f_dd":
                    ratios[case, n] = t_nb / t_np
    return ratios


def run(code, env):
    t = time.perf_counter()
    subprocess.run([sys.executable, "-c", code], env=env, check=True, cwd=ROOT)
    return time.perf_counter() - t


def cold():
    env = dict(os.environ)
    print("\nstart-up, fresh subprocesses (generated code cached), wall s:")
    print(f"  python -c 'import numba': {run('import numba', env):.2f}")
    for case, expr in CASES.items():
        code = f"import mechcal; {expr}"
        run(code, dict(env, MECHCAL_EVALUATOR="numpy"))            # the generated code cached
        numba_cache = tempfile.mkdtemp(prefix="bench_numba_")
        try:
            t_np = run(code, dict(env, MECHCAL_EVALUATOR="numpy"))
            t_cold = run(code, dict(env, MECHCAL_EVALUATOR="compiled", NUMBA_CACHE_DIR=numba_cache))
            t_warm = run(code, dict(env, MECHCAL_EVALUATOR="compiled", NUMBA_CACHE_DIR=numba_cache))
        finally:
            shutil.rmtree(numba_cache, ignore_errors=True)
        print(f"  {case:<11} numpy {t_np:6.2f}   compiled, empty numba cache {t_cold:6.2f}   "
              f"compiled, numba cache warm {t_warm:6.2f}")
    import llvmlite
    import numba

    for mod in (numba, llvmlite):
        folder = Path(mod.__file__).parent
        size = sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())
        print(f"  installed size of {mod.__name__} {mod.__version__}: {size / 2**20:.0f} MiB ({folder})")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=30)
    ap.add_argument("--cold", action="store_true", help="also time start-up in subprocesses")
    args = ap.parse_args(argv)
    import numba

    print(f"mechcal at {git_state(ROOT)}; numpy {np.__version__}, numba {numba.__version__}; "
          f"MECHCAL_CACHE_DIR={os.environ.get('MECHCAL_CACHE_DIR', '(default)')}")
    ratios = per_call(args.repeat)
    if args.cold:
        cold()
    print("HEADLINE: f_dd compiled / numpy at 50 poses: "
          + ", ".join(f"{case} {ratios[case, 50]:.3f}" for case in CASES)
          + "; at 10^4: " + ", ".join(f"{case} {ratios[case, 10_000]:.3f}" for case in CASES))


if __name__ == "__main__":
    main()
