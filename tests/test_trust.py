"""Trust: the verdict after every fit, outliers, robust losses, rank decided from the spectrum.

* The verdict: the noise-only example explains its data; the unmodelled one
  (sigma_hat about 1.5 at its stated 2 um) stands with a warning; sigma stated
  far too small, too few poses, a fit no better than the design: fails.
* A few gross errors: the plain fit names them; a robust fit (tukey, cauchy)
  lands within 10 % of the held-out accuracy of a fit without them.
* Data that cannot be right (columns swapped, units, assembly mode) are
  refused with the likely cause named.
* The UR10-like arm with all 33 parameters free: rank 25, the 8 exact null
  directions named, success, at any rcond from 1e-10 to 1e-6.
"""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pytest
import sympy as sp
import xarray as xr
from _cli_util import EXAMPLE, copy_example, replace_text, snapshot

import mechcal
from mechcal.core.data import from_arrays
from mechcal.core.design import Design
from mechcal.core.rank import decide_rank
from mechcal.errors import DomainError, FitWarning, GrossError
from mechcal.mechanisms.symbolic import SymbolicMechanism
from mechcal.simulation import grid, pin_plate

SIGMA = {"xV": 0.002, "yV": 0.002}


def quiet(fn, *args, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fn(*args, **kwargs)


def positioning_rms(mech, d_cal, d_true):
    """The calibrated model commanded to a 30 x 30 grid; RMS of where the true machine goes (mm)."""
    targets = grid(mech, (30, 30), (-540, 540), (-440, 440))
    err = mech.forward(d_true, mech.inverse(d_cal, targets)) - targets
    return float(np.sqrt(np.mean(err**2)))


# --------------------------------------------------------------------------- the verdict
def test_noise_only_example_explains(trijoint):
    data = mechcal.read_measurements(EXAMPLE / "calibration.csv", trijoint)
    with warnings.catch_warnings():
        warnings.simplefilter("error", FitWarning)
        r = mechcal.calibrate(trijoint, data, sigma=SIGMA)
    v = r.verdict
    assert v.code == "explains" and 0.8 < v.scale < 1.2 and not v.outliers.any(), v.text()


def test_unmodelled_example_warns(trijoint):
    data = mechcal.read_measurements(EXAMPLE / "unmodelled_calibration.csv", trijoint)
    with pytest.warns(FitWarning, match="more than noise"):
        r = mechcal.calibrate(trijoint, data, sigma=SIGMA)
    assert r.verdict.code == "warning" and 1.3 < r.verdict.scale < 1.7, r.verdict.text()
    assert 1.3 < r.sigma_hat < 1.7


@pytest.mark.slow
def test_sigma_far_too_small_fails(trijoint):
    data = mechcal.read_measurements(EXAMPLE / "calibration.csv", trijoint)
    with pytest.warns(FitWarning, match="FAILS"):
        r = mechcal.calibrate(trijoint, data, sigma={"xV": 1e-5, "yV": 1e-5})
    assert r.verdict.code == "fails" and r.verdict.scale > 100
    assert "grossly inconsistent with the stated noise" in r.verdict.text()


@pytest.mark.slow
def test_too_few_poses_fail(trijoint):
    data = mechcal.read_measurements(EXAMPLE / "calibration.csv", trijoint).subset(np.arange(7))
    r = quiet(mechcal.calibrate, trijoint, data, sigma=SIGMA)
    assert r.verdict.code == "fails" and "too few poses" in r.verdict.text()


class Exponential(SymbolicMechanism):
    """v = exp(a s): Gauss-Newton from a far start overshoots."""

    name = "test_exponential"
    parameters = {"a": "length"}
    inputs = {"s": "length"}
    outputs = {"v": "length"}

    def forward_expressions(self, d, s):
        return [sp.exp(d["a"] * s["s"])]


def test_no_accepted_step_fails():
    mech = Exponential(Design(nominal={"a": 3.0}))
    s = np.linspace(0.0, 3.0, 30)
    data = from_arrays(mech, s[:, None], np.exp(0.5 * s)[:, None] + 1e-3 * np.sin(7 * s)[:, None])
    r = quiet(mechcal.calibrate, mech, data, sigma={"v": 1e-3}, max_iterations=1)
    assert r.n_iterations == 0 or not r.success
    assert r.verdict.code == "fails", r.verdict.text()


# --------------------------------------------------------------------------- outliers
@pytest.fixture(scope="module", params=[1, 2, 3])
def gross(request, trijoint):
    """99 pins at 5 um noise, three poses off by 0.2 mm (in both coordinates)."""
    seed = request.param
    sim = mechcal.simulate(trijoint, pin_plate(trijoint), noise=0.005, machine_seed=seed, seed=seed + 100)
    rng = np.random.default_rng(seed)
    bad = np.sort(rng.choice(99, 3, replace=False))
    V = sim.data.V.copy()
    V[bad] += 0.2 * rng.choice((-1.0, 1.0), (3, 2))
    return sim, replace(sim.data, V=V), bad


def test_plain_fit_names_the_gross_errors(trijoint, gross):
    sim, data, bad = gross
    with pytest.warns(FitWarning, match="3 outlying pose"):
        r = mechcal.calibrate(trijoint, data, sigma={"xV": 0.005, "yV": 0.005})
    assert sorted(data.pose[r.outlier]) == sorted(data.pose[bad])
    assert r.dataset["outlier"].values.sum() == 3


@pytest.mark.parametrize("loss", ["tukey", "cauchy"])
def test_robust_fit_as_good_as_without_the_outliers(trijoint, gross, loss):
    sim, data, bad = gross
    sigma = {"xV": 0.005, "yV": 0.005}
    clean = quiet(mechcal.calibrate, trijoint, sim.data.subset(np.setdiff1d(np.arange(99), bad)),
                  sigma=sigma)
    plain = quiet(mechcal.calibrate, trijoint, data, sigma=sigma)
    robust = quiet(mechcal.calibrate, trijoint, data, sigma=sigma, loss=loss)
    a_clean = positioning_rms(trijoint, clean.d, sim.d_true)
    a_robust = positioning_rms(trijoint, robust.d, sim.d_true)
    assert a_robust <= 1.10 * a_clean, (a_robust, a_clean)
    assert positioning_rms(trijoint, plain.d, sim.d_true) > 3 * a_clean     # what it saves us from
    assert (robust.weights[bad] < 0.05).all() and np.median(robust.weights) > 0.8
    ds = robust.dataset
    assert ds.attrs["loss"] == loss and "held fixed" in ds.attrs["covariance_note"]
    assert ds["weight"].values.shape == (99,)


def test_robust_fit_of_clean_data_is_least_squares(trijoint):
    data = mechcal.read_measurements(EXAMPLE / "calibration.csv", trijoint)
    ls = mechcal.calibrate(trijoint, data, sigma=SIGMA)
    for loss in ("huber", "soft_l1", "cauchy", "tukey"):
        r = quiet(mechcal.calibrate, trijoint, data, sigma=SIGMA, loss=loss)
        assert np.abs((r.d - ls.d) / ls.std_error).max() < 0.5, loss
        assert r.success and r.rank == 10


def test_loss_settings_are_checked(trijoint):
    data = mechcal.read_measurements(EXAMPLE / "calibration.csv", trijoint)
    with pytest.raises(mechcal.UserError, match=r"^loss: must be 'linear', 'huber'"):
        mechcal.calibrate(trijoint, data, loss="l1")
    with pytest.raises(mechcal.UserError, match=r"^loss_scale"):
        mechcal.calibrate(trijoint, data, loss="huber", loss_scale=0)
    r = quiet(mechcal.calibrate, trijoint, data, sigma=SIGMA, loss="huber", loss_scale=3.0)
    assert r.loss.c == 3.0


# --------------------------------------------------------------------------- causes named
def test_swapped_columns_are_refused_with_the_cause(trijoint):
    data = mechcal.read_measurements(EXAMPLE / "calibration.csv", trijoint)
    swapped = replace(data, V=data.V[:, ::-1].copy())
    with pytest.raises(GrossError, match=r"columns 'xV' and 'yV' swapped\?"):
        mechcal.calibrate(trijoint, swapped, sigma=SIGMA)


def test_units_off_by_1000_are_refused_with_the_cause(trijoint):
    data = mechcal.read_measurements(EXAMPLE / "calibration.csv", trijoint)
    for k in (1e3, 1e-3):
        wrong = replace(data, S=data.S * k, V=data.V * k)
        with pytest.raises((GrossError, DomainError), match="lengths in another unit than the declared"):
            mechcal.calibrate(trijoint, wrong, sigma=SIGMA)


@pytest.mark.slow
def test_wrong_assembly_mode_is_refused_with_the_cause(trijoint):
    other = mechcal.load_mechanism("trijoint_900h", assembly_mode=-1)
    data = mechcal.read_measurements(EXAMPLE / "calibration.csv", other)
    with pytest.raises(GrossError, match=r"assembly_mode: 1 instead of -1\?"):
        mechcal.calibrate(other, data, sigma=SIGMA)


def test_far_design_is_the_fits_to_correct():
    """Every pose far off, but no data mistake explains it: the fit runs (and explains)."""
    from test_rank_deficiency import LinearSum, build

    mech = build(LinearSum, dict(a=1.0, b=2.0, c=0.0))
    s = np.linspace(-3.0, 3.0, 25)
    v = 10.0 + 0.5 * s + np.random.default_rng(5).normal(0, 0.01, 25)
    data = from_arrays(mech, s[:, None], v[:, None])
    r = quiet(mechcal.calibrate, mech, data, fixed=["b"])
    assert r.verdict.code == "explains" and r.success


@pytest.mark.slow
def test_cli_fit_that_fails_exits_2_and_writes_nothing_unless_asked(cli, tmp_path):
    d = copy_example(tmp_path / "work")
    replace_text(d / "pipeline.yaml", "sigma: {xV: 0.002, yV: 0.002}", "sigma: {xV: 0.00001, yV: 0.00001}")
    before = snapshot(d)
    proc = cli("run", "pipeline.yaml", "--output", "out", cwd=d)
    assert proc.returncode == 2 and len(proc.stderr.splitlines()) == 1, proc.stderr
    assert "the fit FAILS" in proc.stderr and "nothing written" in proc.stderr
    assert snapshot(d) == before
    proc = cli("run", "pipeline.yaml", "--output", "out", "--keep-failed", cwd=d)
    assert proc.returncode == 2 and "marked failed" in proc.stderr
    with xr.open_dataset(d / "out" / "results.nc") as ds:
        assert ds.attrs["verdict"] == "fails" and "grossly inconsistent" in ds.attrs["verdict_reasons"]


@pytest.mark.parametrize("sigma, needle", [
    ("{xV: 0, yV: 0.002}", "weights.sigma.xV: 0 leaves the residuals of 'xV' without a weight"),
    ("{xV: -1, yV: 0.002}", "weights.sigma.xV: must be 0 (known exactly) or a finite number"),
    ("{xV: .nan, yV: 0.002}", "weights.sigma.xV: must be 0"),
    ("{xV: 1.0e-300, yV: 0.002}", "weights.sigma.xV: must be 0"),
])
def test_validate_refuses_the_sigma_run_refuses(cli, tmp_path, sigma, needle):
    """One rule of usable weights, checked by validate as by run, naming file, key and line."""
    d = copy_example(tmp_path / "work")
    replace_text(d / "pipeline.yaml", "sigma: {xV: 0.002, yV: 0.002}", f"sigma: {sigma}")
    before = snapshot(d)
    for command in (("validate", "pipeline.yaml"), ("run", "pipeline.yaml", "--output", "out")):
        proc = cli(*command, cwd=d)
        assert proc.returncode == 2 and len(proc.stderr.splitlines()) == 1, proc.stderr
        assert f"pipeline.yaml: {needle}" in proc.stderr and "(line " in proc.stderr, proc.stderr
    assert snapshot(d) == before


def test_weights_that_leave_the_covariance_singular_are_refused():
    from test_rank_deficiency import LinearSum, build

    from mechcal.core.parameters import check_sigma
    mech = build(LinearSum, dict(a=1.0, b=2.0, c=0.0))
    with pytest.raises(mechcal.UserError, match="sigma.v: 0 leaves the residuals"):
        check_sigma(mech, {"v": 0.0})
    assert check_sigma(mech, {"v": 0.0, "s": 0.1}) == {"v": 0.0, "s": 0.1}   # uncertain input: regular


# --------------------------------------------------------------------------- rank
def test_rank_rules():
    sv = np.array([1.0, 0.3, 0.046, 8e-7, 2e-9, 1e-16])
    assert decide_rank(sv, 1e-10).rank == 5                        # rcond alone: the near ones count
    assert decide_rank(sv, 1e-10, cap=3).rank == 3                 # the nominal design caps
    assert decide_rank(sv, 1e-10, cap=3).rule == "structure"
    gap = decide_rank(np.array([1.0, 0.5, 0.1, 1e-9, 5e-10]), 0.0)
    assert gap.rank == 3 and gap.rule == "gap"                      # a gap of 1e8 below 1e-6
    assert decide_rank(np.array([1.0, 1e-5, 1e-6]), 1e-10).rank == 3   # weak, but no gap
    assert decide_rank(np.array([1.0, 1e-14]), 0.0).rank == 1      # rounding


@pytest.fixture(scope="module")
def ur10_data():
    from mechcal.mechanisms.serial_mdh import SerialMDH
    from mechcal.simulation import manufacturing_errors

    mech = SerialMDH.from_design(None)
    truth = mech.nominal + manufacturing_errors(mech, np.random.default_rng(0))
    rng = np.random.default_rng(1)
    S = rng.uniform(-np.pi, np.pi, (60, 6))
    V0 = mech.forward(truth, S)
    Sv = rng.uniform(-np.pi, np.pi, (60, 6))
    val = from_arrays(mech, Sv, mech.forward(truth, Sv))
    return mech, from_arrays(mech, S, V0 + rng.normal(0, 0.02, V0.shape)), val


NULLS = {"d2 - d4", "d3 - d4", "a1 - base_x", "d1 - base_z", "theta1 - base_rz", "alpha1 - base_rx",
         "d6 - tool_z"}


@pytest.mark.parametrize("rcond", [1e-10, 1e-8, 1e-6])
def test_ur10_all_free_rank_25(ur10_data, rcond):
    mech, cal, val = ur10_data
    with pytest.warns(mechcal.RankDeficiencyWarning, match="rank 25 of 33"):
        # At the design the structural null directions are the named pairs (with the frames
        # estimated first they mix the base's coordinates as the estimated base turns).
        r = mechcal.calibrate(mech, cal, free="all", rcond=rcond, validation=val, initial="design")
    assert r.rank == 25 and r.success and len(r.null_space) == 8
    texts = {nd.text for nd in r.null_space}
    # The named directions span the structural null space: each expected combination is one of
    # them or a combination of them (d2 - d4 may come as d2 - d3 and d3 - d4, by rounding).
    N = np.array([nd.coefficients for nd in r.null_space]).T
    names = list(mech.parameter_names)
    for text in NULLS:
        a, b = text.split(" - ")
        v = np.zeros(len(names))
        v[names.index(a)], v[names.index(b)] = 1.0, -1.0
        coef = np.linalg.lstsq(N, v, rcond=None)[0]
        assert np.linalg.norm(N @ coef - v) < 1e-6, (text, texts)
    assert any("theta6" in t and "tool_x" in t and "tool_y" in t for t in texts)
    assert sum(t in texts for t in NULLS) >= len(NULLS) - 1         # named sparsely, as pairs
    assert np.nanmax(r.std_error) < 0.1                             # no 2000 mm standard errors
    ident = quiet(mechcal.calibrate, mech, cal, free="identifiable", validation=val)
    assert r.validation.after[0] == pytest.approx(ident.validation.after[0], rel=1e-3)
    if rcond < 1e-7:          # the near redundancies (about 1e-7 and 1e-9) stand above rcond here
        assert r.history[-1].svd.rank_rule == "structure"


def test_identifiable_reuses_the_first_linearisation(ur10_data, monkeypatch):
    """free: identifiable linearises no more often than the kept names do."""
    from mechcal.core.problem import CalibrationProblem

    mech, cal, _ = ur10_data
    calls = {"n": 0}
    original = CalibrationProblem.linearize

    def counted(self, d, state=None):
        calls["n"] += 1
        return original(self, d, state)

    monkeypatch.setattr(CalibrationProblem, "linearize", counted)
    a = quiet(mechcal.calibrate, mech, cal, free="identifiable", initial="design")
    n_ident = calls["n"]
    calls["n"] = 0
    b = quiet(mechcal.calibrate, mech, cal, free=a.identifiability.kept_names, initial="design")
    assert n_ident == calls["n"] and np.allclose(a.d, b.d, rtol=1e-9, atol=1e-9)
