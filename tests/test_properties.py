"""Property tests (hypothesis, derandomised, few examples): invariances a calibration must have.

* The same measurements given in mm or in m (and, for an arm's joint angles,
  in rad or in degrees) give the same parameters and standard errors to
  rounding, and residuals that differ by the unit's factor.
* The order of the poses does not matter.
* Fixing a parameter at its estimate changes no other estimate.
* A random mechanism written in YAML has Jacobians that match finite
  differences (the CSV reader's property, only UserErrors on random bytes,
  is in test_io_read.py).
* The shared numerics' shortcuts (``core/common``: ``median``, ``rows_all``, ``rows_within``) give
  numpy's values exactly.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import mechcal
from mechcal.core.common import median, rows_all, rows_within
from mechcal.core.data import from_arrays
from mechcal.errors import FitWarning
from mechcal.testing import column_errors, numeric_jacobians

PROPERTY = settings(max_examples=4, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.function_scoped_fixture,
                                           HealthCheck.too_slow])

#: Agreement "to rounding" of two solves of the same least-squares problem
#: whose data differ by one rounding of a unit factor: the estimates move by a
#: few ulp of the data times the sensitivity, far below any standard error.
ROUNDING = 1e-7


def fit(mech, data, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FitWarning)
        return mechcal.calibrate(mech, data, **kw)


def assert_same_fit(a, b, scale=1.0, order=None):
    """Same estimates (relative to their standard errors), same errors, residuals times ``scale``.

    ``order``: ``b``'s poses are ``a``'s in this order.
    """
    se = np.where(a.free, a.std_error, 1.0)
    assert np.all(np.abs(a.d - b.d) <= ROUNDING * np.maximum(se, 1e-12)), np.abs(a.d - b.d) / se
    np.testing.assert_allclose(b.std_error, a.std_error, rtol=1e-6)
    ra = a.residual if order is None else a.residual[order]
    np.testing.assert_allclose(b.residual, ra * scale, rtol=1e-5,
                               atol=1e-9 * scale * np.abs(a.residual).max())
    assert a.verdict.code == b.verdict.code and a.rank == b.rank


@pytest.fixture(scope="module")
def trijoint_data(trijoint, plate):
    """Simulated Trijoint machines, one per seed (2 µm noise)."""
    cache = {}

    def make(seed):
        if seed not in cache:
            cache[seed] = mechcal.simulate(trijoint, plate, noise=2e-3, machine_seed=seed,
                                           seed=seed + 100).data
        return cache[seed]
    return make


@PROPERTY
@given(seed=st.integers(0, 50))
def test_mm_and_m_give_the_same_calibration(trijoint, trijoint_data, seed):
    data = trijoint_data(seed)
    in_m = from_arrays(trijoint, data.S / 1000, data.V / 1000, units={"length": "m"})
    a = fit(trijoint, data, sigma={"xV": 2e-3, "yV": 2e-3})
    b = fit(trijoint, in_m, sigma={"xV": 2e-6, "yV": 2e-6})
    assert in_m.length_unit == "m" and b.length_unit == "m"
    assert_same_fit(a, b, scale=1e-3)


@PROPERTY
@given(seed=st.integers(0, 50))
def test_mm_and_m_read_from_files(tmp_path_factory, trijoint, trijoint_data, seed):
    """Through the reader: a CSV in metres is the same data as one in millimetres."""
    data = trijoint_data(seed)
    folder = tmp_path_factory.mktemp("units")

    def rows(factor):
        return [",".join([str(p)] + [repr(float(x) * factor) for x in (*s, *v)])
                for p, s, v in zip(data.pose, data.S, data.V)]
    (folder / "mm.csv").write_text("# units: length=mm, angle=rad\npose,s12,s15,xV,yV\n"
                                   + "\n".join(rows(1.0)) + "\n")
    (folder / "m.csv").write_text("# units: length=m, angle=rad\npose,s12,s15,xV,yV\n"
                                  + "\n".join(rows(1e-3)) + "\n")
    a = fit(trijoint, mechcal.read_measurements(folder / "mm.csv", trijoint))
    b = fit(trijoint, mechcal.read_measurements(folder / "m.csv", trijoint))
    assert_same_fit(a, b, scale=1e-3)


@pytest.fixture(scope="module")
def arm():
    from mechcal.mechanisms.serial_mdh import SerialMDH

    base = SerialMDH.default_design()
    return SerialMDH.from_design({"nominal": dict(base.nominal), "joints": "RRRRRR",
                                  "measure": "position"})


@PROPERTY
@given(seed=st.integers(0, 50))
def test_rad_and_deg_joint_angles_give_the_same_calibration(arm, seed):
    rng = np.random.default_rng(seed)
    kinds = np.array(arm.parameter_kinds)
    d_true = arm.nominal + np.where(kinds == "length", 0.3, 5e-4) * rng.standard_normal(kinds.size)
    q = rng.uniform(-np.pi, np.pi, (60, 6))
    V = arm.forward(d_true, q) + 0.01 * rng.standard_normal((60, 3))
    a = fit(arm, from_arrays(arm, q, V), free="identifiable")
    b = fit(arm, from_arrays(arm, np.degrees(q), V / 1000, units={"length": "m", "angle": "deg"}),
            free="identifiable")
    assert b.angle_unit == "deg"
    assert_same_fit(a, b, scale=1e-3)


@PROPERTY
@given(seed=st.integers(0, 50), order_seed=st.integers(0, 2**31))
def test_pose_order_does_not_matter(trijoint, trijoint_data, seed, order_seed):
    data = trijoint_data(seed)
    order = np.random.default_rng(order_seed).permutation(data.n)
    shuffled = from_arrays(trijoint, data.S[order], data.V[order], pose=data.pose[order])
    a, b = fit(trijoint, data), fit(trijoint, shuffled)
    assert_same_fit(a, b, order=order)
    np.testing.assert_array_equal(b.pose, a.pose[order])


@PROPERTY
@given(seed=st.integers(0, 50), which=st.integers(0, 9))
def test_fixing_a_parameter_at_its_estimate_changes_nothing_else(trijoint, trijoint_data,
                                                                  seed, which):
    data = trijoint_data(seed)
    a = fit(trijoint, data)
    name = trijoint.parameter_names[which]
    b = fit(trijoint, data, fixed=[name], d0=a.d)
    others = np.arange(a.d.size) != which
    se = a.std_error[others]
    assert b.d[which] == a.d[which] and b.std_error[which] == 0
    assert np.all(np.abs(b.d[others] - a.d[others]) <= 1e-6 * se), (b.d - a.d)[others] / se
    # Fixing removes the parameter's uncertainty from the others': each error can only shrink.
    assert np.all(b.std_error[others] <= se * (1 + 1e-9))


# ----------------------------------------------------------------------------- random YAML mechanisms
_PARAMS = ("a", "b", "c")
_VARS = ("s", "x", "y")


def _leaf():
    return st.sampled_from(_PARAMS + _VARS + ("0.5", "2", "1.25"))


def _expr():
    """Smooth expressions of the parameters and variables over the whitelisted functions."""
    unary = st.sampled_from(("sin({})", "cos({})", "atan({})", "exp({}/10)", "sqrt(1 + ({})**2)",
                             "tanh({})", "log(2 + cos({}))", "({})**2"))
    binary = st.sampled_from(("{} + {}", "{} - {}", "{}*{}", "{}/(2 + sin({}))", "atan2({}, 3 + {}**2)"))
    return st.recursive(_leaf(), lambda inner: st.one_of(
        st.tuples(unary, inner).map(lambda t: t[0].format(t[1])),
        st.tuples(binary, inner, inner).map(lambda t: "(" + t[0].format(t[1], t[2]) + ")")),
        max_leaves=6)


def _mechanism_text(e1: str, e2: str) -> str:
    return f"""\
name: random_mech
description: a random smooth implicit mechanism
units: {{length: mm, angle: rad}}
parameters:
  a: {{value: 0.7, kind: length}}
  b: {{value: -0.4, kind: length}}
  c: {{value: 0.3, kind: angle}}
inputs: {{s: length}}
outputs: {{x: length, y: length}}
constraints:
  x: x - a*s - ({e1})
  y: y - b + ({e2})
"""


@settings(max_examples=8, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(e1=_expr(), e2=_expr())
def test_random_yaml_mechanism_jacobians_match_finite_differences(tmp_path_factory, e1, e2):
    from mechcal.mechanisms.yaml_mechanism import load_symbolic_mechanism

    path = tmp_path_factory.mktemp("random") / "mech.yaml"
    path.write_text(_mechanism_text(e1, e2))
    mech = load_symbolic_mechanism(path)
    rng = np.random.default_rng(0)
    S = rng.uniform(-1.0, 1.0, (6, 1))
    V = rng.uniform(-1.0, 1.0, (6, 2))
    d = mech.nominal + rng.uniform(-0.1, 0.1, 3)
    _, Jd, Js, Jv = mech.derivatives(d, S, V)
    Nd, Nv, Ns = numeric_jacobians(mech, d, S, V, steps={"length": 1e-3, "angle": 1e-3})
    for analytic, numeric in ((Jd, Nd), (Jv, Nv), (Js, Ns)):
        assert np.isfinite(analytic).all()
        # Richardson's error at h = 1e-3 on functions of unit scale is ~1e-10.
        assert column_errors(analytic, numeric, 1e-12).max() < 1e-6, (e1, e2)


# ---------------------------------------------------------------------- shared numerics
_SMALL = settings(max_examples=200, deadline=None, derandomize=True)


@_SMALL
@given(hnp.arrays(bool, hnp.array_shapes(min_dims=1, max_dims=4, min_side=0, max_side=10)))
def test_rows_all_is_numpy_all_over_the_last_axis(a):
    got = rows_all(a)
    assert got.shape == a.shape[:-1] and np.array_equal(got, a.all(axis=-1))


@_SMALL
@given(hnp.arrays(np.float64, hnp.array_shapes(min_dims=1, max_dims=2, min_side=1, max_side=40),
                  elements=st.floats(allow_nan=True, allow_infinity=True, width=64)))
def test_median_is_numpy_median(a):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)       # inf - inf, and a sum past the largest float
        ref = float(np.median(a))
        got = median(a)
    assert (np.isnan(got) and np.isnan(ref)) or got == ref


@_SMALL
@given(hnp.arrays(np.float64, hnp.array_shapes(min_dims=1, max_dims=3, min_side=0, max_side=9),
                  elements=st.floats(-3, 3) | st.sampled_from([np.nan, np.inf, -np.inf])),
       st.floats(-2, 0), st.floats(0, 2))
def test_rows_within_is_the_broadcast_comparison(values, low, high):
    k = values.shape[-1]
    lows, highs = low - np.arange(k, dtype=float), high + np.arange(k, dtype=float)
    highs[-1:] = np.inf                                    # an unbounded column (the domains have some)
    ref = ((values >= lows) & (values <= highs)).all(axis=-1)
    assert np.array_equal(rows_within(values, lows, highs), ref)
