"""Convert the UR10 MDH benchmark (JSON) into mechcal files.

Writes into OUTPUT (created if needed):

* ``design.yaml``         the benchmark's nominal as a ``serial_mdh`` design (6R, tool position);
* ``calibration.csv``     50 poses: ``pose, q1..q6, x, y, z`` (measured positions);
* ``validation.csv``      50 held-out poses, same columns;
* ``truth.yaml``          the true parameters by name, the noise, and the source;
* ``pipeline.yaml``       ``mechanism: {name: serial_mdh, design: design.yaml}``,
                          ``parameters: {free: identifiable}``.

The benchmark's conventions map 1:1 onto ``serial_mdh``: the MDH rows
``[alpha, a, theta, d]`` are ``alpha_i, a_i, theta_i, d_i``; the base vector
``[x, y, z, rz, ry, rx]`` is ``base_x ... base_rx`` (``T_base = Trans Rz Ry Rx``);
the tool point is ``tool_x, tool_y, tool_z``.  The conversion checks it: the model
at the true parameters must reproduce the benchmark's noise-free positions.

Run from the repository root::

    python3 benchmarks/ur10_convert.py /work/shared/benchmarks/serial_ur10_mdh.json /tmp/ur10
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from mechcal.mechanisms.serial_mdh import SerialMDH, parameter_names  # noqa: E402

# The benchmark's error model ('about'): U(+-1 mm) on lengths, U(+-0.1 deg) on angles.
MANUFACTURING_ERRORS = {"length_mm": [0.0, 1.0], "angle_rad": [0.0, float(np.deg2rad(0.1))]}


def parameter_vector(block) -> np.ndarray:
    """``{'mdh': 6x4, 'base': 6, 'tool': 3}`` -> the 33 values in ``serial_mdh`` order."""
    mdh = np.asarray(block["mdh"], dtype=float)
    if mdh.ndim != 2 or mdh.shape[1] != 4:
        raise ValueError(f"mdh: expected rows [alpha, a, theta, d], got shape {mdh.shape}")
    return np.concatenate([mdh.ravel(), np.asarray(block["base"], float), np.asarray(block["tool"], float)])


def check_conventions(bench) -> int:
    conv = bench.get("conventions", {})
    if conv.get("mdh_columns", ["alpha", "a", "theta", "d"]) != ["alpha", "a", "theta", "d"]:
        raise ValueError(f"unexpected mdh_columns {conv.get('mdh_columns')}")
    n = len(bench["nominal"]["mdh"])
    names = tuple(bench.get("parameter_names") or parameter_names(n))
    if names != parameter_names(n):
        raise ValueError("the benchmark's parameter names differ from serial_mdh's: "
                         f"{names} vs {parameter_names(n)}")
    return n


def design_dict(bench, n) -> dict:
    names = parameter_names(n)
    nominal = dict(zip(names, (float(x) for x in parameter_vector(bench["nominal"]))))
    return {
        "description": f"{bench.get('name', 'benchmark')}: nominal design (converted by ur10_convert.py)",
        "units": {"length": "mm", "angle": "rad"},
        "joints": ["R"] * n,
        "measure": "position",
        "nominal": nominal,
        "inputs": [f"q{i}" for i in range(1, n + 1)],
        "outputs": ["x", "y", "z"],
        "manufacturing_errors": MANUFACTURING_ERRORS,
    }


def write_csv(path: Path, q, p, header_lines):
    q, p = np.asarray(q, float), np.asarray(p, float)
    n = q.shape[1]
    with open(path, "w") as fh:
        for line in header_lines:
            fh.write(f"# {line}\n")
        fh.write("# units: length=mm, angle=rad\n")
        fh.write(",".join(["pose"] + [f"q{i}" for i in range(1, n + 1)] + ["x", "y", "z"]) + "\n")
        for k, (qq, pp) in enumerate(zip(q, p)):
            fh.write(",".join([str(k)] + [repr(float(x)) for x in qq] + [repr(float(x)) for x in pp]) + "\n")


PIPELINE = """\
# UR10-like arm measured by a laser tracker (converted from {source}).
# Calibrate the maximal identifiable subset of the 33 MDH/base/tool parameters.
mechanism:
  name: serial_mdh
  design: design.yaml

data:
  calibration: calibration.csv   # 50 poses, # units: length=mm, angle=rad
  validation: validation.csv     # 50 held-out poses

parameters:
  free: identifiable             # rank-revealing QR on the scaled Jacobian at the nominal

weights:
  sigma: {{x: {sigma}, y: {sigma}, z: {sigma}}}   # tracker noise, 1 sigma, mm

solver:
  max_iterations: 20

output:
  directory: results
"""


def convert(json_path, out_dir) -> dict:
    json_path, out = Path(json_path), Path(out_dir)
    bench = json.loads(json_path.read_text())
    n = check_conventions(bench)
    out.mkdir(parents=True, exist_ok=True)
    design = design_dict(bench, n)
    (out / "design.yaml").write_text(
        "# serial_mdh design converted from " + str(json_path) + "\n"
        + yaml.safe_dump(design, sort_keys=False, width=100))
    sigma = float(bench.get("noise_sigma_mm", 0.0))
    names = parameter_names(n)
    truth = parameter_vector(bench["truth"])
    header = [f"{bench.get('name', 'benchmark')} ({json_path.name}): measured tool positions, "
              f"noise N(0, {sigma:g} mm) per axis", "truth: truth.yaml"]
    for key in ("calibration", "validation"):
        write_csv(out / f"{key}.csv", bench[key]["q"], bench[key]["p_meas"], header)
    truth_doc = {
        "mechanism": "serial_mdh",
        "source": str(json_path),
        "units": {"length": "mm", "angle": "rad"},
        "noise": {"outputs": sigma},
        "d_true": dict(zip(names, (float(x) for x in truth))),
    }
    (out / "truth.yaml").write_text(yaml.safe_dump(truth_doc, sort_keys=False, width=100))
    (out / "pipeline.yaml").write_text(PIPELINE.format(source=json_path.name, sigma=sigma))

    # The model at the truth must give the benchmark's noise-free positions.
    mech = SerialMDH.from_design(out / "design.yaml")
    worst = 0.0
    for key in ("calibration", "validation"):
        if "p_true" in bench[key]:
            p = mech.forward(truth, np.asarray(bench[key]["q"], float))
            worst = max(worst, float(np.abs(p - np.asarray(bench[key]["p_true"], float)).max()))
    if worst > 1e-6:
        raise SystemExit(f"convention mismatch: the model at the truth is {worst:.3g} mm off p_true")
    return {"out": out, "n_joints": n, "check_mm": worst,
            "n_calibration": len(bench["calibration"]["q"]), "n_validation": len(bench["validation"]["q"])}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("json", help="the benchmark JSON (serial_ur10_mdh.json)")
    ap.add_argument("out", help="output folder")
    args = ap.parse_args(argv)
    info = convert(args.json, args.out)
    print(f"wrote {info['out']}/: design.yaml, calibration.csv ({info['n_calibration']} poses), "
          f"validation.csv ({info['n_validation']} poses), truth.yaml, pipeline.yaml")
    print(f"check: serial_mdh at the true parameters reproduces the benchmark's p_true to "
          f"{info['check_mm']:.2g} mm")


if __name__ == "__main__":
    main()
