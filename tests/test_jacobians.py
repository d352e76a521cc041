"""Generated Trijoint 900H kinematics against finite differences and plain numpy.

* ``df/dd``, ``df/dv``, ``df/ds`` from the sympy-generated code agree with
  Richardson-extrapolated central differences of ``f`` to 1e-7 relative per
  column (max abs difference / max abs column value), at the nominal and at a
  perturbed design, on the 99 pin-plate poses.  With steps of 0.1 mm and
  1e-4 rad the extrapolated differences are good to about 1e-11 relative
  (truncation O(h^4), rounding ~1e-13 mm / h), so the tolerance has a margin
  of about 10^3 and a real error in a derivative cannot hide in it.
* ``forward``/``inverse`` round-trip to 1e-9 mm.
* The generated forward kinematics equal an independent numpy transcription
  of docs/mechanisms.md, "Trijoint 900H" (gamma and delta via arccos).
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import perturbed_design
from numdiff import column_errors, numeric_jacobians

REL_TOL = 1e-7


# --------------------------------------------------------------------------- helpers
def forward_numpy(d, S):
    """docs/mechanisms.md (Trijoint 900H), written out independently with arccos for gamma and delta."""
    x1P2, y1P2, x1P5, y1P5, beta2, beta5, l3, l4, x4V, y4V = d
    s12, s15 = S[:, 0], S[:, 1]
    O23x, O23y = x1P2 + s12 * np.cos(beta2), y1P2 + s12 * np.sin(beta2)
    O54x, O54y = x1P5 + s15 * np.cos(beta5), y1P5 + s15 * np.sin(beta5)
    Dx, Dy = O23x - O54x, O23y - O54y
    r = np.sqrt(Dx**2 + Dy**2)
    gamma = +np.arccos((l4**2 + r**2 - l3**2) / (2.0 * l4 * r))      # assembly mode +1
    delta = np.arccos((np.cos(beta5) * Dx + np.sin(beta5) * Dy) / r)
    theta = beta5 + delta - gamma
    xV = O54x + (l4 - x4V) * np.cos(theta) + y4V * np.sin(theta)
    yV = O54y + (l4 - x4V) * np.sin(theta) - y4V * np.cos(theta)
    return np.column_stack([xV, yV])


@pytest.fixture(scope="module", params=["nominal", "perturbed"])
def design(request, trijoint):
    if request.param == "nominal":
        return trijoint.nominal.copy()
    return perturbed_design(trijoint, seed=7)


@pytest.fixture(scope="module")
def dense_targets(trijoint):
    from mechcal.simulation import grid

    return grid(trijoint, (50, 50), (-544.5, 544.5), (-445.5, 445.5))


# --------------------------------------------------------------------------- Jacobians
def test_jacobians_match_finite_differences(trijoint, plate, design):
    S = trijoint.inverse(design, plate)
    V = plate.copy()
    f, Jd, Js, Jv = trijoint.derivatives(design, S, V)
    assert f.shape == (99, 2) and Jd.shape == (99, 2, 10)
    assert Jv.shape == (99, 2, 2) and Js.shape == (99, 2, 2)
    np.testing.assert_allclose(f, 0.0, atol=1e-9)          # the poses are consistent
    nJd, nJv, nJs = numeric_jacobians(trijoint, design, S, V)
    for label, names, a, b in (("df/dd", trijoint.parameter_names, Jd, nJd),
                               ("df/dv", trijoint.output_names, Jv, nJv),
                               ("df/ds", trijoint.input_names, Js, nJs)):
        err = column_errors(a, b)
        worst = int(np.argmax(err))
        assert err.max() <= REL_TOL, (f"{label}: column {names[worst]} differs from finite "
                                      f"differences by {err[worst]:.2e} relative")


def test_jacobians_match_away_from_consistent_poses(trijoint, plate, design):
    """Measured outputs off the model (noise) do not change the derivatives' accuracy."""
    rng = np.random.default_rng(3)
    S = trijoint.inverse(design, plate)
    V = plate + rng.normal(0.0, 0.05, plate.shape)
    _, Jd, Js, Jv = trijoint.derivatives(design, S, V)
    nJd, nJv, nJs = numeric_jacobians(trijoint, design, S, V)
    for a, b in ((Jd, nJd), (Jv, nJv), (Js, nJs)):
        assert column_errors(a, b).max() <= REL_TOL


def test_explicit_structure(trijoint, plate):
    """f = v_measured - v(d, s): df/dv is the identity and f_and_df_dd agrees with jacobians."""
    d = trijoint.nominal
    S = trijoint.inverse(d, plate)
    V = plate + 0.01
    f, Jd, Js, Jv = trijoint.derivatives(d, S, V)
    assert trijoint.explicit
    np.testing.assert_array_equal(Jv, np.broadcast_to(np.eye(2), Jv.shape))
    f2, Jd2 = trijoint.f_and_df_dd(d, S, V)
    np.testing.assert_allclose(f2, f, rtol=0, atol=1e-12)
    np.testing.assert_allclose(Jd2, Jd, rtol=0, atol=1e-12)
    np.testing.assert_allclose(f, V - trijoint.forward(d, S), rtol=0, atol=1e-12)


def test_check_detects_small_derivative_error(trijoint, plate):
    """The criterion is sharp: a 1e-6 relative error in one column must be caught."""
    d = trijoint.nominal
    S = trijoint.inverse(d, plate)
    _, Jd, _, _ = trijoint.derivatives(d, S, plate)
    nJd = numeric_jacobians(trijoint, d, S, plate)[0]
    assert column_errors(Jd, nJd).max() < REL_TOL / 100     # margin of the method itself
    wrong = Jd.copy()
    wrong[:, :, 6] *= 1 + 1e-6                              # l3
    assert column_errors(wrong, nJd)[6] > REL_TOL


# --------------------------------------------------------------------------- kinematics
def test_forward_matches_independent_numpy(trijoint, plate, design, dense_targets):
    for targets in (plate, dense_targets):
        S = trijoint.inverse(design, targets)
        np.testing.assert_allclose(trijoint.forward(design, S), forward_numpy(design, S),
                                   rtol=0, atol=1e-9)
    # Inputs not produced by the inverse: a random box inside the plate's carriage ranges.
    rng = np.random.default_rng(11)
    S = np.column_stack([rng.uniform(300, 1500, 500), rng.uniform(300, 1200, 500)])
    ok = ~np.isnan(forward_numpy(design, S)).any(axis=1)
    assert ok.sum() > 400
    np.testing.assert_allclose(trijoint.forward(design, S[ok]), forward_numpy(design, S[ok]),
                               rtol=0, atol=1e-9)


def test_forward_inverse_round_trip(trijoint, plate, design, dense_targets):
    for targets in (plate, dense_targets):
        S = trijoint.inverse(design, targets)
        assert np.isfinite(S).all()
        back = trijoint.forward(design, S)
        assert np.abs(back - targets).max() <= 1e-9
        again = trijoint.inverse(design, back)
        assert np.abs(again - S).max() <= 1e-9


def test_inverse_matches_design_ranges(trijoint, plate):
    """The carriage ranges quoted in the design file: s12 in [147, 1672], s15 in [149, 1358]."""
    S = trijoint.inverse(trijoint.nominal, plate)
    assert S[:, 0].min() == pytest.approx(147, abs=1) and S[:, 0].max() == pytest.approx(1672, abs=1)
    assert S[:, 1].min() == pytest.approx(149, abs=1) and S[:, 1].max() == pytest.approx(1358, abs=1)
