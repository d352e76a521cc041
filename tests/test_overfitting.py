"""Calibrations that do not overfit: priors, the free set chosen by cross-validation, frames-only fits."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import mechcal
from mechcal.core.data import from_arrays
from mechcal.core.design import Design
from mechcal.core.mechanism import Mechanism
from mechcal.core.priors import prior_sigmas
from mechcal.errors import UserError


class Line(Mechanism):
    """``v = a + b s + c s²``: linear in the parameters, so the MAP estimate has a closed form."""

    name = "test_prior_line"
    parameters = {"a": "length", "b": "length", "c": "length"}
    inputs = {"s": "length"}
    outputs = {"v": "length"}
    explicit = True

    def evaluate(self, d, S, V):
        a, b, c = (np.asarray(d, float)[..., k, None] for k in range(3))
        s = S[:, 0]
        f = (V[:, 0] - (a + b * s + c * s * s))[..., None]
        zero = 0 * f[..., 0]
        Jd = np.stack(np.broadcast_arrays(zero - 1.0, zero - s, zero - s * s), axis=-1)[..., None, :]
        return f, Jd, -(b + 2 * c * s)[..., None, None], np.ones(f.shape + (1,))


@pytest.fixture(scope="module")
def line():
    m = Line(Design(nominal={"a": 1.0, "b": 2.0, "c": 0.0}))
    rng = np.random.default_rng(0)
    S = np.linspace(0.0, 1.0, 12)[:, None]
    V = 1.3 + 1.7 * S + 0.4 * S**2 + rng.normal(0, 0.05, S.shape)
    return m, from_arrays(m, S, V)


def _quiet(fn, *args, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fn(*args, **kw)


def test_prior_is_the_maximum_a_posteriori_estimate(line):
    m, data = line
    sigma, prior = 0.05, {"a": 0.1, "c": 0.2}
    r = _quiet(mechcal.calibrate, m, data, sigma={"v": sigma}, prior=prior)
    # Closed form: argmin |(v - X d) / s|² + Σ ((d_j - d0_j) / p_j)².
    s = data.S[:, 0]
    X = np.column_stack([np.ones_like(s), s, s * s]) / sigma
    P = np.diag([1 / 0.1, 0.0, 1 / 0.2])
    A = np.vstack([X, P[[0, 2]]])
    y = np.concatenate([data.V[:, 0] / sigma, (P @ m.nominal)[[0, 2]]])
    expected = np.linalg.lstsq(A, y, rcond=None)[0]
    np.testing.assert_allclose(r.d, expected, rtol=1e-10, atol=1e-12)
    # Two pseudo-equations: in the degrees of freedom, and in the covariance s² (AᵀA)⁻¹.
    assert r.n_equations == data.n + 2 and r.dof == data.n + 2 - 3
    resid = A @ r.d - y
    s2 = resid @ resid / (data.n + 2 - 3)
    np.testing.assert_allclose(r.covariance, s2 * np.linalg.inv(A.T @ A), rtol=1e-8)


def test_priors_make_an_underdetermined_problem_full_rank(line):
    m, data = line
    few = data.subset(np.arange(2))                      # two poses, three parameters
    with pytest.raises(UserError, match="need more than 3 equations"):
        mechcal.calibrate(m, few)
    r = _quiet(mechcal.calibrate, m, few, sigma={"v": 0.05}, prior={"*": 0.5})
    assert r.rank == 3 and np.isfinite(r.std_error).all() and (r.std_error <= 0.5 * np.sqrt(10)).all()


@pytest.mark.parametrize("spec, needle", [
    ({"nope": 1.0}, "prior.sigma.nope"), ({"x*": 1.0}, "matches no parameter"),
    ({"a": -1.0}, "positive"), ({"a": "1deg"}, "not a length unit"), ({"a": "abc"}, "a length unit"),
])
def test_bad_priors_are_named(line, spec, needle):
    m, _ = line
    with pytest.raises(UserError, match=needle):
        prior_sigmas(m, spec)


def test_prior_units_and_globs(line):
    m, _ = line
    s = prior_sigmas(m, {"*": "2um", "b": 0.3})
    np.testing.assert_allclose(s, [0.002, 0.3, 0.002])       # the exact name wins over the glob


def test_select_needs_identifiable_and_excludes_priors(line):
    m, data = line
    with pytest.raises(UserError, match="needs free: identifiable"):
        mechcal.calibrate(m, data, select="cross_validation")
    with pytest.raises(UserError, match="give one of them"):
        mechcal.calibrate(m, data, free="identifiable", select="cross_validation", prior={"a": 1.0})


def _nine_joint_arm(joint_errors: float, poses: int):
    """A 9-joint arm, its true base frame far from the design's, its joints off by ``joint_errors``
    (mm; a tenth of a mrad per mm), measured at ``poses`` poses (0.5 mm noise) and 200 held out."""
    design = {"joints": "RRRRRRRRR", "nominal": {}}
    rng = np.random.default_rng(11)
    for i in range(1, 10):
        design["nominal"].update({f"alpha{i}": float(rng.choice([np.pi / 2, -np.pi / 2])),
                                  f"a{i}": float(rng.uniform(0, 200)), f"theta{i}": 0.0,
                                  f"d{i}": float(rng.uniform(50, 250))})
    design["nominal"].update(base_x=0.0, base_y=0.0, base_z=0.0, base_rz=0.0, base_ry=0.0, base_rx=0.0,
                             tool_x=30.0, tool_y=-20.0, tool_z=120.0)
    m = mechcal.load_mechanism("serial_mdh", design=design)
    ix = {n: i for i, n in enumerate(m.parameter_names)}
    truth = m.nominal.copy()
    for n in m.parameter_names:
        if n.startswith("theta"):
            truth[ix[n]] += rng.normal(0, 4e-3 * joint_errors)
        elif n[:1] in "ad" and n[-1].isdigit() and not n.startswith("alpha"):
            truth[ix[n]] += rng.normal(0, joint_errors)
    truth[[ix["base_x"], ix["base_y"], ix["base_z"]]] += [250.0, -120.0, 80.0]
    truth[[ix["base_rz"], ix["base_ry"], ix["base_rx"]]] += [0.3, -0.1, 0.2]
    S = rng.uniform(-2.5, 2.5, (poses, 9))
    Sv = rng.uniform(-2.5, 2.5, (200, 9))
    cal = from_arrays(m, S, m.forward(truth, S) + rng.normal(0, 0.5, (poses, 3)))
    val = from_arrays(m, Sv, m.forward(truth, Sv) + rng.normal(0, 0.5, (200, 3)))
    return m, cal, val


@pytest.fixture(scope="module")
def small_arm():
    """22 poses of an arm whose joints are off: about as many parameters as the data support."""
    return _nine_joint_arm(0.5, 22)


@pytest.fixture(scope="module")
def frames_only_arm():
    """20 poses of an arm whose joints are as designed: every joint parameter fits noise only."""
    return _nine_joint_arm(0.0, 20)


@pytest.mark.slow
def test_cross_validation_chooses_the_free_set(small_arm):
    m, cal, val = small_arm
    sigma = {"x": 0.5, "y": 0.5, "z": 0.5}
    r = _quiet(mechcal.calibrate, m, cal, free="identifiable", select="cross_validation", sigma=sigma,
               validation=val, folds=5, seed=0)
    sel = r.selection
    assert sel.selected == int(r.free.sum()) == sel.n_free[np.argmin(sel.error)]
    frames = set(m.frames.parameter_names)
    n_frames = sum(n in frames for n in sel.order)
    assert sel.n_free[0] == n_frames and set(sel.order[:n_frames]) <= frames
    assert set(r.identifiability.kept_names) == set(sel.order)
    ds = r.dataset
    assert ds.attrs["selected_n_free"] == sel.selected
    np.testing.assert_array_equal(ds["cv_n_free"].values, sel.n_free)
    assert ds["cv_error"].shape == ds["cv_error_se"].shape == sel.n_free.shape
    again = _quiet(mechcal.calibrate, m, cal, free="identifiable", select="cross_validation", sigma=sigma,
                   folds=5, seed=0)
    np.testing.assert_array_equal(again.selection.error, sel.error)          # seeded
    from mechcal.report import report_files

    files = _quiet(report_files, r, m, {"calibration": cal, "validation": val})
    assert "figures/cross_validation.png" in files
    assert b'data-figure="cross_validation"' in files["report.html"]


def test_the_frames_only_check_warns_where_all_parameters_predict_worse(frames_only_arm, small_arm):
    sigma = {"x": 0.5, "y": 0.5, "z": 0.5}
    m, cal, val = frames_only_arm
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        r = mechcal.calibrate(m, cal, free="identifiable", sigma=sigma, validation=val)
    fo = r.frames_only
    assert fo.worse and fo.n_frames == sum(n in set(m.frames.parameter_names)
                                           for n in r.identifiability.kept_names)
    assert "worse than a fit of the" in r.verdict.text() and r.verdict.code == "warning"
    assert any("worse than a fit of the" in str(w.message) for w in caught)
    # The calibrated figure is the validation's whitened RMS (sigma 0.5 mm).
    assert fo.calibrated == pytest.approx(np.sqrt(np.mean((r.validation.residual / 0.5) ** 2)), rel=1e-9)
    ds = r.dataset
    assert ds.attrs["frames_only_validation_whitened_rms"] == pytest.approx(fo.frames_only)
    # Where the joints are off, the full model predicts better: no warning.
    m, cal, val = small_arm
    r = _quiet(mechcal.calibrate, m, cal, free="identifiable", sigma=sigma, validation=val)
    assert not r.frames_only.worse and "worse than a fit of the" not in r.verdict.text()


def test_one_k_fold_for_compensation_and_selection(trijoint):
    """The selection's folds are the compensation stage's: one implementation of k-fold."""
    from mechcal.core.compensation.cross_validation import fold_labels, spanning_poses
    from mechcal.core.solver import SolverOptions
    from mechcal.simulation import pin_plate
    from mechcal.stages.compensation.methods import Setup

    sim = mechcal.simulate(trijoint, pin_plate(trijoint), noise=0.002, machine_seed=1, seed=2)
    r = _quiet(mechcal.calibrate, trijoint, sim.data, sigma={"xV": 0.002, "yV": 0.002})
    setup = Setup.of(trijoint, sim.data, r, {"xV": 0.002, "yV": 0.002}, SolverOptions(), 5, 3)
    labels = fold_labels(sim.data.n, 5, 3, spanning_poses(trijoint, sim.data))
    np.testing.assert_array_equal(setup.labels, labels)
    assert (labels == -1).sum() == spanning_poses(trijoint, sim.data).sum() > 0
