"""Helpers shared by the self-calibration benchmarks (benchmarks/selfcal_*.py; not a benchmark).

The 7-leg hexapod, its workspace, self-calibration data (legs only), and the
gauge-free judgement of a calibrated model: the model is brought into the true
machine's frames by the best rigid alignment of its joints (a base-frame and a
platform-frame rigid motion, exact), then the true machine is commanded with
the model's inverse kinematics at held-out target poses and its reached pose
compared with the target.
"""

from __future__ import annotations

import os
import sys
import time
import warnings
from dataclasses import replace

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)
if HERE not in sys.path:
    sys.path.insert(0, HERE)

os.environ.setdefault("MECHCAL_CACHE_DIR", "/tmp/mc_cache_h4")

from _common import blas_threads, git_state  # noqa: E402

import mechcal  # noqa: E402
from mechcal.errors import RankDeficiencyWarning  # noqa: E402

#: The 12 gauge parameters held at nominal for a fixed-gauge solve (b1 -> b2 and a1 -> a2 run along y).
GAUGE_HOLD = ["b1_x", "b1_y", "b1_z", "b2_x", "b2_z", "b3_z",
              "a1_x", "a1_y", "a1_z", "a2_x", "a2_z", "a3_z"]
LEG_SIGMA = 1e-3                                  # mm: 1 um on every leg reading
SIGMA = {f"s{i}": LEG_SIGMA for i in range(1, 8)}
#: Parameter indices of the base joints (b1..b7) and the platform joints (a1..a7), (7, 3) each.
BASE_IDX = np.r_[0:18, 42:45].reshape(7, 3)
PLAT_IDX = np.r_[18:36, 45:48].reshape(7, 3)


def header(title):
    print(title)
    print(f"mechcal {getattr(mechcal, '__version__', '?')}, commit {git_state(ROOT)}; BLAS threads: "
          f"{blas_threads()}; numpy {np.__version__}; {os.cpu_count()} CPUs")


def hexapod7():
    return mechcal.load_mechanism("hexapod", legs=7)


def poses(n, tilt=0.3, seed=0, xy=100.0, z=(650.0, 800.0)):
    """``n`` poses uniform in x, y in ±xy, z in ``z``, each angle in ±tilt (as tests/test_selfcal.py)."""
    rng = np.random.default_rng(seed)
    lo = np.array([-xy, -xy, z[0], -tilt, -tilt, -tilt])
    hi = np.array([xy, xy, z[1], tilt, tilt, tilt])
    return lo + (hi - lo) * rng.uniform(size=(n, 6))


def self_data(sim, mech):
    """The simulated legs alone: every output unmeasured."""
    return replace(sim.data, V=np.full_like(sim.data.V, np.nan), unmeasured=tuple(mech.output_names))


def quiet(fn, *args, **kw):
    """Call ``fn`` with the rank-deficiency (gauge) and fit warnings silenced."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RankDeficiencyWarning)
        warnings.simplefilter("ignore", mechcal.FitWarning)
        return fn(*args, **kw)


def median_time(fn, repeat):
    """``(median seconds, all times, last return value)`` of ``repeat`` calls."""
    times, out = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times)), times, out


# ---------------------------------------------------------------------------- frames and alignment
def kabsch(P, Q):
    """``(R, t)`` minimising ``sum |R p_i + t - q_i|^2`` (exact, proper rotation)."""
    pc, qc = P.mean(axis=0), Q.mean(axis=0)
    H = (P - pc).T @ (Q - qc)
    U, _, Vt = np.linalg.svd(H)
    s = np.sign(np.linalg.det(Vt.T @ U.T))
    R = Vt.T @ np.diag([1.0, 1.0, s]) @ U.T
    return R, qc - R @ pc


def joints(d):
    d = np.asarray(d, float)
    return d[BASE_IDX], d[PLAT_IDX]


def with_joints(d, B, A):
    out = np.array(d, float, copy=True)
    out[BASE_IDX] = B
    out[PLAT_IDX] = A
    return out


def align(d_model, d_true):
    """``d_model`` moved into ``d_true``'s frames: the best base and platform rigid motions of its joints.

    Returns ``(d_aligned, rms joint distance before, after)`` (mm).
    """
    B, A = joints(d_model)
    Bt, At = joints(d_true)
    Rb, tb = kabsch(B, Bt)
    Ra, ta = kabsch(A, At)
    out = with_joints(d_model, B @ Rb.T + tb, A @ Ra.T + ta)
    before = np.sqrt(np.mean(np.r_[np.sum((B - Bt) ** 2, 1), np.sum((A - At) ** 2, 1)]))
    Bo, Ao = joints(out)
    after = np.sqrt(np.mean(np.r_[np.sum((Bo - Bt) ** 2, 1), np.sum((Ao - At) ** 2, 1)]))
    return out, float(before), float(after)


def align_check(d_model, d_true):
    """Relative improvement of the aligned joint cost by scipy least_squares on the 12 rigid-motion
    variables started at the closed-form (Kabsch) solution: ~0 says Kabsch is the optimum."""
    from scipy.optimize import least_squares
    from scipy.spatial.transform import Rotation

    d_al, _, _ = align(d_model, d_true)
    B, A = joints(d_al)
    Bt, At = joints(d_true)

    def res(x):
        Rb, Ra = Rotation.from_rotvec(x[0:3]).as_matrix(), Rotation.from_rotvec(x[6:9]).as_matrix()
        return np.r_[(B @ Rb.T + x[3:6] - Bt).ravel(), (A @ Ra.T + x[9:12] - At).ravel()]

    c0 = 0.5 * np.sum(res(np.zeros(12)) ** 2)
    sol = least_squares(res, np.zeros(12), xtol=1e-15, ftol=1e-15, gtol=1e-15)
    return float((c0 - sol.cost) / c0)


# ---------------------------------------------------------------------------- positioning
def rotation_matrix(phi):
    from mechcal.mechanisms.hexapod import rotation_matrix as rm

    return rm(phi)


def positioning_error(mech, d_model, d_true, Vc):
    """Position (mm) and orientation (rad) errors ``(n,)`` of the true machine commanded by ``d_model``.

    Commands: the model's inverse kinematics at the targets ``Vc``; where the
    true machine goes: its forward kinematics (legs 1-6, from ``Vc``).
    """
    from scipy.spatial.transform import Rotation

    S = mech.inverse(d_model, Vc)
    V = mech.forward(d_true, S, V0=Vc)
    pos = np.linalg.norm(V[:, :3] - Vc[:, :3], axis=1)
    dR = rotation_matrix(V[:, 3:]) @ np.transpose(rotation_matrix(Vc[:, 3:]), (0, 2, 1))
    rot = Rotation.from_matrix(dR).magnitude()
    return pos, rot


#: Lever (mm) that turns an orientation error into a length for :func:`best_frames`: the platform radius.
LEVER = 250.0


def best_frames(mech, d_model, d_true, Vc):
    """``d_model`` with the 12 gauge variables chosen for the least positioning error at ``Vc``.

    A base-frame and a platform-frame rigid motion (exact, finite rotations) of
    ``d_model``'s joints, fitted by scipy least_squares to the position errors
    (mm) and orientation errors (rad x LEVER) of the true machine commanded by
    the model at the targets ``Vc``: the frames that would serve the model best
    (fit them on other poses than those the model is judged on).  Free of the
    frame error that :func:`align` brings in through the joints' own errors.
    """
    from scipy.optimize import least_squares
    from scipy.spatial.transform import Rotation

    B, A = joints(d_model)

    def model(x):
        Rb, Ra = Rotation.from_rotvec(x[0:3]).as_matrix(), Rotation.from_rotvec(x[6:9]).as_matrix()
        return with_joints(d_model, B @ Rb.T + x[3:6], A @ Ra.T + x[9:12])

    def res(x):
        S = mech.inverse(model(x), Vc)
        V = mech.forward(d_true, S, V0=Vc)
        dR = rotation_matrix(V[:, 3:]) @ np.transpose(rotation_matrix(Vc[:, 3:]), (0, 2, 1))
        return np.r_[(V[:, :3] - Vc[:, :3]).ravel(), LEVER * Rotation.from_matrix(dR).as_rotvec().ravel()]

    sol = least_squares(res, np.zeros(12), x_scale=np.r_[[1e-3] * 3, [0.3] * 3, [1e-3] * 3, [0.3] * 3],
                        xtol=1e-12, ftol=1e-12)
    return model(sol.x)


def error_stats(pos, rot):
    """``(rms pos um, max pos um, rms rot urad, max rot urad)``."""
    return (1e3 * float(np.sqrt(np.mean(pos ** 2))), 1e3 * float(pos.max()),
            1e6 * float(np.sqrt(np.mean(rot ** 2))), 1e6 * float(rot.max()))


def angular_velocity_map(phi):
    """``E (n, 3, 3)``: the rotation vector of ``R(phi + dphi) R(phi)ᵀ`` is ``E dphi`` (R = Rz Ry Rx)."""
    phi = np.atleast_2d(phi)
    n = len(phi)
    cy, sy = np.cos(phi[:, 1]), np.sin(phi[:, 1])
    cz, sz = np.cos(phi[:, 2]), np.sin(phi[:, 2])
    E = np.zeros((n, 3, 3))
    E[:, :, 0] = np.c_[cz * cy, sz * cy, -sy]        # Rz Ry e_x
    E[:, :, 1] = np.c_[-sz, cz, np.zeros(n)]          # Rz e_y
    E[:, 2, 2] = 1.0                                  # e_z
    return E


def pose_sensitivity(mech, d, Vc):
    """``G (n, 6, p)``: ``[dp; dω]`` of the reached pose per unit error ``d_model - d_true``.

    Commanded by a model ``d + δ``, the true machine ``d`` reaches
    ``v_c + Jv⁻¹ Jd δ`` (legs 1-6: df/ds = -1); orientation as a rotation vector.
    """
    S = mech.inverse(d, Vc)
    _, Jd, _, Jv = mech.derivatives(d, S, Vc)
    G = np.linalg.solve(Jv[:, :6, :], Jd[:, :6, :])
    G[:, 3:] = angular_velocity_map(Vc[:, 3:]) @ G[:, 3:]
    return G


def gauge_projector(mech, d):
    """``P (p, p)``: removes the 12 gauge motions (least squares in the joints' coordinates).

    This is the linearisation of :func:`align`: whatever gauge a solution is in,
    ``P (d_hat - d_true)`` is the error left after the best rigid alignment.
    """
    G = np.column_stack(list(mech.gauge_directions(d).values()))
    return np.eye(G.shape[0]) - G @ np.linalg.pinv(G)


def best_frames_operator(mech, d, Vf, Vc):
    """``M (n_c, 6, p)``: the pose error at ``Vc`` per unit parameter error once the frames are
    refitted on ``Vf`` as :func:`best_frames` does (linearised).  ``M`` annihilates the gauge."""
    Gf, Gc = pose_sensitivity(mech, d, Vf), pose_sensitivity(mech, d, Vc)
    Gam = np.column_stack(list(mech.gauge_directions(d).values()))
    w = np.r_[[1.0] * 3, [LEVER] * 3][None, :, None]
    Gfw = (w * Gf).reshape(-1, Gf.shape[2])
    H = Gfw @ Gam
    return Gc - (Gc @ Gam) @ (np.linalg.pinv(H) @ Gfw)


def predicted_rms(G, C):
    """Predicted RMS position (um) and orientation (urad) error over poses from a covariance ``C``."""
    cov = np.einsum("nip,pq,njq->nij", G, C, G)
    tr = np.diagonal(cov, axis1=1, axis2=2)
    return 1e3 * float(np.sqrt(np.mean(tr[:, :3].sum(1)))), 1e6 * float(np.sqrt(np.mean(tr[:, 3:].sum(1))))


def prior_covariance(mech):
    """Covariance of the simulated manufacturing errors: ``E e^2`` of |e| uniform in the design's range."""
    lo, hi = mech.design.extras["manufacturing_errors"]["length_mm"]
    var = (hi ** 3 - lo ** 3) / (3.0 * (hi - lo)) if hi > lo else lo ** 2
    return np.eye(len(mech.parameter_names)) * var
