"""Orientations in the forms data files give them: rotation vectors, roll-pitch-yaw, unit quaternions.

mechcal's orientation outputs are rotation vectors ``r`` (``R = exp([r]x)``,
angle ``|r|`` in ``[0, pi]``).  Files may also give

* roll, pitch, yaw in URDF's convention ``R = Rz(yaw) Ry(pitch) Rx(roll)``;
* a unit quaternion ``(qw, qx, qy, qz)``; ``q`` and ``-q`` are the same rotation.

Every conversion goes through the quaternion (no rotation matrix), so it is
accurate at every angle, 0 and pi included (no NaN: at pi the axis is the
quaternion's vector part).  Vectorised over arrays of any shape.
"""

from __future__ import annotations

import numpy as np

__all__ = ["rpy_to_quaternion", "quaternion_to_rotvec", "rpy_to_rotvec", "rotvec_to_quaternion",
           "quaternion_to_matrix", "rotvec_to_matrix", "rpy_to_matrix", "quaternion_norm_error",
           "matrix_to_rpy", "axis_angle_matrix", "QUATERNION_TOLERANCE"]

#: A quaternion whose norm is within this of 1 is normalised; further off it is an error (not a rotation).
QUATERNION_TOLERANCE = 1e-6


def rpy_to_quaternion(roll, pitch, yaw):
    """``(qw, qx, qy, qz)`` of ``Rz(yaw) Ry(pitch) Rx(roll)`` (angles in rad)."""
    hr, hp, hy = (np.asarray(a, float) / 2 for a in (roll, pitch, yaw))
    cr, sr, cp, sp, cy, sy = np.cos(hr), np.sin(hr), np.cos(hp), np.sin(hp), np.cos(hy), np.sin(hy)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


def quaternion_norm_error(qw, qx, qy, qz) -> np.ndarray:
    """``| |q| - 1 |`` per quaternion."""
    return np.abs(np.sqrt(np.square(qw) + np.square(qx) + np.square(qy) + np.square(qz)) - 1.0)


def quaternion_to_rotvec(qw, qx, qy, qz):
    """The rotation vectors ``(rx, ry, rz)`` (rad, angle in [0, pi]) of quaternions (normalised here).

    ``q`` and ``-q`` give the same vector (the sign is chosen with ``qw >= 0``);
    at the angle pi (``qw = 0``) the vector is ``pi`` times the unit axis.
    """
    q = [np.asarray(a, float) for a in (qw, qx, qy, qz)]
    n = np.sqrt(sum(np.square(a) for a in q))
    with np.errstate(invalid="ignore", divide="ignore"):
        w, x, y, z = (a / n for a in q)
    sign = np.where(w < 0, -1.0, 1.0)
    w, x, y, z = np.abs(w), sign * x, sign * y, sign * z
    s = np.sqrt(x * x + y * y + z * z)            # sin(angle / 2)
    small = s < 1e-8
    with np.errstate(invalid="ignore", divide="ignore"):
        # angle / sin(angle / 2) = 2 atan2(s, w) / s; near 0: 2 / w (1 + s^2 / (3 w^2) ...) with w ~ 1
        factor = np.where(small, 2.0 / np.where(small, w, 1.0) * (1 + s * s / 6),
                          2.0 * np.arctan2(s, w) / np.where(small, 1.0, s))
    return factor * x, factor * y, factor * z


def rpy_to_rotvec(roll, pitch, yaw):
    """Rotation vectors of ``Rz(yaw) Ry(pitch) Rx(roll)`` (rad)."""
    return quaternion_to_rotvec(*rpy_to_quaternion(roll, pitch, yaw))


def rotvec_to_quaternion(rx, ry, rz):
    """Unit quaternions ``(qw, qx, qy, qz)`` (``qw >= 0`` for angles up to pi) of rotation vectors."""
    r = [np.asarray(a, float) for a in (rx, ry, rz)]
    t = np.sqrt(sum(np.square(a) for a in r))
    half = np.sinc(t / (2 * np.pi)) / 2          # sin(t / 2) / t, finite at 0
    return (np.cos(t / 2), half * r[0], half * r[1], half * r[2])


def quaternion_to_matrix(qw, qx, qy, qz) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` of quaternions (normalised here)."""
    q = [np.asarray(a, float) for a in (qw, qx, qy, qz)]
    n = np.sqrt(sum(np.square(a) for a in q))
    w, x, y, z = (a / n for a in q)
    rows = [[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]]
    return np.stack([np.stack(np.broadcast_arrays(*r), axis=-1) for r in rows], axis=-2)


def rotvec_to_matrix(rx, ry, rz) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` of rotation vectors."""
    return quaternion_to_matrix(*rotvec_to_quaternion(rx, ry, rz))


def rpy_to_matrix(roll, pitch, yaw) -> np.ndarray:
    """``Rz(yaw) Ry(pitch) Rx(roll)`` as matrices ``(..., 3, 3)``, multiplied out (an independent route)."""
    r, p, y = np.broadcast_arrays(*(np.asarray(a, float) for a in (roll, pitch, yaw)))
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    R = np.empty(r.shape + (3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 0, 2] = cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr
    R[..., 1, 0], R[..., 1, 1], R[..., 1, 2] = sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr
    R[..., 2, 0], R[..., 2, 1], R[..., 2, 2] = -sp, cp * sr, cp * cr
    return R


def matrix_to_rpy(R) -> tuple:
    """``(roll, pitch, yaw)`` with ``R = Rz(yaw) Ry(pitch) Rx(roll)`` (URDF's convention) of one matrix.

    Yaw and pitch come from the first column; roll from what remains, so that
    the three reproduce ``R`` to rounding also next to the gimbal lock.
    """
    R = np.asarray(R, float)
    yaw = float(np.arctan2(R[1, 0], R[0, 0]))
    pitch = float(np.arctan2(-R[2, 0], np.hypot(R[0, 0], R[1, 0])))
    M = rpy_to_matrix(0.0, -pitch, 0.0) @ rpy_to_matrix(0.0, 0.0, -yaw) @ R
    return float(np.arctan2(M[2, 1], M[1, 1])), pitch, yaw


def axis_angle_matrix(axis, angle) -> np.ndarray:
    """The rotation by ``angle`` about the unit ``axis`` (Rodrigues): ``c I + s [a]x + (1 - c) a aᵀ``."""
    a = np.asarray(axis, float)
    c, s = np.cos(angle), np.sin(angle)
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return c * np.eye(3) + s * K + (1 - c) * np.outer(a, a)


def frame_jacobian(P, angles) -> np.ndarray:
    """``∂(R P_i + p)/∂(x, y, z, rz, ry, rx)`` of ``R = Rz Ry Rx``, flattened as ``(3n, 6)`` (row ``3i + k``:
    coordinate ``k`` of point ``i``)."""
    rz, ry, rx = (float(a) for a in angles)
    Z, Y, X = rpy_to_matrix(0.0, 0.0, rz), rpy_to_matrix(0.0, ry, 0.0), rpy_to_matrix(rx, 0.0, 0.0)
    # The derivative of a rotation about axis k by a is its matrix times [e_k]x.
    dZ, dY, dX = (R @ _cross(k) for R, k in ((Z, 2), (Y, 1), (X, 0)))
    n = P.shape[0]
    J = np.empty((n, 3, 6))
    J[:, :, :3] = np.eye(3)
    for j, dR in enumerate((dZ @ Y @ X, Z @ dY @ X, Z @ Y @ dX)):
        J[:, :, 3 + j] = P @ dR.T
    return J.reshape(3 * n, 6)


def _cross(k) -> np.ndarray:
    """``[e_k]x``: the cross-product matrix of the unit vector of axis ``k``."""
    e = np.zeros(3)
    e[k] = 1.0
    return np.array([[0.0, -e[2], e[1]], [e[2], 0.0, -e[0]], [-e[1], e[0], 0.0]])
