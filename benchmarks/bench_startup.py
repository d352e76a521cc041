"""Benchmark: start-up time of ``import mechcal; mechcal.load_mechanism('trijoint_900h')``.

Each repetition runs, in fresh subprocesses and in this order:

* baselines: ``python -c "pass"`` (the interpreter) and ``python -c "import numpy"``;
* cold start: the mechcal command with ``MECHCAL_CACHE_DIR`` a new, empty
  temporary directory (sympy derivation + code generation + writing the cache);
* warm start: the same command, same directory again (generated code cached).

Times are wall-clock times of the whole subprocess (time.perf_counter around
subprocess.run).  After the timed runs, one more warm start is run with a
check of ``'sympy' in sys.modules`` and ``-X importtime``, to show whether
sympy (or anything else heavy) is imported on a warm start and where the
import time goes.

Aim: warm start <= 0.3 s.

Run from the repository root::

    PYTHONPATH=. python benchmarks/bench_startup.py [--repeat 5]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np
from _common import git_state

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)

MECHCAL_CMD = "import mechcal; mechcal.load_mechanism('trijoint_900h')"
CHECK_CMD = (
    "import sys, time\n"
    "t0 = time.perf_counter()\n"
    "import mechcal\n"
    "t1 = time.perf_counter()\n"
    "mechcal.load_mechanism('trijoint_900h')\n"
    "t2 = time.perf_counter()\n"
    "import json\n"
    "heavy = [m for m in ('sympy', 'scipy', 'scipy.linalg', 'scipy.optimize', 'xarray', 'pandas',\n"
    "                     'yaml', 'pydantic', 'pluggy', 'h5netcdf', 'pymoo', 'importlib.metadata')\n"
    "         if m in sys.modules]\n"
    "print(json.dumps({'sympy': 'sympy' in sys.modules, 't_import': t1 - t0, 't_load': t2 - t1,\n"
    "                  'heavy': heavy, 'n_modules': len(sys.modules)}))\n"
)


def env_with(cache_dir=None):
    env = dict(os.environ)
    env["PYTHONPATH"] = ROOT + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    if cache_dir is not None:
        env["MECHCAL_CACHE_DIR"] = cache_dir
    return env


def run(code, env, extra=()):
    cmd = [sys.executable, *extra, "-c", code]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
    dt = time.perf_counter() - t0
    if proc.returncode != 0:
        sys.stderr.write(proc.stderr)
        raise SystemExit(f"command failed ({proc.returncode}): {' '.join(cmd)}")
    return dt, proc


def parse_importtime(stderr):
    """Parse ``-X importtime`` output into rows ``(name, depth, self_us, cum_us, importer)``.

    Lines are ``import time: self [us] | cumulative | <2 spaces a level>name`` and
    come in post-order (children before their importer).
    """
    rows, pending = [], []
    for line in stderr.splitlines():
        if not line.startswith("import time:") or "cumulative" in line:
            continue
        parts = line[len("import time:"):].split("|")
        if len(parts) != 3:
            continue
        self_us, cum_us, raw = int(parts[0]), int(parts[1]), parts[2]
        depth = (len(raw) - len(raw.lstrip(" ")) - 1) // 2
        idx = len(rows)
        rows.append([raw.strip(), depth, self_us, cum_us, None])
        while pending and rows[pending[-1]][1] > depth:
            rows[pending.pop()][4] = idx
        pending.append(idx)
    return [(n, dpt, su, cu, None if imp is None else rows[imp][0]) for n, dpt, su, cu, imp in rows]


def importtime_tables(stderr, k):
    """(mechcal's own modules by cumulative time, third-party package roots by cumulative time)."""
    rows = parse_importtime(stderr)
    top = lambda name: name.split(".")[0]  # noqa: E731
    own = sorted((r for r in rows if top(r[0]) == "mechcal"), key=lambda r: -r[3])[:k]
    roots = [r for r in rows if top(r[0]) != "mechcal" and r[4] is not None and top(r[4]) == "mechcal"]
    roots.sort(key=lambda r: -r[3])
    return own, roots[:k]


def stats(v):
    v = np.asarray(v)
    return float(np.median(v)), float(v.min()), float(v.max())


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=5, help="repetitions of each measurement (default 5)")
    ap.add_argument("--top", type=int, default=12, help="rows of the -X importtime table (default 12)")
    ap.add_argument("--keep", action="store_true", help="keep the temporary cache directories")
    args = ap.parse_args(argv)

    base_env = env_with()
    # Untimed: compile mechcal's own .pyc files (they may be stale while the package is edited).
    warm_tmp = tempfile.mkdtemp(prefix="mechcal_startup_warmup_")
    run(MECHCAL_CMD, env_with(warm_tmp))
    run(MECHCAL_CMD, env_with(warm_tmp))
    run("import numpy", base_env)

    times = {"python -c pass": [], "python -c 'import numpy'": [], "cold": [], "warm": []}
    dirs = [warm_tmp]
    for _ in range(args.repeat):
        times["python -c pass"].append(run("pass", base_env)[0])
        times["python -c 'import numpy'"].append(run("import numpy", base_env)[0])
        cache = tempfile.mkdtemp(prefix="mechcal_startup_")
        dirs.append(cache)
        assert not os.listdir(cache)
        times["cold"].append(run(MECHCAL_CMD, env_with(cache))[0])
        files = sorted(os.listdir(cache))
        times["warm"].append(run(MECHCAL_CMD, env_with(cache))[0])

    # One more warm start in the last directory: what got imported, and where the time goes.
    _, proc = run(CHECK_CMD, env_with(cache))
    check = json.loads(proc.stdout.strip().splitlines()[-1])
    _, proc = run(MECHCAL_CMD, env_with(cache), extra=("-X", "importtime"))
    own, roots = importtime_tables(proc.stderr, args.top)
    # And the same for a cold start, for sympy's share.
    cold_dir = tempfile.mkdtemp(prefix="mechcal_startup_cold_check_")
    dirs.append(cold_dir)
    _, proc = run(CHECK_CMD, env_with(cold_dir))
    cold_check = json.loads(proc.stdout.strip().splitlines()[-1])

    if not args.keep:
        for d in dirs:
            shutil.rmtree(d, ignore_errors=True)

    numpy_med = stats(times["python -c 'import numpy'"])[0]
    print(f"bench_startup: {sys.executable} (python {sys.version.split()[0]}), repeat {args.repeat}")
    print(f"mechcal command: python -c \"{MECHCAL_CMD}\"")
    print(f"mechcal at {git_state(ROOT)}")
    print(f"cache after a cold start: {', '.join(files) or '(empty!)'}")
    print()
    print(f"  {'command':<34}{'median [s]':>11}{'min':>8}{'max':>8}{'/ numpy':>9}")
    for name, v in times.items():
        med, lo, hi = stats(v)
        labels = {"cold": "mechcal cold (empty cache dir)", "warm": "mechcal warm (same dir again)"}
        label = labels.get(name, name)
        print(f"  {label:<34}{med:>11.3f}{lo:>8.3f}{hi:>8.3f}{med / numpy_med:>9.2f}")
    warm = stats(times["warm"])[0]
    print()
    print(f"warm - numpy = {warm - numpy_med:.3f} s (mechcal's own share on top of numpy); "
          f"cold - warm = {stats(times['cold'])[0] - warm:.3f} s (derivation + code generation)")
    print(f"warm start, in-process: import mechcal {check['t_import']:.3f} s, "
          f"load_mechanism {check['t_load']:.3f} s, {check['n_modules']} modules in sys.modules")
    print(f"cold start, in-process: import mechcal {cold_check['t_import']:.3f} s, "
          f"load_mechanism {cold_check['t_load']:.3f} s")
    print(f"sympy imported in the warm start: {check['sympy']}   (cold start: {cold_check['sympy']})")
    print(f"other heavy modules present after the warm start: {', '.join(check['heavy']) or 'none'}")
    print()
    print("-X importtime of one warm start (cumulative = including everything it imports first)")
    print(f"  {'mechcal module':<40}{'cumulative [ms]':>16}{'self [ms]':>11}")
    for name, _depth, self_us, cum_us, _imp in own:
        print(f"  {name:<40}{cum_us / 1e3:>16.1f}{self_us / 1e3:>11.1f}")
    print(f"  {'other package, first imported by':<40}{'cumulative [ms]':>16}")
    for name, _depth, _self_us, cum_us, imp in roots:
        print(f"  {(name + ' <- ' + imp):<40}{cum_us / 1e3:>16.1f}")
    print()
    verdict = "yes" if warm <= 0.3 else "NO"
    print(f"AIM: warm start {warm:.3f} s <= 0.3 s: {verdict};  sympy imported on warm start: "
          f"{'yes (should not be)' if check['sympy'] else 'no'}")


if __name__ == "__main__":
    main()
