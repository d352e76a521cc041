"""Benchmark: simulated URDF robots with a known truth: are the reported standard errors right?

Two robots (``urdf_robots.py``): ``arm6`` (examples/urdf_arm/arm6.urdf, axes 2, 3, 4 parallel)
measured in pose (a camera: tool position 50 um, orientation 100 urad), and ``humanoid9`` (a 2-joint
torso and a 7-joint arm) measured at three markers on its hand (motion capture, 50 um).  Per robot
``--machines`` machines (default 20), each with 50 random poses within the URDF's limits:

1. the true machine's frames: the base frame anywhere within 0.5 m and 0.5 rad of the instrument's
   origin, each point 5 mm off its nominal;
2. the identifiable set: the pivoted QR of ``free: identifiable`` on the noise-free poses at the true
   frames, the frame parameters first among equals (``identifiable_subset(..., priority=)``; by
   default ties go in parameter order, and ``free: identifiable`` then keeps ``joint_1_x`` in place of
   the equivalent ``base_x``, the base frame staying at its closed-form start value: the fit is the
   same, but a joint correction's truth is then no single parameter of the true machine);
3. truth errors on those identifiable joint corrections only (0.2 to 1 mm, 0.2 to 1 mrad, random sign):
   the fixed parameters are then at their true values, so each kept parameter's estimate has the
   truth as its expectation (not a combination absorbing fixed ones);
4. noisy data, calibrated with that set free from the URDF's nominal (the base frame at the
   instrument's origin, 0.5 m and 0.5 rad off) with the fixed parameters at their true values (the
   closed-form start would put the fixed frame parameters, ``tool_z`` say, at a noisy estimate, which
   the kept ones then absorb); z = (estimate - truth) / reported standard error over the kept ones.

Target: RMS z over all kept parameters of all machines of a robot in [0.8, 1.25].  Then an export
round trip per robot: machine 0's data through ``mechcal run`` and ``mechcal export --format urdf``,
the exported URDF loaded by yourdfpy with its frames file, reproducing the calibrated model's points
(and tool rotations) at 100 new poses to 1e-9 m.

    python benchmarks/urdf_zscores.py [--machines 20] [--poses 50] [--seed 0]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _common import git_state  # noqa: E402
from urdf_robots import ROOT, cli, exported_points, frame_names, load, robot_path  # noqa: E402

CASES = {
    "arm6": dict(measure="pose", marker_points=[[0.05, 0.02, 0.1]]),
    "humanoid9": dict(markers=3, marker_points=[[0.05, 0.0, 0.0], [-0.03, 0.05, 0.01], [-0.02, -0.04, 0.04]]),
}
NOISE_M, NOISE_RAD = 5e-5, 1e-4


def sigma_of(mech) -> dict:
    return {n: NOISE_RAD if mech.outputs[n] == "angle" else NOISE_M for n in mech.output_names}


def mechanism(name, folder):
    path, options = robot_path(name, folder)
    return path, options, load(path, **options, **CASES[name])


def true_machine(mech, S, rng):
    """``(d_true, kept)``: frames far off, errors on the identifiable joint corrections only."""
    import mechcal
    from mechcal.core.identifiability import identifiable_subset

    d = mech.nominal.copy()
    names = mech.parameter_names
    frames = frame_names(mech)
    for j, n in enumerate(names):
        if n.startswith("base_"):
            d[j] = rng.uniform(-0.5, 0.5)
        elif n in frames:
            d[j] += rng.uniform(-5e-3, 5e-3)
    exact = mechcal.simulate(mech, None, inputs=S, d_true=d).data
    order = [n for n in names if n in frames] + [n for n in names if n not in frames]
    kept = identifiable_subset(mech, exact, sigma=sigma_of(mech), d=d, priority=order).kept
    for j, n in enumerate(names):
        if kept[j] and n not in frames:
            d[j] += rng.uniform(0.2, 1.0) * 1e-3 * rng.choice((-1.0, 1.0))   # 0.2-1 mm or mrad
    return d, kept


def one_machine(mech, k, seed, poses):
    import mechcal

    rng = np.random.default_rng([seed, k])
    S = mech.random_inputs(poses, rng)
    d_true, kept = true_machine(mech, S, rng)
    sim = mechcal.simulate(mech, None, inputs=S, d_true=d_true, noise=[sigma_of(mech)[n] for n in
                                                                       mech.output_names],
                           seed=int(rng.integers(2**31)))
    names = np.array(mech.parameter_names)
    d0 = np.where(kept, mech.nominal, d_true)    # the fixed parameters at their (known) true values
    r = mechcal.calibrate(mech, sim.data, free=list(names[kept]), sigma=sigma_of(mech), d0=d0)
    z = (r.d[kept] - d_true[kept]) / r.std_error[kept]
    plain = mechcal.calibrate(mech, sim.data, free="identifiable", sigma=sigma_of(mech)).free
    return z, names[kept], int(plain.sum()) == int(kept.sum()), set(names[plain & ~kept]), sim


def round_trip(name, path, options, mech, sim, folder) -> float:
    """Largest distance (m) between the exported URDF's points and the calibrated model's."""
    import yaml

    import mechcal
    from mechcal.io.measurements import write_measurements_csv

    work = Path(folder) / f"{name}_export"
    work.mkdir()
    write_measurements_csv(work / "cal.csv", mech, sim.data, "urdf_zscores.py machine 0")
    opts = {**options, **CASES[name]}
    pipeline = {"mechanism": {"name": "urdf", "design": str(path), "options": opts},
                "data": {"calibration": "cal.csv"}, "parameters": {"free": "identifiable"},
                "weights": {"sigma": sigma_of(mech)}, "output": {"directory": "results"}}
    (work / "pipeline.yaml").write_text(yaml.safe_dump(pipeline, sort_keys=False))
    for args in (("run", "pipeline.yaml", "--no-report"),
                 ("export", "results", "--format", "urdf", "-o", "calibrated.urdf")):
        res = cli(*args, cwd=work)
        if res.returncode:
            raise SystemExit(f"mechcal {' '.join(args)} failed: {res.stderr.strip()[-500:]}")
    loaded = mechcal.load_results(work / "results")
    S = mech.random_inputs(100, np.random.default_rng(99))
    V = loaded.mechanism.forward(loaded.d, S)
    pts, rot = exported_points(work / "calibrated.urdf", work / "calibrated.frames.yaml", mech.input_names, S)
    k = 3 * len(mech.point_parameters)
    err = float(np.abs(pts - V[:, :k]).max())
    if mech.measure == "pose":
        from mechcal.core.rotations import rotvec_to_matrix

        err = max(err, float(np.abs(rot - rotvec_to_matrix(*V[:, 3:6].T)).max()))
    return err


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--machines", type=int, default=20)
    ap.add_argument("--poses", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--robots", nargs="+", default=list(CASES), choices=list(CASES))
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    print(f"urdf_zscores: {args.machines} machines x {args.poses} poses per robot, seed {args.seed}; "
          f"noise {NOISE_M * 1e6:g} um, {NOISE_RAD * 1e6:g} urad; mechcal at {git_state(str(ROOT))}")
    ok = True
    with tempfile.TemporaryDirectory() as folder:
        for name in args.robots:
            t0 = time.perf_counter()
            path, options, mech = mechanism(name, folder)
            zs, same, first, swapped = [], 0, None, set()
            for k in range(args.machines):
                z, kept_names, agree, other, sim = one_machine(mech, k, args.seed, args.poses)
                zs.append(z)
                same += agree
                swapped |= other
                first = first or (sim, len(kept_names))
            allz = np.concatenate(zs)
            rms = float(np.sqrt(np.mean(allz ** 2)))
            per = np.array([np.sqrt(np.mean(z ** 2)) for z in zs])
            err = round_trip(name, path, options, mech, first[0], folder)
            passed = 0.8 <= rms <= 1.25 and err <= 1e-9
            ok &= passed
            print(f"\n  {name}: {len(mech.input_names)} joints, {mech.measure}, {mech.markers} point(s), "
                  f"{len(mech.parameter_names)} parameters, {first[1]} kept (identifiable), "
                  f"{time.perf_counter() - t0:.0f} s")
            print(f"    free: identifiable keeps as many on {same} of {args.machines} machines; in place of "
                  f"frame parameters it keeps {', '.join(sorted(swapped)) or 'none'}")
            print(f"    z over {allz.size} estimates: RMS {rms:.3f}, mean {allz.mean():+.3f}, "
                  f"|z| > 3: {int((np.abs(allz) > 3).sum())}; per machine RMS {per.min():.2f} to "
                  f"{per.max():.2f}")
            print(f"    export round trip (mechcal run, mechcal export --format urdf, yourdfpy): "
                  f"max error {err:.2e} m")
            print(f"TARGET {name}: RMS z in [0.8, 1.25] ({rms:.3f}) and round trip <= 1e-9 m ({err:.1e}): "
                  f"{'PASS' if passed else 'FAIL'}")
    print(f"HEADLINE: {'PASS' if ok else 'FAIL'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
