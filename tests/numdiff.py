"""Finite differences for the Jacobian tests (not a test module): mechcal.testing, and one stricter check."""

from __future__ import annotations

import numpy as np

from mechcal.testing import H_ANGLE, H_LENGTH, numeric_jacobians, richardson, steps_for  # noqa: F401


def column_errors(analytic, numeric):
    """Per column: max |analytic - numeric| / max |analytic|  (arrays (n, m, k)); no column may be zero."""
    diff = np.abs(analytic - numeric).max(axis=(0, 1))
    scale = np.abs(analytic).max(axis=(0, 1))
    assert (scale > 0).all(), "a Jacobian column is identically zero"
    return diff / scale
