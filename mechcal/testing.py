"""Finite differences for checking Jacobians: for tests, benchmarks and ``mechcal plugins --check``.

A plugin author checks a mechanism's derivatives with::

    from mechcal.testing import jacobian_errors
    errors = jacobian_errors(mech, mech.nominal, S, V)   # {'df/dd': 3e-12, ...}

Derivatives are central differences at steps ``h`` and ``h/2``, Richardson
extrapolated (error O(h^4)); the error of a column is the largest deviation
relative to the largest entry of that column.
"""

from __future__ import annotations

import numpy as np

__all__ = ["richardson", "central_differences", "numeric_jacobians", "column_errors", "jacobian_errors",
           "steps_for", "H_LENGTH", "H_ANGLE"]

#: Default steps: 0.1 in the length unit (mm), 1e-4 in the angle unit (rad).
H_LENGTH = 0.1
H_ANGLE = 1e-4


def richardson(fun, x, j, h):
    """``d fun / d x[..., j]`` by central differences at ``h`` and ``h/2``, Richardson-extrapolated."""
    x = np.asarray(x, dtype=float)

    def central(step):
        xp, xm = x.copy(), x.copy()
        xp[..., j] += step
        xm[..., j] -= step
        return (np.asarray(fun(xp)) - np.asarray(fun(xm))) / (2.0 * step)

    return (4.0 * central(h / 2.0) - central(h)) / 3.0


def central_differences(fun, x, rel=1e-6):
    """``d fun / dx`` by plain central differences over the last axis of ``x`` (relative steps)."""
    x = np.asarray(x, float)
    cols = []
    for k in range(x.shape[-1]):
        step = np.zeros_like(x)
        h = rel * max(1.0, float(np.abs(x[..., k]).max()))
        step[..., k] = h
        cols.append((fun(x + step) - fun(x - step)) / (2 * h))
    return np.stack(cols, axis=-1)


def steps_for(kinds, length=H_LENGTH, angle=H_ANGLE):
    """One step per kind (``length`` or ``angle``)."""
    return [length if k == "length" else angle for k in kinds]


def numeric_jacobians(mech, d, S, V, steps=None):
    """``(df/dd, df/dv, df/ds)`` of ``mech`` by :func:`richardson`, in that order (not ``evaluate``'s).

    ``steps`` maps a kind to its step (default :data:`H_LENGTH`, :data:`H_ANGLE`);
    or give a callable ``(kind, values) -> step`` for steps relative to the values.
    """
    d, S, V = (np.asarray(a, float) for a in (d, S, V))

    def h(kind, x, j):
        if callable(steps):
            return steps(kind, x[..., j])
        table = {"length": H_LENGTH, "angle": H_ANGLE, **(steps or {})}
        return table[kind]

    Jd = np.stack([richardson(lambda x: mech.f(x, S, V), d, j, h(k, d, j))
                   for j, k in enumerate(mech.parameter_kinds)], axis=-1)
    Jv = np.stack([richardson(lambda x: mech.f(d, S, x), V, j, h(k, V, j))
                   for j, k in enumerate(mech.output_kinds)], axis=-1) if V.shape[1] else \
        np.zeros(S.shape[:1] + (len(mech.constraint_names), 0))
    Js = np.stack([richardson(lambda x: mech.f(d, x, V), S, j, h(k, S, j))
                   for j, k in enumerate(mech.input_kinds)], axis=-1) if S.shape[1] else \
        np.zeros(S.shape[:1] + (len(mech.constraint_names), 0))
    return Jd, Jv, Js


def column_errors(analytic, numeric, floor=0.0):
    """Per column: ``max |analytic - numeric| / max(|analytic|, |numeric|)`` over arrays ``(n, m, k)``.

    ``floor`` is the smallest column size divided by (relative to the largest
    column): columns that are zero in both stay at error 0.
    """
    analytic, numeric = np.asarray(analytic, float), np.asarray(numeric, float)
    diff = np.abs(analytic - numeric).max(axis=(0, 1))
    size = np.maximum(np.abs(analytic).max(axis=(0, 1)), np.abs(numeric).max(axis=(0, 1)))
    low = floor * max(float(size.max(initial=0.0)), 1e-300)
    return diff / np.maximum(size, max(low, 1e-300))


def jacobian_errors(mech, d, S, V, steps=None) -> dict:
    """``{'df/dd': e, 'df/dv': e, 'df/ds': e}``: the worst :func:`column_errors` of each Jacobian."""
    _, Jd, Js, Jv = mech.derivatives(d, S, V)
    Nd, Nv, Ns = numeric_jacobians(mech, d, S, V, steps)
    return {label: float(column_errors(J, N, 1e-12).max(initial=0.0))
            for label, J, N in (("df/dd", Jd, Nd), ("df/dv", Jv, Nv), ("df/ds", Js, Ns))}
