"""Benchmark: small data sets, many parameters: the free set chosen by cross-validation against the extremes.

Cases: the 7- to 9-joint arms of ``bench_convergence`` (``convergence_cases``:
panda7, mobile8 with its prismatic lift, torso9 with its 2-joint torso; 37 to
45 parameters, 30+ of them identifiable), 20 to 30 poses of position data
with 0.5 mm noise (and, with ``--measure pose``, 1 mrad on the orientation),
the true machine as far from the design as there in its frames (base frame up
to 0.5 m and 45°, tool point up to 0.2 m) and its joints off by that
benchmark's errors (joint offsets ±0.1 rad, lengths ±5 mm) times a scale drawn
log-uniform from 0.003 to 1 per case -- from machines whose joints are as
built (their parameters then fit noise) to machines far off -- and 300
held-out poses.  Per case, three calibrations of the same data, each from the
closed-form start (``initial: auto``):

* ``all``: ``free: identifiable``;
* ``frames``: the identifiable frame parameters alone (base frame, tool point);
* ``cv``: ``free: identifiable, select: cross_validation`` (5 folds, seed 0).

The held-out error is the RMS 3-D distance between the positions each model
predicts and the true (noise-free) positions of the held-out poses, in mm.
Printed: the mean of each, how often each is best, and the targets: the mean
of ``cv`` at most 1.05 times the smaller of the other two means; the
frames-only warning (the held-out poses given as validation data) on every
case where ``all`` predicts them worse than ``frames`` (by the whitened RMS on
those validation data, the warning's own yardstick; the truth-based
comparison is printed beside it).

With ``--mechanism urdf`` the cases are the URDF robots of ``urdf_robots.py``
(humanoid9 at one marker, 39 identifiable parameters; arm6 in pose, 30), their
frames as far off, joint corrections up to 5 mm, 5 mrad and offsets 0.1 rad
times the case's scale.

    python benchmarks/bench_overfitting.py [--cases 30] [--seed 1] [--jobs 2] [--mechanism urdf] [--csv PATH]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from _common import git_state  # noqa: E402
from convergence_cases import FAMILIES, design_of, sigma_of, true_parameters  # noqa: E402

FAMILY_ORDER = ("panda7", "mobile8", "torso9")
POSES = (20, 30)
HELD_OUT = 300


def _mechanism(family, measure):
    import mechcal

    return mechcal.load_mechanism("serial_mdh", design=design_of(family, measure))


URDF_ORDER = ("humanoid9", "arm6")
URDF_OPTIONS = {"humanoid9": {"marker_points": [[0.05, 0.0, 0.0]]},
                "arm6": {"marker_points": [[0.05, 0.02, 0.1]]}}


def urdf_case(index, seed, measure):
    """``(family, mechanism, d_true, S, Sv, scale, mm)`` of a URDF robot (``urdf_robots.py``): frames
    off as for the MDH arms (base up to 0.5 m and 45 degrees, tool point 0.2 m), joint corrections up
    to 5 mm, 5 mrad and offsets 0.1 rad times the case's scale; arm6 is measured in pose (1 marker in
    position identifies 27 of its parameters, fewer than the 30 the benchmark asks for)."""
    import tempfile

    from urdf_robots import frame_names, load, robot_path

    family = URDF_ORDER[index % len(URDF_ORDER)]
    measure = "pose" if family == "arm6" else measure
    with tempfile.TemporaryDirectory() as folder:
        path, options = robot_path(family, folder)
        mech = load(path, **options, measure=measure, **URDF_OPTIONS[family])
    rng = np.random.default_rng([int(seed), int(index)])
    scale = float(np.exp(rng.uniform(np.log(0.003), 0.0)))
    d = mech.nominal.copy()
    frames = frame_names(mech)
    for j, n in enumerate(mech.parameter_names):
        if n in ("base_x", "base_y", "base_z"):
            d[j] = rng.uniform(-0.5, 0.5) / np.sqrt(3)
        elif n.startswith("base_"):
            d[j] = rng.uniform(-np.pi / 4, np.pi / 4) / np.sqrt(3)
        elif n in frames:
            d[j] += rng.uniform(-0.2, 0.2) / np.sqrt(3) if n.startswith("tool_") and n[-2] == "_" else 0.0
        else:
            top = 0.1 if n.endswith("_offset") else 5e-3
            d[j] += scale * rng.uniform(-top, top)
    n = int(rng.integers(POSES[0], POSES[1] + 1))
    return family, mech, d, mech.random_inputs(n, rng), mech.random_inputs(HELD_OUT, rng), scale, rng


def run_case(args):
    index, seed, measure, kind = args
    import mechcal

    warnings.simplefilter("ignore")
    if kind == "urdf":
        return run_urdf_case(index, seed, measure)
    family = FAMILY_ORDER[index % len(FAMILY_ORDER)]
    mech = _mechanism(family, measure)
    rng = np.random.default_rng([int(seed), int(index)])
    d_true, base_mm, base_deg, tool_mm = true_parameters(mech, rng)
    scale = float(np.exp(rng.uniform(np.log(0.003), 0.0)))
    joints = [j for j, p in enumerate(mech.parameter_names)
              if p[:-1] in ("theta", "a", "d") and p[-1].isdigit()]
    d_true[joints] = mech.nominal[joints] + scale * (d_true[joints] - mech.nominal[joints])
    n = int(rng.integers(POSES[0], POSES[1] + 1))
    lo, hi = np.array(FAMILIES[family]["ranges"], float).T
    noise = [0.5] * 3 + ([1e-3] * 3 if measure == "pose" else [])
    S = lo + (hi - lo) * rng.uniform(size=(n, len(lo)))
    Sv = lo + (hi - lo) * rng.uniform(size=(HELD_OUT, len(lo)))
    cal = mechcal.simulate(mech, None, inputs=S, d_true=d_true, noise=noise,
                           seed=int(rng.integers(2**31))).data
    val = mechcal.simulate(mech, None, inputs=Sv, d_true=d_true, noise=noise,
                           seed=int(rng.integers(2**31))).data
    out = {"index": index, "family": family, "measure": measure, "poses": n, "joint_error_scale": scale}
    return three_fits(mech, cal, val, d_true, Sv, sigma_of(measure), 1.0, out)


def run_urdf_case(index, seed, measure):
    import mechcal

    family, mech, d_true, S, Sv, scale, rng = urdf_case(index, seed, measure)
    noise = {n: 1e-3 if mech.outputs[n] == "angle" else 5e-4 for n in mech.output_names}   # m, rad
    level = [noise[n] for n in mech.output_names]
    cal = mechcal.simulate(mech, None, inputs=S, d_true=d_true, noise=level,
                           seed=int(rng.integers(2**31))).data
    val = mechcal.simulate(mech, None, inputs=Sv, d_true=d_true, noise=level,
                           seed=int(rng.integers(2**31))).data
    out = {"index": index, "family": f"urdf {family}", "measure": mech.measure, "poses": len(S),
           "joint_error_scale": scale}
    return three_fits(mech, cal, val, d_true, Sv, noise, 1e3, out)


def three_fits(mech, cal, val, d_true, Sv, sigma, to_mm, out):
    """The three calibrations of one case and their held-out errors (mm) into ``out``."""
    import mechcal

    truth = mech.forward(d_true, Sv)[:, :3]
    frames = set(mech.frames.parameter_names)
    others = [p for p in mech.parameter_names if p not in frames]
    fits = {
        "all": dict(free="identifiable", validation=val),
        "frames": dict(free="identifiable", fixed=others),
        "cv": dict(free="identifiable", select="cross_validation", folds=5, seed=0),
    }
    for name, kw in fits.items():
        t = time.perf_counter()
        try:
            r = mechcal.calibrate(mech, cal, sigma=sigma, **kw)
        except mechcal.UserError as exc:
            out[name] = np.nan
            out[f"{name}_note"] = str(exc)[:80]
            continue
        out[f"{name}_time"] = time.perf_counter() - t
        pred = mech.forward(r.d, Sv)[:, :3]
        out[name] = float(np.sqrt(np.mean(np.sum((pred - truth) ** 2, axis=1)))) * to_mm
        out[f"{name}_n_free"] = int(r.free.sum())
        if name == "all":
            fo = r.frames_only
            out["warned"] = bool(fo is not None and "worse than a fit of the" in r.verdict.text())
            out["all_worse_on_validation"] = bool(fo is not None and fo.worse)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=30)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--measure", choices=("position", "pose"), default="position")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--mechanism", choices=("serial_mdh", "urdf"), default="serial_mdh",
                    help="the MDH arms of convergence_cases, or the URDF robots of urdf_robots.py "
                         "(humanoid9 with one marker, arm6 in pose)")
    ap.add_argument("--csv")
    args = ap.parse_args(argv)
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    order = URDF_ORDER if args.mechanism == "urdf" else FAMILY_ORDER
    print(f"bench_overfitting: {args.cases} {args.mechanism} cases ({', '.join(order)}), "
          f"{POSES[0]}-{POSES[1]} poses of "
          f"{args.measure} data, seed {args.seed}; mechcal at {git_state(str(ROOT))}")
    tasks = [(k, args.seed, args.measure, args.mechanism) for k in range(args.cases)]
    t0 = time.perf_counter()
    if args.jobs > 1:
        import multiprocessing

        with multiprocessing.get_context("spawn").Pool(args.jobs) as pool:
            rows = pool.map(run_case, tasks)
    else:
        rows = [run_case(t) for t in tasks]
    print(f"  {len(rows)} cases in {time.perf_counter() - t0:.0f} s")
    names = ("all", "frames", "cv")
    E = np.array([[r[n] for n in names] for r in rows])
    ok = np.isfinite(E).all(axis=1)
    best = np.argmin(np.where(np.isfinite(E), E, np.inf), axis=1)
    print(f"\n  held-out error (RMS 3-D distance to the true positions, mm) over {ok.sum()} cases")
    print(f"  {'free set':<22}{'mean':>9}{'median':>9}{'best on':>9}{'mean n_free':>13}")
    for j, n in enumerate(names):
        nf = np.mean([r.get(f"{n}_n_free", np.nan) for r in rows])
        label = {"all": "all identifiable", "frames": "frames only", "cv": "select: cross_val."}[n]
        print(f"  {label:<22}{np.mean(E[ok, j]):9.3f}{np.median(E[ok, j]):9.3f}"
              f"{int((best[ok] == j).sum()):9d}{nf:13.1f}")
    means = E[ok].mean(axis=0)
    ratio = means[2] / min(means[0], means[1])
    worse_val = np.array([r.get("all_worse_on_validation", False) for r in rows])
    warned = np.array([r.get("warned", False) for r in rows])
    worse_truth = E[:, 0] > E[:, 1]
    print(f"\n  all identifiable worse than frames only: on the validation data {int(worse_val.sum())}, "
          f"against the truth {int(worse_truth.sum())} cases; warned on {int(warned.sum())}")
    print(f"TARGET mean(cv) <= 1.05 x min(mean(all), mean(frames)): {means[2]:.3f} vs "
          f"{min(means[0], means[1]):.3f} (ratio {ratio:.3f}): {'PASS' if ratio <= 1.05 else 'FAIL'}")
    missed = int((worse_val & ~warned).sum())
    print(f"TARGET the warning on every case where all is worse than frames only (validation data): "
          f"{int((worse_val & warned).sum())} of {int(worse_val.sum())}: {'PASS' if not missed else 'FAIL'}")
    if args.csv:
        import csv

        keys = sorted({k for r in rows for k in r})
        with open(args.csv, "w", newline="") as fh:
            fh.write("# held-out errors in mm (RMS 3-D distance to the true positions), times in s\n")
            w = csv.DictWriter(fh, fieldnames=keys)
            w.writeheader()
            w.writerows(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
