"""Benchmark: this checkout's ``mechcal.calibrate`` against another commit's, interleaved in one run.

Two long-lived worker processes, one per version (the other commit checked out in a
temporary git worktree, ``PYTHONPATH`` pointing at it), load the same cases and time
``mechcal.calibrate`` on them in turns: repetition ``k`` times both versions once per
case, in rotating order, so that the machine's load falls on both alike.  It prints
the median time per call of each and the median of the per-repetition ratios new/old.

Cases:

* ``trijoint``: the 99-pin plate of a simulated Trijoint 900H (2 µm probing noise,
  ``machine_seed=1, seed=2``), sigma given, from the design (the verdict included);
* ``serial``: the 6-axis arm of ``benchmarks/ur10_convert.py``'s folder (50 poses),
  ``free='identifiable'``, from the design (``initial='design'`` where the version has the
  keyword) (``--serial FOLDER``; skipped without it).
* ``selfcal``: the 7-leg hexapod self-calibrated from its legs on ``--selfcal N`` poses
  (tilts ±0.3 rad, 1 µm leg noise), the 12 gauge parameters held (``selfcal_scale.py``'s
  ``mechcal-fixed``; skipped without it).

Both versions must reach the same solution (checked: max |d_new - d_old| / SE).

    python benchmarks/bench_versions.py --old HEAD~1 [--serial /tmp/ur10] [--selfcal 10000]
        [--repeat 30] [--calls 20] [--selfcal-calls 2]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import git_state  # noqa: E402

WORKER = r'''
import json, sys, time, warnings, gc
import numpy as np
warnings.simplefilter("ignore")
import mechcal
from mechcal.simulation import pin_plate

cases = {}
tri = mechcal.load_mechanism("trijoint_900h")
sim = mechcal.simulate(tri, pin_plate(tri), noise=0.002, machine_seed=1, seed=2)
sigma = {"xV": 0.002, "yV": 0.002}
cases["trijoint"] = lambda: mechcal.calibrate(tri, sim.data, sigma=sigma)
serial = sys.argv[1]
if serial:
    from pathlib import Path
    from mechcal.mechanisms.serial_mdh import SerialMDH
    arm = SerialMDH.from_design(Path(serial) / "design.yaml")
    cal = mechcal.read_measurements(Path(serial) / "calibration.csv", arm)
    # The same start in both: the design (a version with the automatic start would otherwise begin
    # elsewhere, choose its identifiable set there and land on an equivalent but different d).
    import inspect
    start = {"initial": "design"} if "initial" in inspect.signature(mechcal.calibrate).parameters else {}
    cases["serial"] = lambda: mechcal.calibrate(arm, cal, free="identifiable", **start)
n_self = int(sys.argv[2])
if n_self:
    sys.path.insert(0, "benchmarks")
    from selfcal_common import GAUGE_HOLD, LEG_SIGMA, SIGMA, hexapod7, poses, self_data
    hexa = hexapod7()
    hsim = mechcal.simulate(hexa, poses(n_self, tilt=0.3, seed=0), encoder_noise=LEG_SIGMA,
                            machine_seed=1, seed=2)
    hdata = self_data(hsim, hexa)
    cases["selfcal"] = lambda: mechcal.calibrate(hexa, hdata, sigma=SIGMA, fixed=GAUGE_HOLD)
for f in cases.values():
    f(); f()                                   # warm: code caches, imports
print(json.dumps(sorted(cases)), flush=True)
for line in sys.stdin:
    name, calls = line.split()
    f = cases[name]
    gc.disable()
    times = []
    for _ in range(int(calls)):
        t = time.perf_counter()
        r = f()
        times.append(time.perf_counter() - t)
    gc.enable()
    print(json.dumps({"median": float(np.median(times)), "d": r.d.tolist(),
                      "se": np.nan_to_num(r.std_error, nan=0.0).tolist(), "status": int(r.status)}),
          flush=True)
'''


def worker(tree: Path, serial: str, n_self: int = 0):
    env = dict(os.environ, PYTHONPATH=str(tree), MECHCAL_CACHE_DIR=str(Path(tempfile.mkdtemp()) / "cache"))
    proc = subprocess.Popen([sys.executable, "-c", WORKER, serial, str(n_self)], cwd=tree, env=env,
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    names = json.loads(proc.stdout.readline())
    return proc, names


def ask(proc, name, calls):
    proc.stdin.write(f"{name} {calls}\n")
    proc.stdin.flush()
    return json.loads(proc.stdout.readline())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--old", required=True, help="the commit to compare with (e.g. HEAD~1)")
    ap.add_argument("--serial", default="", help="folder written by benchmarks/ur10_convert.py")
    ap.add_argument("--repeat", type=int, default=30)
    ap.add_argument("--calls", type=int, default=20, help="calls timed per repetition (their median)")
    ap.add_argument("--selfcal", type=int, default=0, metavar="N",
                    help="also the 7-leg hexapod's self-calibration on N poses, 12 gauge parameters held "
                         "(as selfcal_scale.py's mechcal-fixed; timed with --selfcal-calls calls)")
    ap.add_argument("--selfcal-calls", type=int, default=2)
    args = ap.parse_args(argv)
    print(f"mechcal (new): {git_state(str(ROOT))}; old: {args.old}")
    with tempfile.TemporaryDirectory() as tmp:
        old_tree = Path(tmp) / "old"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(old_tree), args.old],
                       check=True, capture_output=True)
        try:
            procs = {"new": worker(ROOT, args.serial, args.selfcal),
                     "old": worker(old_tree, args.serial, args.selfcal)}
            names = sorted(set(procs["new"][1]) & set(procs["old"][1]))
            times = {(v, n): [] for v in procs for n in names}
            last = {}
            order = ["new", "old"]
            for k in range(args.repeat):
                for name in names:
                    for v in (order if k % 2 == 0 else order[::-1]):
                        out = ask(procs[v][0], name, args.selfcal_calls if name == "selfcal" else args.calls)
                        times[(v, name)].append(out["median"])
                        last[(v, name)] = out
            for v in procs:
                procs[v][0].stdin.close()
                procs[v][0].wait(timeout=60)
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(old_tree)],
                           capture_output=True)
    print(f"{'case':<10} {'new ms':>9} {'old ms':>9} {'median new/old':>15} "
          f"{'same solution (max |dd|/SE)':>30}")
    worst = 0.0
    for name in names:
        new, old = np.array(times[("new", name)]), np.array(times[("old", name)])
        ratio = float(np.median(new / old))
        worst = max(worst, ratio)
        dn, do = np.array(last[("new", name)]["d"]), np.array(last[("old", name)]["d"])
        se = np.array(last[("new", name)]["se"])
        diff = float(np.max(np.abs(dn - do)[se > 0] / se[se > 0])) if (se > 0).any() else 0.0
        print(f"{name:<10} {1e3 * np.median(new):9.3f} {1e3 * np.median(old):9.3f} {ratio:15.3f} "
              f"{diff:30.2g}")
    print(f"HEADLINE: worst median new/old {worst:.3f} over {', '.join(names)} (target <= 1.05)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
