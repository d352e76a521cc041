"""Benchmark: parallel axes: how many parameters the `urdf` model identifies against `serial_mdh`.

The arm is examples/urdf_arm/arm6.urdf (axes 2, 3 and 4 parallel), measured at one tool point
(``measure: position``) or in pose (``measure: pose``, the tool frame's orientation too).  The same
arm is converted here to modified DH parameters (Craig): the joint axes at zero, a frame on each
axis with x along the common normal to the next (for parallel axes the normal from the previous
one's foot, d = 0), the base frame on axis 1, the tool point (and rotation) in the last frame; the
conversion is checked (both models' points and rotations agree to 1e-9 at random poses).

On the same 50 random poses at the nominal (noise free), ``identifiable_subset`` (what
``free: identifiable`` keeps) counts each model's identifiable parameters.  The extra parameters of
the URDF model are named by projection: the whitened Jacobian's columns of each URDF parameter
less their part in the span of the MDH model's columns; what is left is what MDH cannot represent:
an axis parallel to the previous one can tilt about the common normal (MDH's alpha) but not about
the third direction, at right angles to the normal and the axis (Hayati's beta), once per parallel
pair (arm6: axes 2-3, normal along z, so ``joint_3_rx``; axes 3-4, normal along x, so ``joint_4_rz``).

    python benchmarks/urdf_parallel_axes.py [--poses 50] [--seed 0]
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _common import git_state  # noqa: E402
from urdf_robots import ARM6, ROOT, load  # noqa: E402

TOOL = [0.05, 0.02, 0.1]          # the tool point on tool0 (m)
SIGMA_M, SIGMA_RAD = 1e-5, 1e-5


def axes_at_zero(mech):
    """``(points, directions, T_tip)``: each movable joint's axis in the base link's frame at q = 0."""
    T = np.eye(4)
    points, dirs = [], []
    for j in mech.chain.joints:
        T = T @ np.asarray(j.pre, float) @ np.asarray(j.origin, float)
        points.append(T[:3, 3].copy())
        dirs.append(T[:3, :3] @ (np.asarray(j.axis, float) / np.linalg.norm(j.axis)))
    return points, dirs, T @ np.asarray(mech.chain.post, float)


def _frame(o, x, z):
    F = np.eye(4)
    F[:3, 0], F[:3, 2], F[:3, 1], F[:3, 3] = x, z, np.cross(z, x), o
    return F


def _perp(v, z):
    v = v - (v @ z) * z
    return v / np.linalg.norm(v)


def mdh_frames(points, dirs):
    """Frames F_0 ... F_n of Craig's convention along the axes (F_0: on axis 1, alpha1 = a1 = 0)."""
    n = len(points)
    ref = np.array([1.0, 0, 0]) if abs(dirs[0][0]) < 0.9 else np.array([0, 1.0, 0])
    frames = [_frame(points[0], _perp(ref, dirs[0]), dirs[0])]
    foot = points[0]                                   # where x_{i-1} meets axis i
    for i in range(n):
        p, u = points[i], dirs[i]
        if i == n - 1:
            frames.append(_frame(foot, _perp(frames[-1][:3, 0], u), u))
            break
        q, w = points[i + 1], dirs[i + 1]
        c = np.cross(u, w)
        if np.linalg.norm(c) > 1e-9:                   # skew or intersecting: the common normal
            A = np.array([[u @ u, -(u @ w)], [u @ w, -(w @ w)]])
            t, s = np.linalg.solve(A, [(q - p) @ u, (q - p) @ w])
            o, nxt = p + t * u, q + s * w
            gap = np.linalg.norm(nxt - o)
            x = (nxt - o) / gap if gap > 1e-12 else c / np.linalg.norm(c)
        else:                                          # parallel: the normal from the previous foot
            o = foot
            off = (q - o) - ((q - o) @ u) * u
            x = off / np.linalg.norm(off)
            nxt = o + off
        frames.append(_frame(o, x, u))
        foot = nxt
    return frames


def _zyx(R):
    return np.arctan2(R[1, 0], R[0, 0]), -np.arcsin(np.clip(R[2, 0], -1, 1)), np.arctan2(R[2, 1], R[2, 2])


def mdh_design(mech, measure):
    """The arm as a ``serial_mdh`` design (mm, rad) with the same tool point (and tool frame)."""
    points, dirs, T_tip = axes_at_zero(mech)
    F = mdh_frames(points, dirs)
    nominal = {}
    for i in range(1, len(F)):
        A = np.linalg.inv(F[i - 1]) @ F[i]
        R, t = A[:3, :3], A[:3, 3]
        alpha = np.arctan2(-R[1, 2], R[2, 2])
        theta = np.arctan2(R[1, 0] * np.cos(alpha) + R[2, 0] * np.sin(alpha), R[0, 0])
        d = -t[1] * np.sin(alpha) + t[2] * np.cos(alpha)
        nominal.update({f"alpha{i}": alpha, f"a{i}": t[0] * 1e3, f"theta{i}": theta, f"d{i}": d * 1e3})
    rz, ry, rx = _zyx(F[0][:3, :3])
    nominal.update(zip(("base_x", "base_y", "base_z"), F[0][:3, 3] * 1e3))
    nominal.update(base_rz=rz, base_ry=ry, base_rx=rx)
    Tn = np.linalg.inv(F[-1]) @ T_tip
    nominal.update(zip(("tool_x", "tool_y", "tool_z"), (Tn[:3, :3] @ TOOL + Tn[:3, 3]) * 1e3))
    design = {"units": {"length": "mm", "angle": "rad"}, "joints": ["R"] * len(points), "measure": measure,
              "nominal": {k: float(v) for k, v in nominal.items()}}
    if measure == "pose":
        design["tool_orientation"] = True
        rz, ry, rx = _zyx(Tn[:3, :3])
        design["nominal"].update(tool_rz=float(rz), tool_ry=float(ry), tool_rx=float(rx))
    return design


def whitened_jacobian(mech, S, scale):
    """Central differences of the forward kinematics, rows divided by the stated noise."""
    d0 = mech.nominal
    sig = np.array([scale[mech.outputs[n]] for n in mech.output_names])
    cols = []
    for j in range(d0.size):
        h = 1e-6 * max(1.0, abs(d0[j]))
        e = np.zeros_like(d0)
        e[j] = h
        cols.append(((mech.forward(d0 + e, S) - mech.forward(d0 - e, S)) / (2 * h) / sig).ravel())
    return np.array(cols).T


def compare(measure, poses, seed):
    import mechcal
    from mechcal.core.identifiability import identifiable_subset
    from mechcal.core.rotations import rotvec_to_matrix

    urdf = load(ARM6, base="base_link", tip="tool0", measure=measure, marker_points=[TOOL])
    mdh = mechcal.load_mechanism("serial_mdh", design=mdh_design(urdf, measure))
    S = urdf.random_inputs(poses, np.random.default_rng(seed))
    Vu, Vm = urdf.forward(urdf.nominal, S), mdh.forward(mdh.nominal, S)
    err = np.abs(Vu[:, :3] - Vm[:, :3] * 1e-3).max()
    if measure == "pose":
        err = max(err, np.abs(rotvec_to_matrix(*Vu[:, 3:].T) - rotvec_to_matrix(*Vm[:, 3:].T)).max())
    out = {"conversion": err}
    scale = {"urdf": {"length": SIGMA_M, "angle": SIGMA_RAD},
             "mdh": {"length": SIGMA_M * 1e3, "angle": SIGMA_RAD}}        # serial_mdh is in mm
    J = {}
    for key, mech in (("urdf", urdf), ("mdh", mdh)):
        data = mechcal.simulate(mech, None, inputs=S, d_true=mech.nominal).data
        sigma = {n: scale[key][mech.outputs[n]] for n in mech.output_names}
        rep = identifiable_subset(mech, data, sigma=sigma)
        out[key] = (len(mech.parameter_names), int(rep.kept.sum()))
        J[key] = whitened_jacobian(mech, S, scale[key])
    # the URDF model's columns outside the span of the MDH model's
    U, s, _ = np.linalg.svd(J["mdh"], full_matrices=False)
    Q = U[:, s > s[0] * 1e-9]
    Ju = J["urdf"] / np.linalg.norm(J["urdf"], axis=0)
    outside = Ju - Q @ (Q.T @ Ju)
    sv = np.linalg.svd(outside, compute_uv=False)
    out["extra_dims"] = int((sv > 1e-6).sum())
    frac = np.linalg.norm(outside, axis=0)
    order = np.argsort(-frac)
    out["extra"] = [(urdf.parameter_names[j], float(frac[j])) for j in order if frac[j] > 1e-6]
    out["ranks"] = (int(np.linalg.matrix_rank(J["urdf"], 1e-9 * np.linalg.norm(J["urdf"], 2))), Q.shape[1])
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    print(f"urdf_parallel_axes: arm6 (axes 2, 3, 4 parallel), {args.poses} random poses, seed {args.seed}; "
          f"mechcal at {git_state(str(ROOT))}")
    for measure in ("position", "pose"):
        r = compare(measure, args.poses, args.seed)
        print(f"\n  measure: {measure}  (MDH conversion checked: largest difference {r['conversion']:.1e})")
        print(f"    serial_mdh: {r['mdh'][1]} identifiable of {r['mdh'][0]} parameters")
        print(f"    urdf:       {r['urdf'][1]} identifiable of {r['urdf'][0]} parameters "
              f"(rank of the whitened Jacobians by SVD: urdf {r['ranks'][0]}, mdh {r['ranks'][1]})")
        print(f"    directions of the urdf model outside the MDH model's span: {r['extra_dims']}")
        print("    urdf parameters by their part outside that span (unit columns):")
        for name, f in r["extra"][:8]:
            print(f"      {name:<14} {f:.3f}")
        print(f"HEADLINE {measure}: urdf {r['urdf'][1]} vs serial_mdh {r['mdh'][1]} identifiable "
              f"(+{r['urdf'][1] - r['mdh'][1]})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
