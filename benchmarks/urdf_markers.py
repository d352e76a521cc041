"""Benchmark: standard errors with three markers on the hand against one, on the same poses.

Per robot (``urdf_robots.py``: arm6, humanoid9), 50 random poses; the true machine has its base frame
off (0.3 m, 0.4 rad) and 0.2-1 mm / mrad errors on its joints (the same by name for both models).  The
one-marker model measures point 1 (``markers: 1``, the tool point at marker 1's place), the
three-marker model points 1, 2 and 3 (``markers: 3``): the same poses, the same noise per coordinate
(50 um).  Each is calibrated with its identifiable set (the frames first among equals); the standard
errors are those at the stated noise (``std_error / sigma_hat``: the residual variance of one noise
draw would blur the ratio).  Printed per parameter identifiable in both: the SE with 1 and with 3
markers and their ratio (1/sqrt(3) = 0.577 if the markers only repeated the same information), and the
parameters only the three markers identify.

    python benchmarks/urdf_markers.py [--poses 50] [--seed 0]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _common import git_state  # noqa: E402
from urdf_robots import ROOT, frame_names, load, robot_path  # noqa: E402

POINTS = [[0.06, 0.0, 0.03], [-0.03, 0.05, 0.03], [-0.03, -0.05, 0.05]]
NOISE = 5e-5


def fit(mech, S, d_by_name, seed):
    import mechcal
    from mechcal.core.identifiability import identifiable_subset

    names = list(mech.parameter_names)
    d = np.array([d_by_name.get(n, v) for n, v in zip(names, mech.nominal)])
    sigma = dict.fromkeys(mech.output_names, NOISE)
    exact = mechcal.simulate(mech, None, inputs=S, d_true=d).data
    frames = frame_names(mech)
    order = [n for n in names if n in frames] + [n for n in names if n not in frames]
    kept = identifiable_subset(mech, exact, sigma=sigma, d=d, priority=order).kept
    data = mechcal.simulate(mech, None, inputs=S, d_true=d, noise=NOISE, seed=seed).data
    r = mechcal.calibrate(mech, data, free=[n for n, k in zip(names, kept) if k], sigma=sigma, d0=d)
    se = r.std_error / r.sigma_hat
    return {n: se[j] for j, n in enumerate(names) if kept[j]}, mech


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    print(f"urdf_markers: 3 markers against 1, {args.poses} poses, {NOISE * 1e6:g} um per coordinate, seed "
          f"{args.seed}; mechcal at {git_state(str(ROOT))}")
    with tempfile.TemporaryDirectory() as folder:
        for robot in ("arm6", "humanoid9"):
            path, options = robot_path(robot, folder)
            one = load(path, **options, marker_points=POINTS[:1])
            three = load(path, **options, markers=3, marker_points=POINTS)
            rng = np.random.default_rng([args.seed, len(robot)])
            S = one.random_inputs(args.poses, rng)
            truth = dict(base_x=0.3, base_y=-0.2, base_z=0.1, base_rz=0.4, base_ry=-0.1, base_rx=0.2)
            for n in one.parameter_names:
                if n not in frame_names(one):
                    truth[n] = rng.uniform(0.2, 1.0) * 1e-3 * rng.choice((-1.0, 1.0))
            se1, _ = fit(one, S, truth, 1)
            se3, _ = fit(three, S, truth, 1)
            common = [n for n in one.parameter_names if n in se1 and n in se3]
            print(f"\n  {robot}: {len(se1)} identifiable with 1 marker, {len(se3)} with 3; {len(common)} "
                  f"in both (joints and base frame)")
            print(f"    {'parameter':<18}{'SE 1 marker':>13}{'SE 3 markers':>14}{'ratio':>8}")
            ratios = []
            for n in common:
                unit, f = ("um", 1e6) if one.parameters[n] == "length" else ("urad", 1e6)
                ratios.append(se3[n] / se1[n])
                print(f"    {n:<18}{se1[n] * f:10.2f} {unit:<3}{se3[n] * f:10.2f} {unit:<4}{ratios[-1]:7.3f}")
            only = [n for n in se3 if n not in se1 and not n.startswith("marker")]
            q = np.quantile(ratios, [0.0, 0.5, 1.0])
            print(f"    only with 3 markers: {', '.join(only) or 'none'}")
            print(f"HEADLINE {robot}: SE(3 markers) / SE(1 marker) over {len(common)} parameters: median "
                  f"{q[1]:.3f}, range {q[0]:.3f} to {q[2]:.3f}, geometric mean "
                  f"{np.exp(np.mean(np.log(ratios))):.3f} (1/sqrt(3) = 0.577)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
