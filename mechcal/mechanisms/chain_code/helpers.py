"""Numeric helpers of the serial chains' generated code (copied verbatim into the generated module).

The generated module imports numpy as ``np``; these functions use nothing else.
"""

from __future__ import annotations

import numpy as np


def _rod_a(u):
    """``sin(t) / t`` with ``u = t^2`` (finite at 0)."""
    return np.sinc(np.sqrt(u) / np.pi)


def _rod_b(u):
    """``(1 - cos t) / t^2`` with ``u = t^2`` (``= sinc(t/2)^2 / 2``, finite at 0)."""
    return 0.5 * np.sinc(np.sqrt(u) / (2 * np.pi)) ** 2


_SERIES_U = 0.1      # below it the derivatives use their Taylor series (8 terms: exact to rounding)


def _rod_da(u):
    """``d/du (sin t / t)``: ``(cos t - sin t / t) / (2u)``, its series near 0."""
    u = np.asarray(u, dtype=float)
    series = sum((-1.0) ** k * k * u ** (k - 1) / _factorial(2 * k + 1) for k in range(1, 9))
    t = np.sqrt(np.where(u < _SERIES_U, 1.0, u))
    exact = (np.cos(t) - np.sin(t) / t) / (2 * t * t)
    return np.where(u < _SERIES_U, series, exact)


def _rod_db(u):
    """``d/du ((1 - cos t) / t^2)``: ``(sin t / (2t) - (1 - cos t) / t^2) / u``, series near 0."""
    u = np.asarray(u, dtype=float)
    series = sum((-1.0) ** k * k * u ** (k - 1) / _factorial(2 * k + 2) for k in range(1, 9))
    t = np.sqrt(np.where(u < _SERIES_U, 1.0, u))
    exact = (np.sin(t) / (2 * t) - (1 - np.cos(t)) / (t * t)) / (t * t)
    return np.where(u < _SERIES_U, series, exact)


def _factorial(k):
    out = 1.0
    for j in range(2, k + 1):
        out *= j
    return out


def _rotation_vector(r00, r01, r02, r10, r11, r12, r20, r21, r22):
    """Rotation vectors (angle in [0, pi]) of rotation matrices given entry by entry.

    Via the quaternion, taken from the largest of ``1 + trace`` and the diagonal
    (Shepperd's method): accurate at every angle, 0 and pi included.
    """
    arrays = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in
                                   (r00, r01, r02, r10, r11, r12, r20, r21, r22)))
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = arrays
    tr = r00 + r11 + r22
    choice = np.argmax(np.stack([tr, r00, r11, r22]), axis=0)
    with np.errstate(all="ignore"):
        cases = []
        t = np.sqrt(np.maximum(1 + tr, 0)) * 2      # 4 qw
        cases.append((t / 4, (r21 - r12) / t, (r02 - r20) / t, (r10 - r01) / t))
        t = np.sqrt(np.maximum(1 + r00 - r11 - r22, 0)) * 2
        cases.append(((r21 - r12) / t, t / 4, (r01 + r10) / t, (r02 + r20) / t))
        t = np.sqrt(np.maximum(1 - r00 + r11 - r22, 0)) * 2
        cases.append(((r02 - r20) / t, (r01 + r10) / t, t / 4, (r12 + r21) / t))
        t = np.sqrt(np.maximum(1 - r00 - r11 + r22, 0)) * 2
        cases.append(((r10 - r01) / t, (r02 + r20) / t, (r12 + r21) / t, t / 4))
        quat = [np.choose(choice, [c[k] for c in cases]) for k in range(4)]
        sign = np.where(quat[0] < 0, -1.0, 1.0)
        w = np.abs(quat[0])
        vx, vy, vz = (sign * quat[k] for k in (1, 2, 3))
        n = np.sqrt(vx * vx + vy * vy + vz * vz)
        small = n < 1e-7
        factor = np.where(small, (2 / w) * (1 - n * n / (3 * w * w)),
                          2 * np.arctan2(n, w) / np.where(small, 1.0, n))
    return factor * vx, factor * vy, factor * vz


# ----------------------------------------------------------------- scalar twins, for the compiled loop
# The loop variant of the generated code (``_loop_*``) calls the helpers on one pose's scalars; where
# the vectorised helper above cannot run on scalars under numba, ``<name>__scalar`` is its twin, the
# same formula in the same order (the two agree to rounding; tests/test_compiled.py).
def _rod_da__scalar(u):
    if u < _SERIES_U:
        series = 0.0
        for k in range(1, 9):
            series += (-1.0) ** k * k * u ** (k - 1) / _factorial(2 * k + 1)
        return series
    t = np.sqrt(u)
    return (np.cos(t) - np.sin(t) / t) / (2 * t * t)


def _rod_db__scalar(u):
    if u < _SERIES_U:
        series = 0.0
        for k in range(1, 9):
            series += (-1.0) ** k * k * u ** (k - 1) / _factorial(2 * k + 2)
        return series
    t = np.sqrt(u)
    return (np.sin(t) / (2 * t) - (1 - np.cos(t)) / (t * t)) / (t * t)


def _rotation_vector__scalar(r00, r01, r02, r10, r11, r12, r20, r21, r22):
    tr = r00 + r11 + r22
    if tr >= r00 and tr >= r11 and tr >= r22:         # numpy.argmax: the first of equal largest
        t = np.sqrt(max(1 + tr, 0.0)) * 2
        qw, qx, qy, qz = t / 4, (r21 - r12) / t, (r02 - r20) / t, (r10 - r01) / t
    elif r00 >= r11 and r00 >= r22:
        t = np.sqrt(max(1 + r00 - r11 - r22, 0.0)) * 2
        qw, qx, qy, qz = (r21 - r12) / t, t / 4, (r01 + r10) / t, (r02 + r20) / t
    elif r11 >= r22:
        t = np.sqrt(max(1 - r00 + r11 - r22, 0.0)) * 2
        qw, qx, qy, qz = (r02 - r20) / t, (r01 + r10) / t, t / 4, (r12 + r21) / t
    else:
        t = np.sqrt(max(1 - r00 - r11 + r22, 0.0)) * 2
        qw, qx, qy, qz = (r10 - r01) / t, (r02 + r20) / t, (r12 + r21) / t, t / 4
    sign = -1.0 if qw < 0 else 1.0
    w = abs(qw)
    vx, vy, vz = sign * qx, sign * qy, sign * qz
    n = np.sqrt(vx * vx + vy * vy + vz * vz)
    if n < 1e-7:
        factor = (2 / w) * (1 - n * n / (3 * w * w))
    else:
        factor = 2 * np.arctan2(n, w) / n
    return factor * vx, factor * vy, factor * vz


_HELPERS = (_rod_a, _rod_b, _rod_da, _rod_db, _factorial, _rotation_vector)
_SCALAR_HELPERS = (_rod_da__scalar, _rod_db__scalar, _rotation_vector__scalar)
