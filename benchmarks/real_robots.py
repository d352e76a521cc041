"""Benchmark: real measured robots, as a user's first try meets them (5-fold cross-validation from the URDF).

The data are not ours and are not committed: give the path of a checkout (or a
bare git mirror) of FIGAROH's examples repository (github.com/thanhndv212/figaroh-examples),
which holds, with their URDFs:

* TIAGo (a mobile manipulator's 8-joint arm: a prismatic torso lift and seven
  revolute joints), 34 poses of motion-capture markers on the hand (the file's
  4th marker repeats its 3rd and is left out: 3 markers);
* TALOS (a humanoid's 9-joint left arm with its 2-joint torso), 61 poses of one
  contact point;
* UR10 (a 6-axis arm), 23 poses of the tool's position and orientation
  (roll, pitch, yaw) from a camera.

Each data set is split into 5 seeded folds; every fold is calibrated on the
other four from the URDF's nominal model (the base frame at the instrument's
origin, tool and markers unknown) and scored on its own poses: the held-out
3-D distance RMS per measured point (mm).  Four calibrations per fold:
``initial: design`` and ``initial: auto`` with ``free: identifiable``, the
frames alone, and ``select: cross_validation``.  Sigma: 1 mm on positions,
10 mrad on orientations.

    python benchmarks/real_robots.py PATH_TO_FIGAROH_EXAMPLES [--folds 5] [--seed 0]
"""

from __future__ import annotations

import argparse
import csv
import io
import subprocess
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))
from _common import git_state  # noqa: E402

#: robot -> (URDF, options, data file, columns renamed, columns left out)
ROBOTS = {
    "tiago": ("examples/tiago/urdf/tiago_no_hand.urdf",
              dict(base="torso_fixed_link", tip="arm_7_link", markers=3),
              "examples/tiago/data/calibration/mocap/qualysis_base_hand_calibration.csv", {},
              ("x4", "y4", "z4")),
    "talos": ("examples/talos/urdf/talos_full_v2.urdf", dict(base="base_link", tip="gripper_left_base_link"),
              "examples/talos/data/talos_left_arm_02_10_contact.csv", {"x1": "x", "y1": "y", "z1": "z"},
              ("t",)),
    "ur10": ("examples/ur10/urdf/ur10_robot.urdf", dict(base="base_link", tip="wrist_3_link", measure="pose"),
             "examples/ur10/data/calibration.csv",
             {"x1": "x", "y1": "y", "z1": "z", "phix1": "roll", "phiy1": "pitch", "phiz1": "yaw"}, ()),
}


def read(repo: Path, name: str) -> bytes:
    """A file of the repository: from its work tree, or by ``git show`` from a bare mirror."""
    if (repo / name).is_file():
        return (repo / name).read_bytes()
    return subprocess.run(["git", "-C", str(repo), "show", f"HEAD:{name}"], check=True,
                          capture_output=True).stdout


def as_mechcal_csv(raw: bytes, rename: dict, drop: tuple) -> str:
    rows = list(csv.DictReader(io.StringIO(raw.decode())))
    cols = [c for c in rows[0] if c not in drop]
    out = ["# units: length=m, angle=rad", ",".join(["pose"] + [rename.get(c, c) for c in cols])]
    out += [",".join([str(i)] + [r[c] for c in cols]) for i, r in enumerate(rows)]
    return "\n".join(out) + "\n"


def held_out_rms(mech, residual) -> float:
    """3-D distance RMS (mm) over the measured points of the held-out poses (lost markers left out)."""
    pos = [j for j, k in enumerate(mech.output_kinds) if k == "length"]
    e = residual[:, pos].reshape(len(residual), -1, 3)
    return 1e3 * float(np.sqrt(np.nanmean(np.sum(e * e, axis=2))))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("figaroh", type=Path, help="a checkout or bare mirror of figaroh-examples")
    ap.add_argument("--folds", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    import mechcal
    from mechcal.core.compensation.cross_validation import fold_labels

    warnings.simplefilter("ignore")
    print(f"real_robots: mechcal at {git_state(str(ROOT))}; data from {args.figaroh}")
    summary = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, (urdf, options, data_file, rename, drop) in ROBOTS.items():
            urdf_path = Path(tmp) / Path(urdf).name
            urdf_path.write_bytes(read(args.figaroh, urdf))
            csv_path = Path(tmp) / f"{name}.csv"
            csv_path.write_text(as_mechcal_csv(read(args.figaroh, data_file), rename, drop))
            mech = mechcal.load_mechanism("urdf", design=urdf_path, **options)
            data = mechcal.read_measurements(csv_path, mech)
            sigma = {o: (1e-3 if k == "length" else 1e-2)
                     for o, k in zip(mech.output_names, mech.output_kinds)}
            frames = set(mech.frames.parameter_names)
            others = [p for p in mech.parameter_names if p not in frames]
            runs = {"design": dict(free="identifiable", initial="design"), "auto": dict(free="identifiable"),
                    "frames": dict(free="identifiable", fixed=others),
                    "cv": dict(free="identifiable", select="cross_validation")}
            labels = fold_labels(data.n, args.folds, args.seed)
            print(f"\n{name}: {data.n} poses, {len(mech.parameter_names)} parameters, {args.folds} folds")
            print(f"  {'fold':<5}{'nominal':>9}" + "".join(f"{r:>34}" for r in runs))
            for fold in range(args.folds):
                train, test = np.flatnonzero(labels != fold), np.flatnonzero(labels == fold)
                cells = []
                for label, kw in runs.items():
                    try:
                        r = mechcal.calibrate(mech, data.subset(train), sigma=sigma,
                                              validation=data.subset(test), **kw)
                    except mechcal.UserError as exc:
                        cells.append(f"{'error: ' + str(exc)[:24]:>34}")
                        summary.setdefault((name, label), []).append((np.nan, "error", "error"))
                        continue
                    rms = held_out_rms(mech, r.validation.residual)
                    nominal = held_out_rms(mech, r.validation.residual_nominal)
                    warn = "!" if r.frames_only is not None and r.frames_only.worse else " "
                    cells.append(f"{r.status.name[:12]:>13} {r.verdict.code:>8}{warn}{int(r.free.sum()):3d} "
                                 f"{rms:7.2f}")
                    summary.setdefault((name, label), []).append((rms, r.verdict.code, r.status.name))
                print(f"  {fold:<5}{nominal:9.0f}" + "".join(cells))
    print("\n(cells: status, verdict, '!' where the frames-only check warned, free parameters, held-out "
          "3-D RMS mm)\n")
    print(f"{'robot':<8}{'start':<9}{'converged':>10}{'fails':>7}{'mean held-out mm':>18}")
    for (name, label), rows in summary.items():
        rms = np.array([r[0] for r in rows])
        conv = sum(r[2] in ("DEVIATIONS_STALLED", "SMALL_STEP") for r in rows)
        fails = sum(r[1] == "fails" for r in rows)
        print(f"{name:<8}{label:<9}{conv:>7}/{len(rows)}{fails:>7}{np.nanmean(rms):18.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
