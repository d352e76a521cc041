"""Richardson-extrapolated central differences for the Jacobian tests (not a test module)."""

from __future__ import annotations

import numpy as np

H_LENGTH = 0.1      # mm
H_ANGLE = 1e-4      # rad


def richardson(fun, x, j, h):
    """d fun / d x[..., j] by central differences at h and h/2, Richardson-extrapolated."""

    def central(step):
        xp, xm = x.copy(), x.copy()
        xp[..., j] += step
        xm[..., j] -= step
        return (fun(xp) - fun(xm)) / (2.0 * step)

    return (4.0 * central(h / 2.0) - central(h)) / 3.0


def column_errors(analytic, numeric):
    """Per column: max |analytic - numeric| / max |analytic|  (arrays (n, m, k))."""
    diff = np.abs(analytic - numeric).max(axis=(0, 1))
    scale = np.abs(analytic).max(axis=(0, 1))
    assert (scale > 0).all(), "a Jacobian column is identically zero"
    return diff / scale


def steps_for(kinds):
    return [H_LENGTH if k == "length" else H_ANGLE for k in kinds]


def numeric_jacobians(mech, d, S, V):
    Jd = np.stack([richardson(lambda x: mech.f(x, S, V), d, j, h)
                   for j, h in enumerate(steps_for(mech.parameter_kinds))], axis=-1)
    Jv = np.stack([richardson(lambda x: mech.f(d, S, x), V, j, h)
                   for j, h in enumerate(steps_for(mech.output_kinds))], axis=-1)
    Js = np.stack([richardson(lambda x: mech.f(d, x, V), S, j, h)
                   for j, h in enumerate(steps_for(mech.input_kinds))], axis=-1)
    return Jd, Jv, Js
