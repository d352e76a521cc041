"""The simulated serial arms of bench_convergence.py (not a benchmark).

Five arm families in modified DH (serial_mdh: mm, rad), each measured in
position or in pose, and per case a true machine that differs from the
nominal design the way real ones do when a user first calibrates them:

* the base frame off by a translation of uniform length in [0, 500] mm
  (uniform direction) and a rotation of uniform angle in [0, 45] deg about a
  uniform axis (the true ``base_rz, base_ry, base_rx`` are that rotation's
  Z-Y-X angles: the nominal base frame is the measuring frame);
* the tool point off by a uniform length in [0, 200] mm (uniform direction);
* every joint offset ``theta_i`` off by U(-0.1, 0.1) rad and every length
  ``a_i``, ``d_i`` by U(-5, 5) mm (``alpha_i`` exact).

With ``offsets="extreme"`` (a stress test of the step control, beyond what
users meet) the base is turned by a uniform angle in [0, 180] deg about a
uniform axis and shifted per coordinate U(±500) mm, the tool per coordinate
U(±200) mm, and the joint offsets are up to ±0.3 rad.
With ``offsets="per-axis"`` the base and tool offsets are drawn per
coordinate instead: each of ``base_x, base_y, base_z`` U(±500) mm, each of
``base_rz, base_ry, base_rx`` U(±45) deg, each tool coordinate U(±200) mm
(larger: up to 0.87 m, about 80 deg and 0.35 m).

20 to 60 poses, joint values uniform in each family's ranges, measured with
0.5 mm (x, y, z) and 1 mrad (rx, ry, rz: added to the rotation vector, as
``mechcal.simulate`` adds it) normal noise.  Everything of case ``k`` comes
from ``numpy.random.default_rng([seed, k])``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

PI = np.pi
H = PI / 2
NOISE_MM, NOISE_RAD = 0.5, 1e-3
BASE_MM, BASE_DEG, TOOL_MM, THETA_RAD, LENGTH_MM = 500.0, 45.0, 200.0, 0.1, 5.0
POSES = (20, 60)

# (alpha, a, theta, d) per joint (the link transform Rx(alpha) Tx(a) Rz(theta + q) Tz(d)), tool point,
# joint types and joint ranges (rad, mm for a prismatic joint).
_PANDA = [(0.0, 0.0, 0.0, 333.0), (-H, 0.0, 0.0, 0.0), (H, 0.0, 0.0, 316.0), (H, 82.5, 0.0, 0.0),
          (-H, -82.5, 0.0, 384.0), (H, 0.0, 0.0, 0.0), (H, 88.0, 0.0, 0.0)]
_PANDA_RANGES = [(-2.9, 2.9), (-1.76, 1.76), (-2.9, 2.9), (-3.07, -0.07), (-2.9, 2.9), (-0.02, 3.75),
                 (-2.9, 2.9)]

FAMILIES = {
    # UR10-like 6R, joints 2, 3, 4 parallel (alpha3 = alpha4 = 0): the packaged serial_ur10 design.
    "ur6": dict(joints="RRRRRR", links=None, tool=None,
                ranges=[(-PI, PI), (-PI, 0.0), (-2.8, 2.8), (-PI, PI), (-PI, PI), (-PI, PI)]),
    # Industrial 6R, shoulder offset, axes 2 and 3 parallel, spherical wrist.
    "kuka6": dict(joints="RRRRRR", tool=(0.0, 0.0, 230.0),
                  links=[(0.0, 0.0, 0.0, 400.0), (-H, 150.0, -H, 0.0), (0.0, 610.0, 0.0, 0.0),
                         (-H, 20.0, 0.0, 660.0), (H, 0.0, 0.0, 0.0), (-H, 0.0, 0.0, 0.0)],
                  ranges=[(-2.9, 2.9), (-2.4, 0.6), (-2.1, 2.6), (-3.0, 3.0), (-2.0, 2.0), (-3.0, 3.0)]),
    # Franka-like 7R (Craig's convention as published for the Panda), flange 107 mm + a 100 mm tool.
    "panda7": dict(joints="RRRRRRR", links=_PANDA, tool=(0.0, 0.0, 207.0), ranges=_PANDA_RANGES),
    # Mobile manipulator: a vertical lift (prismatic, 0-600 mm) carrying the 7R arm 200 mm off its axis.
    "mobile8": dict(joints="PRRRRRRR", tool=(0.0, 0.0, 207.0),
                    links=[(0.0, 0.0, 0.0, 300.0), (0.0, 200.0, 0.0, 333.0)] + _PANDA[1:],
                    ranges=[(0.0, 600.0)] + _PANDA_RANGES),
    # 9 joints: a 2-joint torso (yaw, pitch) with the 7R arm's shoulder 500 mm up the torso.
    "torso9": dict(joints="RRRRRRRRR", tool=(0.0, 0.0, 207.0),
                   links=[(0.0, 0.0, 0.0, 400.0), (-H, 0.0, 0.0, 0.0), (H, 0.0, 0.0, 500.0)] + _PANDA[1:],
                   ranges=[(-1.5, 1.5), (-0.5, 0.8)] + _PANDA_RANGES),
}
MEASURES = ("position", "pose")
COMBOS = tuple((f, m) for f in FAMILIES for m in MEASURES)


def design_of(family: str, measure: str, ur10_nominal=None) -> dict:
    """The serial_mdh design mapping of a family (``ur10_nominal``: the packaged UR10 design's)."""
    fam = FAMILIES[family]
    if fam["links"] is None:
        nominal = dict(ur10_nominal)
    else:
        nominal = {}
        for i, (alpha, a, theta, d) in enumerate(fam["links"], start=1):
            nominal.update({f"alpha{i}": alpha, f"a{i}": a, f"theta{i}": theta, f"d{i}": d})
        nominal.update(dict.fromkeys(("base_x", "base_y", "base_z", "base_rz", "base_ry", "base_rx"), 0.0))
        nominal.update(zip(("tool_x", "tool_y", "tool_z"), fam["tool"]))
    return {"units": {"length": "mm", "angle": "rad"}, "joints": list(fam["joints"]), "measure": measure,
            "nominal": {k: float(v) for k, v in nominal.items()}}


def sigma_of(measure: str) -> dict:
    """The stated noise (data units: mm, rad)."""
    out = dict.fromkeys(("x", "y", "z"), NOISE_MM)
    if measure == "pose":
        out.update(dict.fromkeys(("rx", "ry", "rz"), NOISE_RAD))
    return out


@dataclass
class Case:
    """One simulated calibration: the arm, its true parameters, the data."""

    index: int
    family: str
    measure: str
    d_true: np.ndarray
    data: object
    base_mm: float
    base_deg: float
    tool_mm: float

    @property
    def sigma(self) -> dict:
        return sigma_of(self.measure)


def _direction(rng):
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


OFFSETS = ("magnitude", "per-axis", "extreme")
#: ``offsets="extreme"``: a base turned by up to 180 deg, joint offsets up to this (rad).
EXTREME_THETA_RAD = 0.3


def true_parameters(mech, rng, offsets="magnitude"):
    """``(d_true, base offset mm, base angle deg, tool offset mm)`` drawn from ``rng`` (see the module)."""
    from scipy.spatial.transform import Rotation

    names = list(mech.parameter_names)
    d = mech.nominal.copy()
    J = len(mech.joints)
    for i in range(1, J + 1):
        d[names.index(f"theta{i}")] += rng.uniform(-THETA_RAD, THETA_RAD)
        d[names.index(f"a{i}")] += rng.uniform(-LENGTH_MM, LENGTH_MM)
        d[names.index(f"d{i}")] += rng.uniform(-LENGTH_MM, LENGTH_MM)
    base = [names.index(n) for n in ("base_x", "base_y", "base_z", "base_rz", "base_ry", "base_rx")]
    tool_idx = [names.index(n) for n in ("tool_x", "tool_y", "tool_z")]
    nominal_rot = Rotation.from_euler("ZYX", d[base[3:]])
    if offsets == "extreme":
        for i in range(1, J + 1):
            extra = EXTREME_THETA_RAD - THETA_RAD      # beyond the offsets drawn above
            d[names.index(f"theta{i}")] += rng.uniform(-extra, extra)
        shift = rng.uniform(-BASE_MM, BASE_MM, 3)
        d[base[:3]] += shift
        angle = rng.uniform(0.0, np.pi)
        d[base[3:]] = (nominal_rot * Rotation.from_rotvec(angle * _direction(rng))).as_euler("ZYX")
        tool = rng.uniform(-TOOL_MM, TOOL_MM, 3)
        d[tool_idx] += tool
        return d, float(np.linalg.norm(shift)), float(np.degrees(angle)), float(np.linalg.norm(tool))
    if offsets == "per-axis":
        shift = rng.uniform(-BASE_MM, BASE_MM, 3)
        d[base[:3]] += shift
        d[base[3:]] += np.radians(rng.uniform(-BASE_DEG, BASE_DEG, 3))
        angle = (nominal_rot.inv() * Rotation.from_euler("ZYX", d[base[3:]])).magnitude()
        tool = rng.uniform(-TOOL_MM, TOOL_MM, 3)
        d[tool_idx] += tool
        return d, float(np.linalg.norm(shift)), float(np.degrees(angle)), float(np.linalg.norm(tool))
    if offsets != "magnitude":
        raise ValueError(f"offsets: one of {OFFSETS}, got {offsets!r}")
    shift = rng.uniform(0.0, BASE_MM)
    angle = np.radians(rng.uniform(0.0, BASE_DEG))
    d[base[:3]] += shift * _direction(rng)
    d[base[3:]] = (nominal_rot * Rotation.from_rotvec(angle * _direction(rng))).as_euler("ZYX")
    tool = rng.uniform(0.0, TOOL_MM)
    d[tool_idx] += tool * _direction(rng)
    return d, float(shift), float(np.degrees(angle)), float(tool)


def make_case(mech, family, measure, index, seed, offsets="magnitude") -> Case:
    """Case ``index``: truth, poses and noisy data of ``mech`` (the family's arm, measured so)."""
    import mechcal

    rng = np.random.default_rng([int(seed), int(index)])
    d_true, base_mm, base_deg, tool_mm = true_parameters(mech, rng, offsets)
    n = int(rng.integers(POSES[0], POSES[1] + 1))
    lo, hi = np.array(FAMILIES[family]["ranges"], float).T
    S = lo + (hi - lo) * rng.uniform(size=(n, len(lo)))
    noise = [NOISE_MM] * 3 + ([NOISE_RAD] * 3 if measure == "pose" else [])
    sim = mechcal.simulate(mech, None, inputs=S, d_true=d_true, noise=noise,
                           seed=int(rng.integers(2**31)))
    return Case(index, family, measure, d_true, sim.data, base_mm, base_deg, tool_mm)


def combo_of(index: int) -> tuple:
    """The (family, measure) of case ``index``: the ten combinations in turn."""
    return COMBOS[index % len(COMBOS)]
