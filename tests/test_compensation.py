"""Compensation beyond the parametric model: the extended mechanism, the residual map, the stage.

Independent references: finite differences (Jacobians), numpy's Legendre
series, the simulator's true machine (``forward_unmodelled``, the drawn drive
phases), a known smooth field.  The stage: validation data never change a
choice; on data the model explains ``auto`` keeps the plain model; on a
machine with errors the model lacks it compensates and the held-out error
drops; bad input is one line naming the key, exit 2, nothing written.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from _cli_util import assert_user_error, copy_example, keep_rows, snapshot

import mechcal
from mechcal.core.compensation import Compensation, apply
from mechcal.core.compensation.cross_validation import fold_labels, one_se, score
from mechcal.core.compensation.extended import ErrorAxes, ErrorAxis, ExtendedMechanism, build_terms, legendre
from mechcal.core.compensation.residual_map import SMOOTHING_GRID, cv_fields, fit_map
from mechcal.core.design import Design
from mechcal.core.mechanism import Mechanism
from mechcal.errors import DomainError, UserError
from mechcal.simulation import UnmodelledErrors, grid
from mechcal.stages.compensation import command, from_dataset
from mechcal.stages.compensation.report import report_lines
from mechcal.testing import jacobian_errors

UM = 1e-3
SIGMA = {"xV": 0.002, "yV": 0.002}
ERRORS = UnmodelledErrors(guide_bow=6 * UM, guide_wave=2 * UM, guide_wave_pitch=800.0, drive_error=1 * UM,
                          drive_pitch=5.0)


@pytest.fixture(scope="module")
def axes(trijoint):
    from mechcal.stages.compensation.axes import error_axes

    declared = error_axes(trijoint)
    assert declared.model.input_names == ("s12", "s15", "t12", "t15")     # its code generated once
    return declared


@pytest.fixture(scope="module")
def travel(trijoint, plate):
    S = trijoint.inverse(trijoint.nominal, plate)
    return {n: (S[:, j].min(), S[:, j].max()) for j, n in enumerate(trijoint.input_names)}


def _fit(mech, data, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return mechcal.calibrate(mech, data, **kw)


def _machine(trijoint, plate, seed, unmodelled, noise=0.002):
    sim = mechcal.simulate(trijoint, plate, noise=noise, machine_seed=seed, seed=100 + seed,
                           unmodelled=unmodelled)
    return sim, _fit(trijoint, sim.data, sigma=SIGMA)


def _grid_data(trijoint, seed, unmodelled, shape=(12, 10), noise=0.0, noise_seed=7):
    p = trijoint.design.extras["pin_plate"]
    return mechcal.simulate(trijoint, grid(trijoint, shape, p["x"], p["y"]), noise=noise, machine_seed=seed,
                            seed=noise_seed, unmodelled=unmodelled).data


# ----------------------------------------------------------------------------- the extended mechanism
def test_legendre_values_and_derivatives_match_numpy():
    u = np.linspace(-1, 1, 41)
    P, dP = legendre(u, 9)
    for k in range(10):
        c = np.zeros(k + 1)
        c[k] = 1.0
        assert np.allclose(P[:, k], np.polynomial.legendre.legval(u, c), atol=1e-13)
        assert np.allclose(dP[:, k], np.polynomial.legendre.legval(u, np.polynomial.legendre.legder(c)),
                           atol=1e-11)


@pytest.mark.slow
def test_extended_trijoint_jacobians_match_finite_differences(trijoint, plate, axes, travel):
    ext = ExtendedMechanism(axes.model, trijoint, build_terms(axes, 5, 5.0, travel))
    assert ext.parameter_names[10:] == (
        "straight_s12_2", "straight_s12_3", "straight_s12_4", "straight_s12_5", "drive_s12_sin",
        "drive_s12_cos", "straight_s15_2", "straight_s15_3", "straight_s15_4", "straight_s15_5",
        "drive_s15_sin", "drive_s15_cos")
    rng = np.random.default_rng(1)
    d = ext.nominal + np.r_[rng.normal(0, 0.3, 10) * [1, 1, 1, 1, 1e-3, 1e-3, 1, 1, 1, 1],
                            rng.normal(0, 0.01, 12)]
    S = trijoint.inverse(trijoint.nominal, plate[::7])
    V = ext.forward(d, S) + rng.normal(0, 0.01, (len(S), 2))
    errors = jacobian_errors(ext, d, S, V)
    assert max(errors.values()) < 1e-6, errors
    # Forward and inverse kinematics of the extended model agree.
    assert np.abs(ext.f(d, ext.inverse(d, plate[::7]), plate[::7])).max() < 1e-9


class XYTable(Mechanism):
    """A Cartesian table with a squareness error; its axes' straightness displaces the other output."""

    name = "xy_table"
    parameters = {"x0": "length", "y0": "length", "alpha": "angle"}
    inputs = {"sx": "length", "sy": "length"}
    outputs = {"x": "length", "y": "length"}
    explicit = True
    vectorized_designs = False

    def evaluate(self, d, S, V):
        x0, y0, alpha = d
        n = len(S)
        sa, ca = np.sin(alpha), np.cos(alpha)
        f = V - np.column_stack([x0 + S[:, 0] + S[:, 1] * sa, y0 + S[:, 1] * ca])
        Jd = np.zeros((n, 2, 3))
        Jd[:, 0, 0] = Jd[:, 1, 1] = -1.0
        Jd[:, 0, 2], Jd[:, 1, 2] = -S[:, 1] * ca, S[:, 1] * sa
        Js = np.zeros((n, 2, 2))
        Js[:, 0, 0], Js[:, 0, 1], Js[:, 1, 1] = -1.0, -sa, -ca
        return f, Jd, Js, np.broadcast_to(np.eye(2), (n, 2, 2)).copy()

    def forward_kinematics(self, d, S):
        return V_of(d, S)

    def error_axes(self):
        return ErrorAxes(self, (ErrorAxis("sx", straightness={"y": 1.0}, drive=False),
                                ErrorAxis("sy", straightness={"x": 1.0}, drive=False)))


def V_of(d, S):
    return np.column_stack([d[0] + S[:, 0] + S[:, 1] * np.sin(d[2]), d[1] + S[:, 1] * np.cos(d[2])])


@pytest.fixture(scope="module")
def table():
    return XYTable(Design(nominal={"x0": 0.0, "y0": 0.0, "alpha": 0.0}))


def test_output_direction_terms_jacobians_and_forward(table):
    rng = np.random.default_rng(2)
    S = rng.uniform(0, 400, (30, 2))
    ext = ExtendedMechanism(table, table, build_terms(table.error_axes(), 4, None,
                                                      {"sx": (0.0, 400.0), "sy": (0.0, 400.0)}))
    d = np.r_[0.1, -0.2, 1e-4, rng.normal(0, 0.01, 6)]
    V = ext.forward(d, S)
    assert np.abs(ext.f(d, S, V)).max() < 1e-12
    errors = jacobian_errors(ext, d, S, V + 0.003)
    assert max(errors.values()) < 1e-8, errors


@pytest.mark.slow
def test_lateral_model_is_the_true_machine_with_guide_deviations(trijoint, plate, axes):
    """The base of the Trijoint's extended model against the simulator's true machine."""
    S = trijoint.inverse(trijoint.nominal, plate)
    machine = {"guide_bow": 0.006, "bow_travel": {"s12": [140.0, 1700.0], "s15": [150.0, 1360.0]},
               "bow_sign": {"s12": 1.0, "s15": -1.0}, "guide_wave": 0.002, "guide_wave_pitch": 800.0,
               "wave_phase": {"s12": 0.3, "s15": 2.0}}
    dev = trijoint.guide_deviation(S, machine)
    V_model = axes.model.forward(trijoint.nominal, np.column_stack([S, dev]))
    V_true = trijoint.forward_unmodelled(trijoint.nominal, S, machine)
    assert np.abs(V_true - trijoint.forward(trijoint.nominal, S)).max() > 5e-3    # the deviation matters
    assert np.abs(V_model - V_true).max() < 1e-9


@pytest.mark.slow
def test_extended_model_identifies_the_true_drive_error(trijoint, plate, axes, travel):
    sim = mechcal.simulate(trijoint, plate, machine_seed=4, seed=1,
                           unmodelled=UnmodelledErrors(drive_error=1 * UM, drive_pitch=5.0))
    ext = ExtendedMechanism(axes.model, trijoint, build_terms(axes, 1, 5.0, travel))
    r = _fit(ext, sim.data)
    got = dict(zip(ext.parameter_names[10:], r.d[10:]))
    # E sin(w s + psi) = E cos(psi) sin(w s) + E sin(psi) cos(w s)
    for s, phase in sim.unmodelled["drive_phase"].items():
        assert got[f"drive_{s}_sin"] == pytest.approx(UM * np.cos(phase), abs=2e-3 * UM)
        assert got[f"drive_{s}_cos"] == pytest.approx(UM * np.sin(phase), abs=2e-3 * UM)
    assert np.abs(r.residual).max() < 0.01 * UM


@pytest.mark.slow
def test_straightness_terms_converge_to_the_true_guides(trijoint, plate, axes, travel):
    sim = mechcal.simulate(trijoint, plate, machine_seed=4, seed=1, unmodelled=UnmodelledErrors(
        guide_bow=6 * UM, guide_wave=2 * UM, guide_wave_pitch=800.0))
    rms = [np.sqrt(np.mean(_fit(trijoint, sim.data).residual ** 2))]
    for order in (4, 8):
        ext = ExtendedMechanism(axes.model, trijoint, build_terms(axes, order, None, travel))
        rms.append(np.sqrt(np.mean(_fit(ext, sim.data).residual ** 2)))
    assert rms[0] > 1.0 * UM and rms[1] < 0.6 * rms[0] and rms[2] < 0.03 * rms[0], rms


# ----------------------------------------------------------------------------- the residual map
def _field(X):
    x, y = X[:, 0] / 1000.0, X[:, 1] / 1000.0
    return 5 * UM * np.column_stack([np.sin(3 * x + 1) * np.cos(2 * y), np.cos(2.5 * x - y)])


def _cv_choice(X, U, folds=5):
    labels = fold_labels(len(X), folds, 0)
    parts, idx = [], []
    for k in range(folds):
        tr, te = labels != k, labels == k
        parts.append((X[tr], U[tr], X[te]))
        idx.append(te)
    fields = cv_fields(parts, SMOOTHING_GRID, None, ["length", "length"])
    R = np.empty((len(SMOOTHING_GRID),) + U.shape)
    for te, fl in zip(idx, fields):
        R[:, te] = U[te] - fl
    scores = [score(r, np.ones(2), np.ones(2, bool)) for r in R]
    order = np.argsort(SMOOTHING_GRID)[::-1]
    return int(order[one_se([scores[j] for j in order])])


def test_residual_map_reproduces_a_smooth_field_with_cv_smoothing():
    rng = np.random.default_rng(3)
    X = rng.uniform(0, 1000, (150, 2)) * [1.0, 0.8]
    noisy = _field(X) + rng.normal(0, 1 * UM, X.shape)
    Xt = rng.uniform(50, 950, (400, 2)) * [1.0, 0.8]
    chosen = []
    for size in (1.0, 10.0):     # the same machine, 10 times larger
        k_noisy, k_clean = _cv_choice(X * size, noisy), _cv_choice(X * size, _field(X))
        assert 0 < k_noisy < len(SMOOTHING_GRID) - 1          # neither interpolating nor affine
        assert k_clean < k_noisy                             # less noise: less smoothing
        m = fit_map("outputs", ("x", "y"), X * size, noisy, SMOOTHING_GRID[k_noisy])
        err = m.field(Xt * size) - _field(Xt)
        assert np.sqrt(np.mean(err**2)) < 0.5 * UM                     # half the noise
        assert np.sqrt(np.mean(err**2)) < 0.15 * np.sqrt(np.mean(_field(Xt) ** 2))
        chosen.append(k_noisy)
    # The scaled coordinates make a smoothing value mean the same on any machine.
    assert chosen[0] == chosen[1]


def test_apply_corrects_targets_and_inputs_and_refuses_to_extrapolate():
    rng = np.random.default_rng(4)
    X = rng.uniform(0, 1000, (60, 2))
    for space in ("outputs", "inputs"):
        m = fit_map(space, ("a", "b"), X, _field(X) * 100, 1e-3)      # a large field: 0.5 mm
        T = rng.uniform(100, 900, (20, 2))
        out = apply(Compensation("residual_map", np.zeros(1), m), T)
        if space == "outputs":
            assert np.allclose(out, T - m.field(T), atol=1e-12)
        else:
            assert np.abs(out + m.field(out) - T).max() < 1e-9
    with pytest.raises(DomainError, match="outside the box"):
        apply(m, np.array([[500.0, 1200.0]]))
    assert np.isfinite(apply(m, np.array([[500.0, 1200.0]]), extrapolate=True)).all()
    assert np.array_equal(apply(Compensation("none", np.zeros(1)), T), T)


# ----------------------------------------------------------------------------- the stage
@pytest.fixture(scope="module")
def unmodelled(trijoint, plate):
    sim, r = _machine(trijoint, plate, 3, ERRORS)
    return sim, r, _grid_data(trijoint, 3, ERRORS)


def _compensate(trijoint, sim, r, validation=None, **kw):
    return mechcal.compensate(trijoint, sim.data, r, sigma=SIGMA, validation=validation,
                              extended={"drive_pitch": 5.0}, **kw).stages["compensation"]


@pytest.mark.slow          # a whole compensation study; the quick subset keeps the method tests
def test_compensation_helps_on_a_machine_with_unmodelled_errors(trijoint, unmodelled):
    sim, r, val = unmodelled
    o = _compensate(trijoint, sim, r, validation=val)
    assert o.method == "extended"
    assert o.validation["extended"].max < 0.7 * o.validation["none"].max
    assert o.validation["residual_map"].rms < o.validation["none"].rms
    # The commands of the compensated machine reach the targets in the extended model.
    T = grid(trijoint, (5, 4), [-500, 500], [-400, 400])
    S = command(o.compensation, trijoint, T)
    assert np.abs(o.extended_mechanism.forward(o.extended.d, S) - T).max() < 1e-9


@pytest.mark.slow          # three compensations with their cross-validation (15 s)
def test_validation_data_never_change_a_choice(trijoint, plate, unmodelled):
    sim, r, val = unmodelled
    other = _grid_data(trijoint, 3, ERRORS, shape=(7, 9), noise=0.002, noise_seed=8)
    runs = [_compensate(trijoint, sim, r, validation=v) for v in (val, other, None)]
    first = runs[0]
    for o in runs[1:]:
        assert (o.method, o.smoothing, o.order) == (first.method, first.smoothing, first.order)
        for m in first.cv:
            assert np.array_equal(o.cv[m].loss, first.cv[m].loss)
        assert np.array_equal(o.compensation.extended_d, first.compensation.extended_d)
    assert runs[0].validation["none"].max != runs[1].validation["none"].max and not runs[2].validation


@pytest.mark.slow          # a compensation with its cross-validation per seed (8 s each)
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_on_model_consistent_data_auto_keeps_the_plain_model(trijoint, plate, seed):
    sim, r = _machine(trijoint, plate, seed, None)
    o = _compensate(trijoint, sim, r)
    assert o.method == "none", o.reason
    lines = "\n".join(report_lines(o))
    assert "Compensation does not help on these data" in lines


@pytest.mark.slow          # two pipelines with their compensation's cross-validation (10 s)
@pytest.mark.filterwarnings("ignore::mechcal.errors.FitWarning")
def test_results_round_trip_commands_the_same_inputs(trijoint, unmodelled, tmp_path):
    sim, r, val = unmodelled
    import xarray as xr

    from mechcal.io.measurements import write_measurements_csv

    write_measurements_csv(tmp_path / "cal.csv", trijoint, sim.data)
    for method in ("residual_map", "extended"):
        pipe = {"mechanism": {"name": "trijoint_900h"}, "data": {"calibration": str(tmp_path / "cal.csv")},
                "weights": {"sigma": SIGMA}, "output": {"directory": str(tmp_path / method)},
                "compensation": {"method": method, "extended": {"drive_pitch": 5.0, "order": 3}}}
        res = mechcal.run_pipeline(pipe, report=False)       # (the HTML report is not this test's)
        o = res.stages["compensation"]
        with xr.open_dataset(tmp_path / method / "results.nc") as ds:
            back = from_dataset(ds.load())
        T = grid(trijoint, (4, 3), [-500, 500], [-400, 400])
        assert back.method == method
        assert np.allclose(command(back, trijoint, T), command(o.compensation, trijoint, T), rtol=0,
                           atol=1e-12)
        assert np.abs(command(back, trijoint, T) - trijoint.inverse(res.d, T)).max() > 1e-4


def test_extended_on_a_mechanism_with_declared_output_axes(table):
    """The generic route: a mechanism's own error_axes, straightness displacing the other output."""
    rng = np.random.default_rng(5)
    S = rng.uniform(0, 400, (80, 2))
    d_true = np.array([0.05, -0.03, 2e-4])
    u = S / 200.0 - 1.0
    bow = np.column_stack([3 * UM * (1.5 * u[:, 1] ** 2 - 0.5), 4 * UM * (1.5 * u[:, 0] ** 2 - 0.5)])
    V = V_of(d_true, S) + bow + rng.normal(0, 0.5 * UM, S.shape)
    from mechcal.core.data import Measurements

    data = Measurements(S, V, np.arange(len(S)))
    r = _fit(table, data, sigma={"x": 0.0005, "y": 0.0005})
    o = mechcal.compensate(table, data, r, sigma={"x": 0.0005, "y": 0.0005}).stages["compensation"]
    assert o.method == "extended" and o.order >= 2
    got = dict(zip(o.compensation.extended_names, o.compensation.extended_d))
    assert got["straight_sy_2"] == pytest.approx(3 * UM, abs=0.5 * UM)     # sy's straightness moves x
    assert got["straight_sx_2"] == pytest.approx(4 * UM, abs=0.5 * UM)


def test_bad_keywords_and_methods_are_user_errors(trijoint, unmodelled, table):
    sim, r, _ = unmodelled
    cases = [({"method": "magic"}, "compensation.method"),
             ({"residual_map": {"smoothing": -1}}, "compensation.residual_map.smoothing"),
             ({"extended": {"order": 0}}, "compensation.extended.order"),
             ({"folds": 1}, "compensation.folds"),
             ({"folds": 20, "residual_map": {"neighbors": 95}}, "compensation.residual_map")]
    for kw, key in cases:
        with pytest.raises(UserError) as exc:
            mechcal.compensate(trijoint, sim.data, r, **kw)
        assert exc.value.key.startswith(key), (kw, exc.value)
    plain = type("Plain", (XYTable,), {"error_axes": lambda self: None})(table.design)   # declares none
    S = np.arange(10.0)[:, None] * [1.0, 2.0]
    data = mechcal.core.data.Measurements(S, V_of(table.nominal, S), np.arange(10))
    with pytest.raises(UserError, match="declares no error axes") as exc:
        mechcal.compensate(plain, data, _fit(plain, data), method="extended", folds=2)
    assert exc.value.key == "compensation.method"
    selfcal = mechcal.simulate(trijoint, plate_of(trijoint), unmeasured=["yV"]).data
    with pytest.raises(UserError, match="needs measured outputs") as exc:
        mechcal.compensate(trijoint, selfcal, r)
    assert exc.value.key == "compensation"


def plate_of(mech):
    from mechcal.simulation import pin_plate

    return pin_plate(mech)


# ----------------------------------------------------------------------------- the command line
BLOCK = "\ncompensation:\n  method: {method}\n{extra}"


@pytest.mark.parametrize("case", ["few_poses", "neighbors", "after_subspace"])
def test_run_refuses_what_the_compensation_cannot_do(case, cli, tmp_path):
    d = copy_example(tmp_path / "work")
    extra = {"few_poses": "", "neighbors": "  residual_map: {neighbors: 90}\n",
             "after_subspace": ""}[case]
    with open(d / "pipeline.yaml", "a", encoding="utf-8") as fh:
        if case == "after_subspace":
            fh.write("\nsubspace:\n  iterations: 2\n")
        fh.write(BLOCK.format(method="residual_map", extra=extra))
    if case == "few_poses":
        keep_rows(d / "calibration.csv", 8)
    key = {"few_poses": "compensation.folds", "neighbors": "compensation.residual_map.neighbors",
           "after_subspace": "compensation"}[case]
    before = snapshot(d)
    proc = cli("run", "pipeline.yaml", "--output", d / "out", cwd=d)
    msg = assert_user_error(proc, d, before, ["pipeline.yaml", key], outdir=d / "out")
    assert "line" in msg
