"""Identifiable subsets: rank, which parameters are fixed and why, and calibration of the rest."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from mechcal.core.data import from_arrays
from mechcal.core.design import Design
from mechcal.core.identifiability import identifiable_subset, scaled_rank
from mechcal.core.mechanism import Mechanism

# The frames win ties (the base frame and the tool point say where the arm stands and what it holds).
UR10_FIXED = {"d3", "d4", "a1", "d1", "theta1", "alpha1", "d6", "theta6"}


@pytest.fixture(scope="module")
def ur10():
    from mechcal.mechanisms.serial_mdh import SerialMDH

    return SerialMDH.from_design(None)


@pytest.fixture(scope="module")
def ur10_truth(ur10):
    from mechcal.simulation import manufacturing_errors

    rng = np.random.default_rng(0)
    return ur10.nominal + manufacturing_errors(ur10, rng)     # +-1 mm, +-0.1 deg


@pytest.fixture(scope="module")
def ur10_poses(ur10, ur10_truth):
    rng = np.random.default_rng(1)
    S = rng.uniform(-np.pi, np.pi, (60, 6))
    V0 = ur10.forward(ur10_truth, S)
    return S, V0, V0 + rng.normal(0, 0.02, V0.shape)


@pytest.fixture(scope="module")
def ur10_report(ur10, ur10_poses):
    S, _, V = ur10_poses
    return identifiable_subset(ur10, from_arrays(ur10, S, V))


# ----------------------------------------------------------------------------- the UR10
def test_ur10_rank_and_gap(ur10, ur10_report):
    rep = ur10_report
    assert rep.rank == 25 and rep.n_free == 33
    assert rep.kept.sum() == 25 and len(rep.fixed) == 8
    sv = rep.singular_values / rep.singular_values[0]
    assert sv[24] > 1e-2, "the weakest identifiable direction"
    assert sv[25] < 1e-13, "exact redundancies are at rounding level"
    assert rep.gap > 1e10
    assert np.isfinite(rep.kept_condition) and rep.kept_condition < 1e3
    assert rep.method == "pivoted QR" and not rep.notes


def test_ur10_fixed_parameters_are_the_physical_redundancies(ur10_report):
    rep = ur10_report
    assert set(rep.fixed) == UR10_FIXED
    acts = {f.name: f.acts_as for f in rep.details}
    # parallel axes 2, 3, 4: shifts along them act alike
    assert acts["d3"] == "d3 ≡ d2" and acts["d4"] == "d4 ≡ d2"
    # the base frame coincides with joint 1's frame at the nominal: the base frame is kept
    assert acts["d1"] == "d1 ≡ base_z"
    assert acts["theta1"] == "theta1 ≡ base_rz"
    assert acts["a1"] == "a1 ≡ base_x"
    assert acts["alpha1"] == "alpha1 ≡ base_rx"
    # tool point vs link 6: along its axis, and turning it about the axis
    assert acts["d6"] == "d6 ≡ tool_z"
    assert acts["theta6"] == "theta6 ≡ 20 tool_x + 40 tool_y"   # tool (40, -20): z x t = (20, 40)
    assert rep.detail("d3").null_direction == "d2 - d3"
    assert rep.detail("theta6").null_direction == "0.025 theta6 - 0.5 tool_x - tool_y"
    assert rep.absorbed["d2"] == "d2 + d3 + d4"
    assert rep.absorbed["base_z"] == "d1 + base_z"
    assert rep.absorbed["base_rz"] == "theta1 + base_rz"
    assert rep.absorbed["tool_z"] == "d6 + tool_z"
    assert all(f.residual < 1e-12 for f in rep.details)
    text = rep.text()
    assert "rank 25 of 33" in text and "d2: d2 + d3 + d4" in text


def test_ur10_no_identifiable_parameter_is_dropped(ur10, ur10_poses, ur10_report):
    S, _, V = ur10_poses
    data = from_arrays(ur10, S, V)
    rep = ur10_report
    overall = scaled_rank(ur10, data)
    kept = scaled_rank(ur10, data, rep.kept_names)
    assert overall.rank == rep.rank == 25
    assert kept.size == kept.rank == overall.rank, "kept set: full rank and maximal"
    # fixing one more parameter than needed is detected: the rank drops
    for name in rep.kept_names:
        fewer = [n for n in rep.kept_names if n != name]
        info = scaled_rank(ur10, data, fewer)
        assert info.full and info.rank == overall.rank - 1, name
    # and none of the fixed ones adds information
    for name in rep.fixed:
        more = scaled_rank(ur10, data, rep.kept_names + [name])
        assert more.rank == overall.rank and not more.full, name


def test_ur10_priority_breaks_ties(ur10, ur10_poses):
    S, _, V = ur10_poses
    base = ["base_x", "base_y", "base_z", "base_rz", "base_ry", "base_rx"]
    rep = identifiable_subset(ur10, from_arrays(ur10, S, V), priority=base + ["tool_x", "tool_y", "tool_z"])
    assert rep.rank == 25
    assert {"alpha1", "a1", "theta1", "d1", "d6"} <= set(rep.fixed)
    assert not set(base) & set(rep.fixed)
    assert rep.detail("d1").acts_as == "d1 ≡ base_z"
    assert scaled_rank(ur10, from_arrays(ur10, S, V), rep.kept_names).full


def test_ur10_near_redundancies_away_from_the_nominal(ur10, ur10_poses, ur10_truth):
    """At a perturbed design the parallel-axis redundancies are only nearly exact."""
    S, _, V = ur10_poses
    from mechcal.errors import RankDeficiencyWarning

    info = scaled_rank(ur10, from_arrays(ur10, S, V), d=ur10_truth)
    rel = info.singular_values / info.singular_values[0]
    assert rel[24] > 1e-2 and rel[25] < 1e-5 and rel[27] < 1e-13
    with pytest.warns(RankDeficiencyWarning, match="nearly redundant"):
        rep = identifiable_subset(ur10, from_arrays(ur10, S, V), d=ur10_truth)
    assert rep.rank == info.rank and rep.kept_condition > 1e6 and rep.notes


def test_ur10_calibration_recovers_the_identifiable_parameters(ur10, ur10_poses, ur10_report, ur10_truth):
    import mechcal
    from mechcal.errors import RankDeficiencyWarning

    S, V0, V = ur10_poses
    rep = ur10_report
    # The reduced model's exact representation of the true arm: fit to noise-free data.
    exact = mechcal.calibrate(ur10, from_arrays(ur10, S, V0), free=rep.kept_names)
    assert np.sqrt(np.mean(exact.residual**2)) < 1e-4        # the reduced model is complete
    # To first order, a kept parameter estimates the combination in rep.absorbed.
    names = ur10.parameter_names
    first_order = np.where(rep.kept, ur10_truth, ur10.nominal)
    for f in rep.details:
        j = names.index(f.name)
        first_order += f.coefficients * (ur10_truth[j] - ur10.nominal[j])
    assert np.abs(exact.d - first_order)[rep.kept].max() < 5e-3
    with warnings.catch_warnings():
        warnings.simplefilter("error", RankDeficiencyWarning)
        res = mechcal.calibrate(ur10, from_arrays(ur10, S, V), free=rep.kept_names)
    assert res.success and res.rank == 25
    z = (res.d - exact.d)[rep.kept] / res.std_error[rep.kept]
    assert np.isfinite(z).all() and np.abs(z).max() < 4, dict(zip(rep.kept_names, np.round(z, 2)))
    with pytest.warns(RankDeficiencyWarning):
        mechcal.calibrate(ur10, from_arrays(ur10, S, V))      # all 33: rank deficient


def test_ur10_pose_measurements(ur10, ur10_poses, ur10_truth):
    from mechcal.mechanisms.serial_mdh import SerialMDH

    mech = SerialMDH.from_design({"nominal": dict(ur10.design.nominal), "measure": "pose"})
    S = ur10_poses[0]
    V = mech.forward(ur10_truth, S)
    sigma = {"x": 0.02, "y": 0.02, "z": 0.02, "rx": 1e-5, "ry": 1e-5, "rz": 1e-5}
    rep = identifiable_subset(mech, from_arrays(mech, S, V), sigma=sigma)
    # the orientation makes theta6 observable; the rest as for positions
    assert rep.rank == 26
    assert set(rep.fixed) == UR10_FIXED - {"theta6"}


# ----------------------------------------------------------------------------- generic behaviour
class Line(Mechanism):
    """``v = a + b s + c s + 0 e``: b and c act alike, e does nothing."""

    name = "line_test"
    parameters = {"a": "length", "b": "length", "c": "length", "e": "length"}
    inputs = {"s": "length"}
    outputs = {"v": "length"}
    constraints = {"v": "length"}

    def evaluate(self, d, S, V):
        # The one method of the contract; d may be a population (P, 4).
        a, b, c, _ = (np.asarray(d, float)[..., k, None] for k in range(4))
        s = S[:, 0]
        f = (V[:, 0] - (a + (b + c) * s))[..., None]
        Jd = np.zeros(f.shape + (4,))
        Jd[..., 0, 0] = -1.0
        Jd[..., 0, 1] = Jd[..., 0, 2] = -s
        Js = -(b + c + 0 * s)[..., None, None]
        return f, Jd, Js, np.ones(f.shape + (1,))


@pytest.fixture()
def line():
    mech = Line(Design(nominal={"a": 1.0, "b": 2.0, "c": 0.5, "e": 3.0}))
    S = np.linspace(-1, 1, 9)[:, None]
    return mech, from_arrays(mech, S, 1.0 + 2.5 * S)


def test_ties_go_to_the_parameter_order_or_priority(line):
    mech, data = line
    rep = identifiable_subset(mech, data)
    assert rep.rank == 2 and rep.kept_names == ["a", "b"]
    assert rep.fixed == ("c", "e")
    assert rep.detail("c").acts_as == "c ≡ b" and rep.detail("c").null_direction == "b - c"
    assert rep.detail("e").acts_as == "no effect on the measurements"
    assert rep.absorbed == {"b": "b + c"}
    rep = identifiable_subset(mech, data, priority=["c"])
    assert rep.kept_names == ["a", "c"] and rep.detail("b").acts_as == "b ≡ c"


def test_candidates_and_errors(line):
    from mechcal.errors import UserError

    mech, data = line
    rep = identifiable_subset(mech, data, free=["a", "c"])
    assert rep.rank == 2 and rep.fixed == () and rep.kept_names == ["a", "c"]
    assert "every candidate is identifiable" in rep.text()
    rep = identifiable_subset(mech, data, fixed=["b"])
    assert rep.kept_names == ["a", "c"] and rep.fixed == ("e",)
    rep = identifiable_subset(mech, data, free=np.array([True, True, True, False]))
    assert rep.kept_names == ["a", "b"] and rep.as_dict()["fixed"] == ["c"]
    with pytest.raises(UserError, match="unknown parameter"):
        identifiable_subset(mech, data, free=["a", "x"])
    with pytest.raises(UserError, match="priority"):
        identifiable_subset(mech, data, priority=["x"])


# ----------------------------------------------------------------------------- wiring
def _wired():
    """True once ``free: identifiable`` is wired into calibrate, the pipeline and the registry."""
    from mechcal.plugins import registry
    from mechcal.stages.calibration import Parameters

    try:
        Parameters(free="identifiable")
    except Exception:
        return False
    return "serial_mdh" in registry().mechanisms


needs_wiring = pytest.mark.skipif("not _wired()", reason="free: identifiable not wired yet")


@needs_wiring
def test_calibrate_free_identifiable(ur10, ur10_poses, ur10_report):
    import mechcal

    S, _, V = ur10_poses
    data = from_arrays(ur10, S, V)
    res = mechcal.calibrate(ur10, data, free="identifiable", initial="design")
    np.testing.assert_array_equal(res.free, ur10_report.kept)
    ident = getattr(res, "identifiability", None) or res.extra.get("identifiability")
    assert res.rank == 25 and ident.fixed == ur10_report.fixed
    # From the closed-form start the set is the one identifiable there, of the same size.
    auto = mechcal.calibrate(ur10, data, free="identifiable")
    there = identifiable_subset(ur10, data, d=auto.d_start)
    assert auto.start.initial == "auto" and auto.rank == 25
    np.testing.assert_array_equal(auto.free, there.kept)


@pytest.mark.slow
@needs_wiring
def test_pipeline_free_identifiable(tmp_path, ur10, ur10_poses):
    import yaml

    import mechcal
    from mechcal.report import format_report

    S, _, V = ur10_poses
    cols = list(ur10.input_names) + list(ur10.output_names)
    rows = "\n".join(",".join(repr(float(x)) for x in row) for row in np.hstack([S, V]))
    (tmp_path / "cal.csv").write_text("# units: length=mm, angle=rad\n" + ",".join(cols) + "\n"
                                      + rows + "\n")
    pipe = {"mechanism": {"name": "serial_mdh"}, "data": {"calibration": "cal.csv"},
            "parameters": {"free": "identifiable"}, "weights": {"sigma": {"x": 0.02, "y": 0.02, "z": 0.02}}}
    (tmp_path / "pipeline.yaml").write_text(yaml.safe_dump(pipe))
    res = mechcal.run_pipeline(tmp_path / "pipeline.yaml")
    assert int(res.free.sum()) == 25 and res.rank == 25
    text = format_report(res)
    assert "d2: d2 + d3 + d4" in text


def test_a_large_rcond_keeps_a_subset_the_solver_counts_as_full_rank():
    """The identifiable size is decided by the solver's own rank rule on the singular values.

    A Kahan matrix hides its rank from the pivoted QR: its diagonal says 10 of 10 at
    rcond 0.1 while the singular values say 9 (the former code found no subset of 10 with
    full rank and raised ``RuntimeError: no full-rank subset of the identifiable size found``).
    """
    from mechcal.core.identifiability import _pivoted_qr, _scale, analyse_linearization
    from mechcal.core.linearization import Linearization
    from mechcal.core.rank import decide_rank

    n, c = 10, 0.285
    K = np.diag(np.sqrt(1 - c * c) ** np.arange(n)) @ (np.eye(n) - c * np.triu(np.ones((n, n)), 1))
    R = K * (1 + 1e-6 * np.arange(n)[::-1])          # keeps the pivoting in the natural order
    Rs = _scale(R)[0]
    diag = _pivoted_qr(Rs, np.arange(n))[0]
    assert decide_rank(diag / diag[0], 0.1).rank == 10          # the diagonal overstates it
    assert decide_rank(np.linalg.svd(Rs, compute_uv=False), 0.1).rank == 9

    class Ten:
        parameter_names = tuple(f"p{i}" for i in range(n))
        frames = None

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rep = analyse_linearization(Ten, Linearization(R, np.zeros(n), 1.0, 1.0, 1.0), np.ones(n, bool),
                                    np.zeros(n), 0.1)
    assert rep.rank == rep.kept.sum() == 9
    kept_sv = np.linalg.svd(Rs[:, rep.kept], compute_uv=False)
    assert decide_rank(kept_sv, 0.1).rank == 9                  # what the solver then sees


def test_no_subset_of_the_full_rank_keeps_the_largest_found_and_says_so():
    """Relative thresholds can leave no subset of the full rank: the greedy choice keeps fewer."""
    from mechcal.core.identifiability import _other_subset, _scale
    from mechcal.core.rank import decide_rank

    rng = np.random.default_rng(0)
    for _ in range(200):
        R = np.triu(rng.normal(size=(6, 6))) * np.logspace(0, -1.5, 6)
        Rs = _scale(R)[0]
        rank = decide_rank(np.linalg.svd(Rs, compute_uv=False), 0.05).rank
        keep, sv, order, method = _other_subset(Rs, np.arange(6), np.arange(6), rank, 0.05)
        assert decide_rank(np.linalg.svd(Rs[:, keep], compute_uv=False), 0.05).rank == len(keep) <= rank
        assert sorted(order.tolist()) == list(range(6))
