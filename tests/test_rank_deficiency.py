"""Exactly redundant parameters: rank p-1, a named null direction, the minimum-norm step.

Small sympy-defined mechanisms where only ``a + b`` (or ``a + 2 b``) enters
the model.  The calibration must not crash: it reports the rank, names the
combination the data cannot determine, gives NaN standard errors (with a
note) for the parameters on it, finite results elsewhere, warns with
``RankDeficiencyWarning`` and returns the minimum-norm change from the start.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import sympy as sp

import mechcal
from mechcal.core.data import from_arrays
from mechcal.core.design import Design
from mechcal.mechanisms.symbolic import SymbolicMechanism


class _Planar(SymbolicMechanism):
    inputs = {"s": "angle"}
    outputs = {"x": "length", "y": "length"}
    constraints = {"x": "length", "y": "length"}


class SumArm(_Planar):
    """A point on a circle of radius a + b around (c, e): only a + b is observable."""

    name = "test_sum_arm"
    parameters = {"a": "length", "b": "length", "c": "length", "e": "length"}

    def forward_expressions(self, d, s):
        R = d["a"] + d["b"]
        return [R * sp.cos(s["s"]) + d["c"], R * sp.sin(s["s"]) + d["e"]]


class LinearSum(SymbolicMechanism):
    """v = (a + b) + c s: linear, one output."""

    name = "test_linear_sum"
    parameters = {"a": "length", "b": "length", "c": "length"}
    inputs = {"s": "length"}
    outputs = {"v": "length"}
    constraints = {"v": "length"}

    def forward_expressions(self, d, s):
        return [d["a"] + d["b"] + d["c"] * s["s"]]


class WeightedSum(LinearSum):
    """v = (a + 2 b) s + c: null direction a - 0.5 b, unequal column norms."""

    name = "test_weighted_sum"

    def forward_expressions(self, d, s):
        return [(d["a"] + 2 * d["b"]) * s["s"] + d["c"]]


class DoubleSum(SymbolicMechanism):
    """v = a + b + c + e s: two null directions."""

    name = "test_double_sum"
    parameters = {"a": "length", "b": "length", "c": "length", "e": "length"}
    inputs = {"s": "length"}
    outputs = {"v": "length"}
    constraints = {"v": "length"}

    def forward_expressions(self, d, s):
        return [d["a"] + d["b"] + d["c"] + d["e"] * s["s"]]


def build(cls, nominal):
    return cls(Design(nominal=nominal, units={"length": "mm", "angle": "rad"},
                      options={}, extras={}, source="<test>"))


def calibrate_quiet(mech, data, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", mechcal.RankDeficiencyWarning)
        return mechcal.calibrate(mech, data, **kw)


def canonical(text):
    """'-a + b' -> 'a - b': the text of a direction up to its (arbitrary) sign."""
    text = text.strip()
    if not text.startswith("-"):
        return text
    flipped = text[1:].replace(" + ", " \0 ").replace(" - ", " + ").replace(" \0 ", " - ")
    return flipped


# --------------------------------------------------------------------------- fixtures
NOISE = 0.01


@pytest.fixture(scope="module")
def sum_arm():
    return build(SumArm, dict(a=100.0, b=50.0, c=0.0, e=0.0))


@pytest.fixture(scope="module")
def sum_arm_data(sum_arm):
    true = np.array([100.7, 50.1, 1.2, -0.8])
    S = np.linspace(-1.0, 1.5, 30)[:, None]
    rng = np.random.default_rng(0)
    V = sum_arm.forward(true, S) + rng.normal(0.0, NOISE, (30, 2))
    return true, from_arrays(sum_arm, S, V)


# --------------------------------------------------------------------------- tests
def test_canonical_helper():
    assert canonical("-a + b") == "a - b"
    assert canonical("a - 0.5 b") == "a - 0.5 b"
    assert canonical("-a + 0.5 b - c") == "a - 0.5 b + c"


def test_redundant_pair_is_reported(sum_arm, sum_arm_data):
    true, data = sum_arm_data
    with pytest.warns(mechcal.RankDeficiencyWarning, match=r"rank 3 of 4") as rec:
        r = mechcal.calibrate(sum_arm, data)
    assert any(canonical(nd.text) in str(w.message) or nd.text in str(w.message)
               for w in rec for nd in r.null_space)
    assert r.success, r.message
    assert r.rank == 3
    assert len(r.null_space) == 1
    nd = r.null_space[0]
    assert canonical(nd.text) == "a - b"
    # coefficients: +-(1, -1, 0, 0), largest 1
    c = nd.coefficients * np.sign(nd.coefficients[0])
    np.testing.assert_allclose(c, [1.0, -1.0, 0.0, 0.0], atol=1e-10)
    # Moving along it leaves the residuals unchanged (here: exactly, the model is linear in a, b).
    _, Jd = sum_arm.f_and_df_dd(r.d, data.S, data.V)
    assert np.abs(Jd @ nd.coefficients).max() <= 1e-12 * np.abs(Jd).max()


def test_identifiable_part_is_finite_and_right(sum_arm, sum_arm_data):
    true, data = sum_arm_data
    r = calibrate_quiet(sum_arm, data)
    assert np.isfinite(r.d).all() and np.isfinite(r.residual).all()
    # a, b: NaN with a note naming the combination; c, e: finite and positive.
    for j in (0, 1):
        assert np.isnan(r.std_error[j])
        note = r.std_error_note[j]
        assert "not identifiable" in note and r.null_space[0].text in note
    for j in (2, 3):
        assert np.isfinite(r.std_error[j]) and r.std_error[j] > 0
        assert r.std_error_note[j] == ""
    assert np.isfinite(r.correlation[2:, 2:]).all()
    # The observable combination a + b and the centre (c, e) are estimated well; the
    # variance of the estimable a + b follows from the pseudo-inverse covariance.
    sum_se = np.sqrt(r.covariance[0, 0] + 2 * r.covariance[0, 1] + r.covariance[1, 1])
    assert sum_se < 0.01
    assert abs((r.d[0] + r.d[1]) - (true[0] + true[1])) < 4 * sum_se
    assert np.all(np.abs(r.d[2:] - true[2:]) < 4 * r.std_error[2:])
    assert np.sqrt(np.mean(r.residual**2)) == pytest.approx(NOISE, rel=0.25)


def test_minimum_norm_change_moves_pair_equally(sum_arm, sum_arm_data):
    _, data = sum_arm_data
    for scaling in ("columns", "none"):
        r = calibrate_quiet(sum_arm, data, scaling=scaling)
        change = r.d - r.d_nominal
        assert abs(change[0]) > 0.1                      # there was something to move
        assert change[0] == pytest.approx(change[1], rel=1e-10, abs=1e-12)
        # so a - b kept its start value exactly
        assert r.d[0] - r.d[1] == pytest.approx(r.d_nominal[0] - r.d_nominal[1], abs=1e-10)


def test_fixing_one_removes_deficiency(sum_arm, sum_arm_data):
    true, data = sum_arm_data
    r_def = calibrate_quiet(sum_arm, data)
    with warnings.catch_warnings():
        warnings.simplefilter("error", mechcal.RankDeficiencyWarning)
        r = mechcal.calibrate(sum_arm, data, fixed=["b"])
    assert r.success
    assert r.rank == 3 and r.null_space == ()
    assert r.d[1] == r.d_nominal[1]
    assert r.std_error[1] == 0 and r.std_error_note[1] == "fixed"
    assert np.isfinite(r.std_error).all() and (r.std_error[[0, 2, 3]] > 0).all()
    assert all(note == "" for j, note in enumerate(r.std_error_note) if j != 1)
    # Same fit as the deficient problem: a absorbs the whole sum, c and e and their
    # standard errors (estimable quantities) are identical.
    assert r.d[0] == pytest.approx(r_def.d[0] + r_def.d[1] - r.d[1], abs=1e-9)
    np.testing.assert_allclose(r.d[2:], r_def.d[2:], rtol=0, atol=1e-10)
    np.testing.assert_allclose(r.std_error[2:], r_def.std_error[2:], rtol=1e-8)
    np.testing.assert_allclose(r.residual, r_def.residual, rtol=0, atol=1e-10)
    sum_se = np.sqrt(r_def.covariance[0, 0] + 2 * r_def.covariance[0, 1] + r_def.covariance[1, 1])
    assert r.std_error[0] == pytest.approx(sum_se, rel=1e-8)
    assert r.dof == r_def.dof == 60 - 3
    # free=[...] says the same as fixed=[...]
    r_free = mechcal.calibrate(sum_arm, data, free=["a", "c", "e"])
    np.testing.assert_array_equal(r_free.d, r.d)


def test_linear_minimum_norm_equals_pseudo_inverse():
    mech = build(LinearSum, dict(a=1.0, b=2.0, c=0.0))
    s = np.linspace(-3.0, 3.0, 25)
    rng = np.random.default_rng(5)
    v = 10.0 + 0.5 * s + rng.normal(0.0, 0.01, s.size)
    data = from_arrays(mech, s[:, None], v[:, None])
    with pytest.warns(mechcal.RankDeficiencyWarning):
        r = mechcal.calibrate(mech, data)
    assert r.rank == 2 and canonical(r.null_space[0].text) == "a - b"
    X = np.column_stack([np.ones_like(s), np.ones_like(s), s])
    d0 = r.d_nominal
    expected = d0 + np.linalg.pinv(X) @ (v - X @ d0)
    np.testing.assert_allclose(r.d, expected, rtol=1e-10, atol=1e-12)
    assert np.isnan(r.std_error[:2]).all() and np.isfinite(r.std_error[2])
    # std error of c: the estimable part of s^2 (X^T X)^+
    res = v - X @ expected
    s2 = res @ res / (s.size - 2)
    assert r.std_error[2] == pytest.approx(np.sqrt(s2 * np.linalg.pinv(X.T @ X)[2, 2]), rel=1e-9)


def test_weighted_null_direction_and_metric():
    """v = (a + 2b) s + c: the null direction is a - 0.5 b.

    The minimum-norm change is taken in the solver's coordinates: with
    scaling='columns' (unit-norm columns) the scaled changes are equal,
    i.e. da = 2 db; with scaling='none' it is the plain pseudo-inverse, db = 2 da.
    """
    mech = build(WeightedSum, dict(a=1.0, b=1.0, c=0.0))
    s = np.linspace(0.5, 3.0, 20)
    v = 7.0 * s + 0.25
    data = from_arrays(mech, s[:, None], v[:, None])
    X = np.column_stack([s, 2 * s, np.ones_like(s)])
    for scaling in ("columns", "none"):
        with pytest.warns(mechcal.RankDeficiencyWarning, match="0.5 b"):
            r = mechcal.calibrate(mech, data, scaling=scaling)
        assert r.rank == 2
        nd = r.null_space[0]
        assert canonical(nd.text) == "a - 0.5 b"
        np.testing.assert_allclose(nd.coefficients * np.sign(nd.coefficients[0]),
                                   [1.0, -0.5, 0.0], atol=1e-10)
        change = r.d - r.d_nominal
        assert change[0] + 2 * change[1] == pytest.approx(7.0 - 3.0, rel=1e-10)
        assert r.d[2] == pytest.approx(0.25, rel=1e-10)
        if scaling == "columns":
            D = 1.0 / np.linalg.norm(X, axis=0)
            expected = D * (np.linalg.pinv(X * D) @ (v - X @ r.d_nominal))
            assert change[0] == pytest.approx(2 * change[1], rel=1e-10)
        else:
            expected = np.linalg.pinv(X) @ (v - X @ r.d_nominal)
            assert change[1] == pytest.approx(2 * change[0], rel=1e-10)
        np.testing.assert_allclose(change, expected, rtol=1e-10, atol=1e-12)


def test_two_null_directions():
    mech = build(DoubleSum, dict(a=1.0, b=2.0, c=3.0, e=0.0))
    s = np.linspace(-1.0, 1.0, 15)
    v = 9.0 + 2.0 * s
    data = from_arrays(mech, s[:, None], v[:, None])
    with pytest.warns(mechcal.RankDeficiencyWarning, match="rank 2 of 4"):
        r = mechcal.calibrate(mech, data)
    assert r.rank == 2 and len(r.null_space) == 2
    N = np.array([nd.coefficients for nd in r.null_space]).T        # (4, 2)
    assert np.abs(N[3]).max() < 1e-12                                 # e is identifiable
    np.testing.assert_allclose(N[:3].sum(axis=0), 0.0, atol=1e-12)   # a + b + c unchanged
    assert np.linalg.matrix_rank(N, tol=1e-8) == 2
    assert np.isnan(r.std_error[:3]).all() and np.isfinite(r.std_error[3])
    change = r.d - r.d_nominal
    np.testing.assert_allclose(change[:3], (9.0 - 6.0) / 3, rtol=1e-10)   # equal shares
    assert r.d[3] == pytest.approx(2.0, rel=1e-10)


def test_null_direction_text_is_canonical(sum_arm, sum_arm_data):
    """The text of a null direction should not depend on rounding.

    For an exactly symmetric redundancy (only a + b observable) the two
    coefficients are equal in size, and which one becomes the +1 pivot is
    decided by the last bits of the SVD.  A deterministic convention (first
    non-zero coefficient positive) makes the report read 'a - b'.
    """
    _, data = sum_arm_data
    r = calibrate_quiet(sum_arm, data)
    assert r.null_space[0].text == "a - b"
    first = r.null_space[0].coefficients[np.flatnonzero(np.abs(r.null_space[0].coefficients) > 1e-8)[0]]
    assert first > 0
