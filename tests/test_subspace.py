"""The weak-subspace stage (docs/method.md; the paper, sections 4-5) through the Python API.

The data are simulated with noise only (2 um probing noise on the 99-pin
plate, no unmodelled errors), so the model explains them exactly and the
properties below are those the method guarantees; the one statistical check
(GA against the NSGA-II front, seed spread) uses the paper's budget of 2000
evaluations.  The runs of the optimizers are shared by the tests (module
fixtures, cached by their settings).
"""

from __future__ import annotations

import numpy as np
import pytest

import mechcal
from mechcal.core.parameters import sigma_in_mechanism_units
from mechcal.core.problem import CalibrationProblem
from mechcal.core.solver import SolverOptions, decompose, gauss_newton
from mechcal.errors import UserError
from mechcal.objectives.builtin import MaxAbs, MeanAbs
from mechcal.stages.subspace import SubspaceSpec, WeakSubspace

WEIGHTS = np.array([1.0, 1.0])           # the default objectives: mean_abs + max_abs
OBJECTIVES = [("mean_abs", 1.0), ("max_abs", 1.0)]
FULL = {"population": 40, "evaluations": 2000}    # the paper's budget, for the statistical checks
SMALL = {"population": 20, "evaluations": 300}     # where only the mechanics are tested


# --------------------------------------------------------------------------- data
@pytest.fixture(scope="module")
def data(trijoint, plate):
    return mechcal.simulate(trijoint, plate, noise=0.002, machine_seed=1, seed=2).data


@pytest.fixture(scope="module")
def validation(trijoint):
    targets = mechcal.simulation.grid(trijoint, (11, 9), (-540, 540), (-440, 440))
    return mechcal.simulate(trijoint, targets, noise=0.002, machine_seed=1, seed=3).data


@pytest.fixture(scope="module")
def gn(trijoint, data):
    return mechcal.calibrate(trijoint, data)


@pytest.fixture(scope="module")
def problem(trijoint, data, gn):
    return CalibrationProblem(trijoint, data, gn.free, None)


@pytest.fixture(scope="module")
def weighted_problem(trijoint, data):
    """Unequal per-output weights: the whitening of the batched path must match the solver's."""
    sigma = {"xV": 0.001, "yV": 0.004}
    r = mechcal.calibrate(trijoint, data, sigma=sigma)
    return CalibrationProblem(trijoint, data, r.free, sigma_in_mechanism_units(trijoint, sigma, data)), r


@pytest.fixture(scope="module")
def run(trijoint, data, gn, validation):
    """``run(**kwargs)``: ``modified_calibration`` of the noise-only data, cached by its settings."""
    cache = {}

    def go(**kwargs):
        key = tuple(sorted((k, repr(v) if isinstance(v, (int, float, str, list, tuple)) else id(v))
                           for k, v in kwargs.items()))
        if key not in cache:
            kw = {"validation": validation, **kwargs}
            cache[key] = mechcal.modified_calibration(trijoint, data, gn, **kw)
        return cache[key]

    return go


def weighted(F):
    return np.asarray(F) @ WEIGHTS


def rel_close(a, b, rtol=1e-12):
    """``a`` equals ``b`` to ``rtol`` relative to the size of the parameters."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    scale = max(np.abs(b).max(), 1.0)
    np.testing.assert_allclose(a, b, rtol=0, atol=rtol * scale)


def dominates(a, b):
    return bool(np.all(a <= b) and np.any(a < b))


def sample_objectives(space, n, seed=0):
    """Objectives ``(n, 2)`` (mean_abs, max_abs) of ``n`` uniform random feasible points."""
    rng = np.random.default_rng(seed)
    T = rng.uniform(space.lower, space.upper, (n, space.n_var))
    D, bad = space.designs(T)
    E, bad2 = space.errors(D)
    ok = ~(bad | bad2)
    V = space.problem.data.V
    F = np.column_stack([MeanAbs().prepare(V)(E), MaxAbs().prepare(V)(E)])
    return F[ok]


# --------------------------------------------------------------------------- parametrisation
@pytest.mark.parametrize("freed", ["all", "last"])
@pytest.mark.parametrize("iterations", [1, 2, 3, 4])
def test_zero_offsets_reproduce_gauss_newton(problem, gn, iterations, freed):
    space = WeakSubspace(problem, gn.d_nominal, SubspaceSpec(iterations, 2, freed))
    assert len(space.reference) == iterations + 1
    assert space.n_var == 2 * (iterations if freed == "all" else 1)
    D, bad = space.designs(np.zeros((3, space.n_var)))
    assert not bad.any()
    for row in D:
        rel_close(row, space.reference[-1].d)
    # The reference iterates are the plain Gauss-Newton iterates from the design values.
    options = SolverOptions(max_iterations=iterations, ftol=0, xtol=0)
    history, _, _ = gauss_newton(problem, gn.d_nominal, options)
    np.testing.assert_array_equal(space.reference[0].d, gn.d_nominal)
    for i, it in enumerate(space.reference):
        if i < len(history):
            rel_close(it.d, history[i].d)
        else:
            # The solver stops where a step would raise the deviations by rounding (at the
            # optimum after 3 steps here); the reference takes that step: a move by rounding
            # (its size depends on the generated code's operation order), far below the
            # standard errors.
            assert np.all(np.abs(it.d - history[-1].d) <= 1e-3 * gn.std_error), (i, it.d - history[-1].d)
    # The calibration's own (converged) iterates are the same points.
    for i in range(min(iterations + 1, len(gn.history))):
        rel_close(space.reference[i].d, gn.history[i].d)


@pytest.mark.parametrize("freed", ["all", "last"])
def test_zero_offsets_reproduce_weighted_gauss_newton(weighted_problem, freed):
    problem, r = weighted_problem
    space = WeakSubspace(problem, r.d_nominal, SubspaceSpec(3, 2, freed))
    D, bad = space.designs(np.zeros((2, space.n_var)))
    assert not bad.any()
    history, _, _ = gauss_newton(problem, r.d_nominal, SolverOptions(max_iterations=3, ftol=0, xtol=0))
    for row in D:
        rel_close(row, history[-1].d)
    rel_close(D[0], r.d)


@pytest.mark.parametrize("freed", ["all", "last"])
def test_shared_designs_linearised_once(weighted_problem, monkeypatch, freed):
    """Up to the first freed iteration all individuals are at one design: it is linearised once,
    and every design's linearisation has the bits that a batch of its own gives."""
    problem, r = weighted_problem
    spec = SubspaceSpec(3, 2, freed)
    space = WeakSubspace(problem, r.d_nominal, spec)
    T = np.random.default_rng(4).uniform(space.lower, space.upper, (5, space.n_var)) * 0.5
    rows = []
    batched = WeakSubspace._batched_svd
    monkeypatch.setattr(WeakSubspace, "_batched_svd",
                        lambda self, D, ref: rows.append(len(D)) or batched(self, D, ref))
    D, bad = space.designs(T)
    # Iterations 2 and 3 linearised: at five designs each ("all"), at one shared design ("last").
    assert rows == ([5, 5] if freed == "all" else [1, 1])
    assert not bad.any()
    alone = np.vstack([space.designs(t[None])[0] for t in T])
    np.testing.assert_array_equal(D, alone)


def test_blocks_of_the_population_change_no_bit(weighted_problem, monkeypatch):
    """The population linearised in blocks (here one design each, and a block of 2 and 3) gives the
    bits of one batch."""
    from mechcal.stages.subspace import parametrisation

    problem, r = weighted_problem
    space = WeakSubspace(problem, r.d_nominal, SubspaceSpec(3, 2, "all"))
    T = np.random.default_rng(6).uniform(space.lower, space.upper, (5, space.n_var)) * 0.5
    D, bad = space.designs(T)
    per_design = 8 * problem.data.S.shape[0] * len(problem.mechanism.constraint_names) * (space._n_free + 1)
    for budget in (1, 3 * per_design):
        monkeypatch.setattr(parametrisation, "BLOCK_BYTES", budget)
        Db, badb = space.designs(T)
        np.testing.assert_array_equal(Db, D)
        np.testing.assert_array_equal(badb, bad)


def _sequential_design(problem, space, t):
    """One individual, step by step with the solver itself (``gauss_newton(steps=...)``)."""
    k = space.spec.free_directions
    cols = {it: j for j, it in enumerate(space.freed_iterations)}

    def steps(i, svd):
        # Offsets are along the plain iterate's singular vectors: align the signs first.
        sign = np.sign(np.sum(svd.V * space.reference[i].svd.V, axis=0))
        sign[sign == 0] = 1.0
        y = sign * svd.rhs
        if i in cols:
            j = cols[i]
            y[svd.rank - k:svd.rank] += t[j * k:(j + 1) * k]
        return sign * y

    it = space.spec.iterations
    options = SolverOptions(max_iterations=it, ftol=0, xtol=0)
    history, _, _ = gauss_newton(problem, space.d0, options, steps=steps)
    assert len(history) == it + 1
    return history[-1].d


@pytest.mark.parametrize("freed", ["all", "last"])
@pytest.mark.parametrize("weighted_case", [False, True])
def test_population_equals_individuals(problem, weighted_problem, gn, freed, weighted_case):
    prob, d0 = (weighted_problem[0], weighted_problem[1].d_nominal) if weighted_case else (problem,
                                                                                       gn.d_nominal)
    space = WeakSubspace(prob, d0, SubspaceSpec(3, 2, freed))
    rng = np.random.default_rng(5)
    T = rng.uniform(space.lower, space.upper, (6, space.n_var))
    T[0] = 0.0
    D, bad = space.designs(T)
    assert D.shape == (6, len(d0)) and not bad.any()
    E, _ = space.errors(D)
    V = prob.data.V
    F = MaxAbs().prepare(V)(E)
    ref = space.reference[-1].d
    for p in range(len(T)):
        alone, bad1 = space.designs(T[p])          # a 1-D individual is a population of one
        rel_close(alone[0], D[p], rtol=1e-13)
        assert not bad1[0]
        np.testing.assert_allclose(MaxAbs().prepare(V)(space.errors(alone)[0]), F[p], rtol=1e-11)
        # The same individual computed one Newton step at a time by the solver.
        rel_close(_sequential_design(prob, space, T[p]), D[p], rtol=1e-11)
        if p > 0:
            assert np.abs(D[p] - ref).max() > 1e-6, "non-zero offsets must change the design"


@pytest.mark.parametrize("k", [1, 2, 3])
def test_offsets_move_first_step_only_in_weak_subspace(problem, gn, k):
    space = WeakSubspace(problem, gn.d_nominal, SubspaceSpec(1, k, "all"))
    svd = space.reference[0].svd
    assert space.labels == tuple(f"i1_c{c}" for c in range(svd.rank - k, svd.rank))
    rng = np.random.default_rng(1)
    T = rng.uniform(space.lower, space.upper, (5, k))
    D, _ = space.designs(T)
    free = problem.free
    for t, d in zip(T, D):
        change = (d - space.reference[-1].d)[free] / svd.scale      # scaled step coordinates
        expected = svd.V[:, svd.rank - k:svd.rank] @ t
        np.testing.assert_allclose(change, expected, rtol=0, atol=1e-9 * np.abs(expected).max())
        # No component along the strong directions.
        strong = svd.V[:, :svd.rank - k].T @ change
        assert np.abs(strong).max() <= 1e-9 * np.linalg.norm(change)
        assert np.linalg.norm(change) > 0


def test_offsets_of_the_last_iteration_stay_in_its_weak_subspace(problem, gn):
    space = WeakSubspace(problem, gn.d_nominal, SubspaceSpec(3, 2, "last"))
    svd = space.reference[2].svd           # the linearisation of the last (third) step
    T = np.array([[0.3, -1.0], [-0.5, 2.0]]) * space.upper
    D, _ = space.designs(T)
    for t, d in zip(T, D):
        change = (d - space.reference[-1].d)[problem.free] / svd.scale
        expected = svd.V[:, -2:] @ t
        np.testing.assert_allclose(change, expected, rtol=0, atol=1e-8 * np.abs(expected).max())


# --------------------------------------------------------------------------- bounds
def test_default_bounds_are_three_sigma_over_sqrt_s(problem, gn):
    space = WeakSubspace(problem, gn.d_nominal, SubspaceSpec(3, 2, "all"))
    # sigma: residual standard deviation at the solution (unit weights: the data's units)
    np.testing.assert_allclose(space.sigma, gn.sigma_hat, rtol=1e-6)
    n, rank = problem.n_equations, space.reference[-1].svd.rank
    rss = problem.linearize(space.reference[-1].d).rss
    np.testing.assert_allclose(space.sigma, np.sqrt(rss / (n - rank)), rtol=1e-12)
    assert space.labels == ("i1_c8", "i1_c9", "i2_c8", "i2_c9", "i3_c8", "i3_c9")
    for label, lo, hi in zip(space.labels, space.lower, space.upper):
        i, comp = int(label[1:label.index("_")]) - 1, int(label.split("_c")[1])
        # The reference SVD, recomputed at the plain iterate d_i
        svd = decompose(problem.linearize(space.reference[i].d), 1e-10, "columns")
        expected = 3.0 * space.sigma / svd.sigma[comp]
        np.testing.assert_allclose(hi, expected, rtol=1e-9)
        assert lo == -hi
        if i < len(gn.history):        # and the singular values the calibration reported
            np.testing.assert_allclose(hi, 3.0 * space.sigma / gn.history[i].svd.sigma[comp],
                                       rtol=1e-9)
    # The weakest direction gets the widest interval.
    assert np.all(space.upper[1::2] > space.upper[0::2])


def test_bound_factor_and_bounds_override(problem, gn, run):
    base = WeakSubspace(problem, gn.d_nominal, SubspaceSpec(3, 2, "all"))
    half = WeakSubspace(problem, gn.d_nominal, SubspaceSpec(3, 2, "all", bound_factor=1.5))
    np.testing.assert_allclose(half.upper, base.upper / 2, rtol=1e-14)
    fixed = WeakSubspace(problem, gn.d_nominal, SubspaceSpec(3, 2, "all", bounds=0.25))
    np.testing.assert_array_equal(fixed.upper, np.full(6, 0.25))
    np.testing.assert_array_equal(fixed.lower, np.full(6, -0.25))
    # Through the API: the outcome carries the bounds, and every variant respects them.
    for kw, upper in (({}, base.upper), ({"bound_factor": 1.5}, half.upper), ({"bounds": 0.25}, fixed.upper)):
        o = run(**SMALL, **kw).subspace
        np.testing.assert_allclose(o.upper, upper, rtol=1e-12)
        np.testing.assert_allclose(o.lower, -upper, rtol=1e-12)
        assert np.all(o.X >= o.lower) and np.all(o.X <= o.upper)


# --------------------------------------------------------------------------- optimizers
@pytest.mark.parametrize("seed", [0, pytest.param(1, marks=pytest.mark.slow)])
def test_nsga2_variants_are_mutually_non_dominated(run, problem, gn, seed):
    o = run(optimizer="nsga2", seed=seed, **FULL).subspace
    F = o.F["calibration"]
    assert len(o.X) >= 2, "NSGA-II should return several Pareto variants"
    assert np.isfinite(F).all()
    for a in range(len(F)):
        for b in range(len(F)):
            assert a == b or not dominates(F[b], F[a]), f"variant {b} dominates variant {a}"
    assert np.all(o.X >= o.lower) and np.all(o.X <= o.upper)
    # Each variant is at least as good as the worst of a random sample on every objective.
    space = WeakSubspace(problem, gn.d_nominal, SubspaceSpec())
    sample = sample_objectives(space, 2000, seed=seed)
    assert len(sample) > 1900
    assert np.all(F <= sample.max(axis=0))


@pytest.mark.parametrize("seed", [0, *(pytest.param(s, marks=pytest.mark.slow) for s in (1, 2))])
def test_weighted_sum_ga_lies_on_the_nsga2_front(run, seed):
    ga = run(optimizer="weighted_sum_ga", seed=seed, **FULL).subspace
    ns = run(optimizer="nsga2", seed=seed, **FULL).subspace
    assert len(ga.X) == 1
    ga_ws = weighted(ga.F["calibration"][0])
    front_ws = weighted(ns.F["calibration"]).min()
    gap = (ga_ws - front_ws) / front_ws
    assert gap <= 0.01, f"GA weighted sum {ga_ws:.6g} is {100 * gap:.3f}% above the front's {front_ws:.6g}"


@pytest.mark.slow
def test_same_seed_same_result_other_seeds_same_best(trijoint, data, gn, run):
    for optimizer in ("weighted_sum_ga", "nsga2"):
        a = run(optimizer=optimizer, seed=0, **FULL).subspace
        b = mechcal.modified_calibration(trijoint, data, gn, optimizer=optimizer, seed=0, **FULL).subspace
        np.testing.assert_array_equal(a.X, b.X)
        np.testing.assert_array_equal(a.D, b.D)
        np.testing.assert_array_equal(a.F["calibration"], b.F["calibration"])
        np.testing.assert_array_equal(a.best_history, b.best_history)
        assert a.selected == b.selected
    best = np.array([weighted(run(optimizer="weighted_sum_ga", seed=s, **FULL).subspace.F["calibration"][0])
                     for s in (0, 1, 2)])
    spread = (best.max() - best.min()) / best.min()
    assert spread < 0.01, f"best weighted sums {best} spread {100 * spread:.3f}%"
    other = run(optimizer="weighted_sum_ga", seed=1, **FULL).subspace
    assert not np.array_equal(other.X, run(optimizer="weighted_sum_ga", seed=0, **FULL).subspace.X)


@pytest.mark.parametrize("optimizer", ["weighted_sum_ga", "nsga2"])
def test_best_history(run, optimizer):
    o = run(optimizer=optimizer, seed=0, **FULL).subspace
    h = o.best_history
    assert h.ndim == 2 and h.shape[1] == 2 and len(h) >= 2
    assert np.all(np.diff(h[:, 0]) > 0), "evaluation counts must increase"
    assert np.all(np.diff(h[:, 1]) <= 0), "the best so far must not increase"
    assert h[0, 0] == FULL["population"]
    assert h[-1, 0] == FULL["evaluations"]          # 2000 = 50 populations of 40
    best_variant = weighted(o.F["calibration"]).min()
    if optimizer == "weighted_sum_ga":
        assert h[-1, 1] == best_variant              # the GA returns the best point it evaluated
    else:
        assert h[-1, 1] <= best_variant              # NSGA-II may thin the front's interior


def test_evaluation_budget_when_population_does_not_divide_it(run):
    o = run(optimizer="weighted_sum_ga", population=30, evaluations=800).subspace
    counts = o.best_history[:, 0]
    assert np.all(np.diff(counts) > 0)
    # pymoo stops after the generation that reaches the budget: at most population - 1 more.
    assert 800 <= counts[-1] < 800 + 30


# --------------------------------------------------------------------------- selection
def test_select_weights_and_knee(run, gn):
    r = run(optimizer="nsga2", seed=0, **FULL)
    o = r.subspace
    F = o.F["calibration"]
    assert o.rule == "weights" and o.selected == int(np.argmin(weighted(F)))
    np.testing.assert_array_equal(r.d, o.D[o.selected])
    np.testing.assert_array_equal(o.d_gauss_newton, gn.d)

    rk = run(optimizer="nsga2", seed=0, select="knee", **FULL)
    k = rk.subspace
    np.testing.assert_array_equal(k.X, o.X)         # the rule does not change the search
    assert 0 <= k.selected < len(k.X)
    assert not any(dominates(f, F[k.selected]) for f in F), "the knee must be a Pareto variant"
    lo, hi = F.min(axis=0), F.max(axis=0)
    dist = np.linalg.norm((F - lo) / (hi - lo), axis=1)
    assert k.selected == int(np.argmin(dist))
    np.testing.assert_array_equal(rk.d, k.D[k.selected])

    ga = run(optimizer="weighted_sum_ga", seed=0, select="knee", **SMALL).subspace
    assert ga.selected == 0                          # one variant: the knee is it


def test_select_on_validation(run, gn):
    r = run(optimizer="nsga2", seed=0, select="validation:max_abs", **FULL)
    o = r.subspace
    vals = o.F["validation"][:, 1]
    best = int(np.argmin(vals))
    expected = best if vals[best] < o.F_gauss_newton["validation"][1] else -1
    assert o.selected == expected
    np.testing.assert_array_equal(r.d, gn.d if expected < 0 else o.D[expected])
    # The result's validation residuals are those of the selected design.
    np.testing.assert_allclose(np.abs(r.validation.residual).max(),
                               o.F_gauss_newton["validation"][1] if expected < 0 else vals[expected],
                               rtol=1e-12)


def test_select_keeps_gauss_newton_when_no_variant_beats_it(trijoint, plate, run, gn):
    # Held-out data of a machine that IS the Gauss-Newton solution (no noise): no variant beats it.
    exact = mechcal.simulate(trijoint, plate, noise=0.0, d_true=gn.d).data
    r = run(optimizer="nsga2", seed=0, select="validation:max_abs", validation=exact, **FULL)
    o = r.subspace
    assert o.selected == -1
    assert o.F_gauss_newton["validation"][1] < 1e-9
    assert np.all(o.F["validation"][:, 1] > o.F_gauss_newton["validation"][1])
    np.testing.assert_array_equal(r.d, gn.d)
    np.testing.assert_array_equal(o.d_selected, gn.d)
    np.testing.assert_allclose(r.residual, gn.residual, rtol=0, atol=1e-12)


def test_select_picks_the_variant_that_fits_the_selection_set(trijoint, plate, run, gn):
    base = run(optimizer="nsga2", seed=0, **FULL).subspace
    j = len(base.X) // 2
    exact = mechcal.simulate(trijoint, plate, noise=0.0, d_true=base.D[j]).data
    r = run(optimizer="nsga2", seed=0, select="selection:max_abs", selection=exact, **FULL)
    o = r.subspace
    np.testing.assert_array_equal(o.X, base.X)      # the selection set does not steer the search
    assert o.selected == j
    np.testing.assert_array_equal(r.d, base.D[j])
    assert set(o.F) == {"calibration", "selection", "validation"}


# --------------------------------------------------------------------------- noise only
def test_noise_only_data_gives_no_real_improvement(run, gn, capsys):
    r = run(optimizer="weighted_sum_ga", seed=0, **FULL)
    o = r.subspace
    cal_ga, cal_gn = weighted(o.F["calibration"][0]), weighted(o.F_gauss_newton["calibration"])
    assert cal_ga <= cal_gn
    val_ga, val_gn = o.F["validation"][0, 1], o.F_gauss_newton["validation"][1]
    change = val_ga - val_gn
    with capsys.disabled():
        print(f"\n[noise only] calibration weighted sum {1000 * cal_gn:.4f} -> {1000 * cal_ga:.4f} um; "
              f"validation max_abs {1000 * val_gn:.4f} -> {1000 * val_ga:.4f} um "
              f"(change {1000 * change:+.4f} um)")
    assert abs(change) < 0.001        # < 1 um: the stage only refits noise


# --------------------------------------------------------------------------- bad input
BAD_API = {
    "free_directions_too_many": ({"free_directions": 11}, ["subspace.free_directions", "11", "10 free"]),
    "iterations_zero": ({"iterations": 0}, ["subspace.iterations", "0"]),
    "iterations_not_integer": ({"iterations": 2.5}, ["subspace.iterations"]),
    "freed_unknown": ({"freed": "first"}, ["subspace.freed", "first", "all", "last"]),
    "bound_factor_zero": ({"bound_factor": 0}, ["subspace.bound_factor"]),
    "bounds_negative": ({"bounds": -1.0}, ["subspace.bounds"]),
    "unknown_objective": ({"objectives": [("nope", 1.0)]}, ["nope", "objective", "max_abs", "mean_abs"]),
    "unknown_objective_option": ({"objectives": [("percentile", 1.0, {"q": 5})]}, ["percentile", "'q'"]),
    "unknown_optimizer": ({"optimizer": "nope"}, ["nope", "optimizer", "nsga2", "weighted_sum_ga"]),
    "negative_weight": ({"objectives": [("mean_abs", -1.0)]}, ["subspace.objectives", "weight",
                                                                "mean_abs", "-1"]),
    "nan_weight": ({"objectives": [("mean_abs", float("nan"))]}, ["subspace.objectives", "weight"]),
    "all_weights_zero": ({"objectives": [("mean_abs", 0.0), ("max_abs", 0.0)]},
                         ["subspace.objectives", "positive weight"]),
    "no_objectives": ({"objectives": []}, ["subspace.objectives"]),
    "straightness_without_lines": ({"objectives": [("straightness", 1.0)]}, ["straightness", "line"]),
    "select_unknown_set": ({"select": "nowhere:max_abs"}, ["subspace.select", "nowhere"]),
    "select_unknown_objective": ({"select": "calibration:nope"}, ["subspace.select", "nope", "max_abs"]),
    "select_bad_form": ({"select": "best"}, ["subspace.select", "best", "knee"]),
    "select_set_not_given": ({"select": "selection:max_abs"}, ["subspace.select", "selection"]),
    "population_one": ({"population": 1}, ["population"]),
}


@pytest.mark.parametrize("name", sorted(BAD_API))
def test_api_bad_input(trijoint, data, gn, name):
    kwargs, needles = BAD_API[name]
    kw = {**SMALL, **kwargs}
    with pytest.raises(UserError) as info:
        mechcal.modified_calibration(trijoint, data, gn, **kw)
    msg = str(info.value)
    assert "\n" not in msg
    missing = [n for n in needles if n not in msg]
    assert not missing, f"message lacks {missing}: {msg}"


def test_api_free_directions_counts_only_free_parameters(trijoint, data):
    r = mechcal.calibrate(trijoint, data, fixed=["beta2", "beta5", "x1P2"])
    with pytest.raises(UserError, match=r"subspace\.free_directions: 8 is more than the 7 free"):
        mechcal.modified_calibration(trijoint, data, r, free_directions=8, **SMALL)
    out = mechcal.modified_calibration(trijoint, data, r, free_directions=7, iterations=1, **SMALL)
    fixed = ~r.free
    np.testing.assert_array_equal(out.subspace.D[:, fixed], np.broadcast_to(r.d_nominal[fixed],
                                                                            (len(out.subspace.D), 3)))


def test_select_on_a_criterion_that_is_not_searched(trijoint, run, validation):
    """``validation:rms``: any registered objective may choose; the search stays the same."""
    base = run(optimizer="nsga2", seed=0, **FULL).subspace
    r = run(optimizer="nsga2", seed=0, select="validation:rms", **FULL)
    o = r.subspace
    np.testing.assert_array_equal(o.X, base.X)
    assert o.objective_labels == ("mean_abs", "max_abs", "rms")
    np.testing.assert_array_equal(o.weights, [1.0, 1.0, 0.0])
    np.testing.assert_array_equal(o.F["calibration"][:, :2], base.F["calibration"])
    rms = o.F["validation"][:, 2]
    for j in (0, len(o.D) - 1):      # the values are the RMS of the variant's validation errors
        e = trijoint.f(o.D[j], validation.S, validation.V)
        np.testing.assert_allclose(rms[j], np.sqrt(np.mean(e ** 2)), rtol=1e-12)
    best = int(np.argmin(rms))
    assert o.selected == (best if rms[best] < o.F_gauss_newton["validation"][2] else -1)


@pytest.mark.parametrize("case", ["selection_set_without_lines", "validation_set_without_lines"])
def test_api_select_on_a_set_without_the_lines_it_needs(trijoint, data, validation, case):
    """``<set>:straightness`` where that set has no line labels is bad input.

    Straightness needs line labels.  In the first case the calibration data
    have them (straightness is a search objective) but the selection data do
    not; in the second the criterion is not searched and the validation data
    have no lines.  Either way every variant's value on that set is NaN and no
    choice is possible: the stage must say so before it runs (UserError naming
    subspace.select), not fail after the search with numpy's "All-NaN slice
    encountered" (a ValueError; exit status 1 on the command line).
    """
    if case == "selection_set_without_lines":
        targets, labels = mechcal.simulation.lines(trijoint, 3, 3, 12, (-540, 540), (-440, 440))
        lined = mechcal.simulate(trijoint, targets, noise=0.002, machine_seed=1, seed=4, line=labels).data
        r = mechcal.calibrate(trijoint, lined)
        args = (lined, r)
        kw = {"objectives": [("max_abs", 1.0), ("straightness", 1.0)], "select": "selection:straightness",
              "selection": data}
    else:
        args = (data, mechcal.calibrate(trijoint, data))
        kw = {"select": "validation:straightness", "validation": validation}
    with pytest.raises(UserError) as info:
        mechcal.modified_calibration(trijoint, *args, **kw, **SMALL)
    msg = str(info.value)
    assert "subspace.select" in msg and "straightness" in msg and "line" in msg, msg
