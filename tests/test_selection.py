"""Pose selection (mechcal.core.selection, mechcal.core.criteria) and ``mechcal design``.

The criteria of chosen sets are recomputed here from the whitened Jacobian
built from ``mech.jacobians`` (not through the engine), and compared with
exhaustive search and with random sets.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from _cli_util import assert_user_error, copy_example, snapshot

import mechcal
from mechcal.core.criteria import CRITERIA
from mechcal.core.observability import candidate_scale, candidates_from_targets, observability
from mechcal.core.selection import select, select_poses
from mechcal.errors import UserError
from mechcal.simulation import grid, random_targets

SIGMA = 0.002
SIGMA_XY = {"xV": SIGMA, "yV": SIGMA}
PLATE = ((-550, 550), (-450, 450))


def random_candidates(mech, n, seed):
    return candidates_from_targets(mech, random_targets(mech, n, *PLATE, np.random.default_rng(seed)))


def scaled_blocks(mech, cands, free, sigma=SIGMA, output_rows=slice(None)):
    """Whitened, column-scaled ``(n, m, p)`` from ``df/dd`` (explicit mechanism: f = v - g)."""
    _, Jd, _, _ = mech.derivatives(mech.nominal, cands.S, mech.forward(mech.nominal, cands.S))
    J = Jd[:, output_rows][:, :, free] / sigma
    norms = np.linalg.norm(J.reshape(-1, J.shape[2]), axis=0)
    return J / np.where(norms > 0, norms, 1.0)               # a column of zeros stays zero


def criterion(J, rows, name, A=None):
    """Larger is better; -inf for a singular set."""
    M = np.einsum("nkp,nkq->pq", J[list(rows)], J[list(rows)])
    lam = np.linalg.eigvalsh(M)
    if lam[0] <= 1e-13 * lam[-1]:
        return -np.inf
    if name == "task":
        return -np.trace(np.linalg.solve(M, A))
    return {"d_optimal": np.sum(np.log(lam)), "o3": lam[0], "o4": lam[0] / np.sqrt(lam[-1]),
            "condition": lam[0] / lam[-1]}[name]


@pytest.fixture(scope="module")
def task(trijoint):
    return candidates_from_targets(trijoint, grid(trijoint, (6, 5), (-500, 500), (-400, 400)))


# ----------------------------------------------------------------------------- optimality
@pytest.mark.parametrize("name", list(CRITERIA))
def test_matches_brute_force_on_tiny_problems(trijoint, task, name):
    """3 of 10 candidates, 5 free parameters: the exhaustive optimum of all 120 sets, for 6 sets."""
    mech = trijoint
    free = np.isin(mech.parameter_names, ("x1P2", "y1P2", "beta2", "l3", "l4"))
    _, Jd, _, Jv = mech.derivatives(mech.nominal, task.S, task.V)
    for seed in range(6):
        cands = random_candidates(mech, 10, seed)
        J = scaled_blocks(mech, cands, free)
        raw = mech.derivatives(mech.nominal, cands.S, cands.V).df_dd[:, :, free] / SIGMA
        D = 1.0 / np.linalg.norm(raw.reshape(-1, 5), axis=0)
        G = -Jd[:, :, free] * D                              # dV/dd = -df/dd (explicit), scaled
        A = np.einsum("nkp,nkq->pq", G, G) / task.n
        best = max(itertools.combinations(range(10), 3), key=lambda r: criterion(J, r, name, A))
        sel = select(mech, cands, 3, name, sigma=SIGMA_XY, free=free, task=task)
        np.testing.assert_allclose(criterion(J, sel.indices, name, A), criterion(J, best, name, A),
                                   rtol=1e-9, err_msg=f"seed {seed}")


def test_d_optimal_beats_random(trijoint):
    mech = trijoint
    cands = random_candidates(mech, 2000, 11)
    free = np.ones(10, bool)
    J = scaled_blocks(mech, cands, free)
    chosen, rows = select_poses(mech, cands, 20, "d_optimal", sigma=SIGMA_XY)
    assert chosen.n == 20 and np.array_equal(chosen.pose, cands.pose[rows])
    rng = np.random.default_rng(0)
    random_sets = [criterion(J, rng.choice(2000, 20, replace=False), "d_optimal") for _ in range(300)]
    mine = criterion(J, rows, "d_optimal")
    assert mine > max(random_sets)
    # and clearly: O1 = det(M)^(1/2p) is over 1.4 times the median random set's (1.6 here)
    assert np.exp((mine - np.median(random_sets)) / 20) > 1.4


def test_task_criterion_beats_random_on_the_task(trijoint, task):
    mech = trijoint
    cands = random_candidates(mech, 600, 12)
    sel = select(mech, cands, 20, "task", sigma=SIGMA_XY, task=task)
    D = candidate_scale(mech, cands, sigma=SIGMA_XY)
    mine = observability(mech, sel.chosen, sigma=SIGMA_XY, task=task, scale=D).task.rms
    np.testing.assert_allclose(sel.value, mine, rtol=1e-8)        # the reported value is the RMS, mm
    rng = np.random.default_rng(1)
    others = [observability(mech, cands.subset(rng.choice(600, 20, replace=False)), sigma=SIGMA_XY,
                            task=task).task.rms for _ in range(40)]
    assert mine < min(others)


@pytest.mark.parametrize("name", list(CRITERIA))
def test_exchange_never_makes_it_worse(trijoint, task, name):
    mech = trijoint
    cands = random_candidates(mech, 300, 13)
    sel = select(mech, cands, 14, name, sigma=SIGMA_XY, task=task)
    assert np.all(np.diff(sel.history) > 0) and len(sel.history) == sel.swaps + 1
    J = scaled_blocks(mech, cands, np.ones(10, bool))
    G = None
    if name == "task":
        _, Jd, _, _ = mech.derivatives(mech.nominal, task.S, task.V)
        raw = mech.derivatives(mech.nominal, cands.S, cands.V).df_dd / SIGMA
        G = -Jd / np.linalg.norm(raw.reshape(-1, 10), axis=0)
        G = np.einsum("nkp,nkq->pq", G, G) / task.n
    assert criterion(J, sel.indices, name, G) >= criterion(J, sel.greedy_indices, name, G)
    better = {"condition": np.less_equal, "task": np.less_equal}.get(name, np.greater_equal)
    assert better(sel.value, sel.greedy_value)
    assert len(set(sel.indices)) == 14 and sel.rank == 10


def test_deterministic_and_independent_of_the_candidates_order(trijoint):
    mech = trijoint
    cands = random_candidates(mech, 500, 14)
    perm = np.random.default_rng(3).permutation(500)
    for name in ("d_optimal", "o3"):
        a = select(mech, cands, 15, name, sigma=SIGMA_XY)
        b = select(mech, cands, 15, name, sigma=SIGMA_XY)
        c = select(mech, cands.subset(perm), 15, name, sigma=SIGMA_XY)
        assert np.array_equal(a.indices, b.indices)
        assert sorted(cands.pose[a.indices]) == sorted(cands.subset(perm).pose[c.indices])


@pytest.mark.slow
def test_self_calibration_selects_on_what_the_sensors_determine(plate):
    """The O54 encoder with xV, yV unmeasured: 6 of 11 combinations; chosen beats random on them."""
    mech = mechcal.load_mechanism("trijoint_900h", encoder="O54")
    T = random_targets(mech, 400, *PLATE, np.random.default_rng(15))
    cands = candidates_from_targets(mech, T, unmeasured=("xV", "yV"))
    sel = select(mech, cands, 12, "o3", sigma={"phi54": 5e-6})
    assert sel.rank == 6 and sel.n_parameters == 11 and sel.value > 0
    J = scaled_blocks(mech, cands, np.ones(11, bool), sigma=5e-6, output_rows=[2])

    def pseudo_o3(rows):
        return np.linalg.svd(J[rows].reshape(-1, 11), compute_uv=False)[5]     # the 6th

    np.testing.assert_allclose(pseudo_o3(sel.indices), sel.value, rtol=1e-6)
    rng = np.random.default_rng(4)
    assert pseudo_o3(sel.indices) > max(pseudo_o3(rng.choice(400, 12, replace=False)) for _ in range(100))


# ----------------------------------------------------------------------------- bad input (API)
def test_bad_input(trijoint, task):
    cands = random_candidates(trijoint, 50, 16)
    with pytest.raises(UserError, match=r"unknown criterion 'a_optimal' \(known: d_optimal, o3, o4, "
                                        r"condition, task\)"):
        select_poses(trijoint, cands, 10, "a_optimal")
    with pytest.raises(UserError, match="60 poses asked for, but there are only 50 candidates"):
        select_poses(trijoint, cands, 60)
    with pytest.raises(UserError, match="at least 1"):
        select_poses(trijoint, cands, 0)
    with pytest.raises(UserError, match="whole number"):
        select_poses(trijoint, cands, 2.5)
    with pytest.raises(UserError, match="choose at least 5 poses"):
        select_poses(trijoint, cands, 3)
    with pytest.raises(UserError, match="needs task poses"):
        select_poses(trijoint, cands, 10, "task")
    S = cands.S.copy()
    S[[3, 30]] = [[0.0, 5000.0], [5000.0, 0.0]]
    from dataclasses import replace

    with pytest.raises(UserError, match=r"2 candidate poses outside the workspace .* nominal design.*"
                                        r"poses 3, 30"):
        select_poses(trijoint, replace(cands, S=S), 10)


# ----------------------------------------------------------------------------- the command line
def test_cli_select_and_observability(cli, tmp_path, trijoint):
    d = copy_example(tmp_path / "ex")
    proc = cli("design", "select", "pipeline.yaml", "--count", "25", "--criterion", "o4", "-o", "chosen.csv",
               cwd=d)
    assert proc.returncode == 0, proc.stderr
    assert "Wrote chosen.csv (25 poses)" in proc.stdout and "O4" in proc.stdout
    chosen = mechcal.read_measurements(d / "chosen.csv", trijoint)
    data = mechcal.read_measurements(d / "calibration.csv", trijoint)
    _, rows = select_poses(trijoint, data, 25, "o4", sigma=SIGMA_XY)
    assert np.array_equal(chosen.pose, data.pose[rows])
    np.testing.assert_allclose(chosen.S, data.S[rows], rtol=1e-15)
    # the written outputs are the nominal machine's at the inputs (the commanded targets)
    np.testing.assert_allclose(chosen.V, trijoint.forward(trijoint.nominal, data.S[rows]), atol=1e-9)
    proc = cli("design", "observability", "pipeline.yaml", "--candidates", "chosen.csv", cwd=d)
    assert proc.returncode == 0, proc.stderr
    o4 = observability(trijoint, chosen, sigma=SIGMA_XY).scaled.o4
    line = next(x for x in proc.stdout.splitlines() if x.startswith("O4"))
    np.testing.assert_allclose(float(line.split()[-1]), o4, rtol=1e-5)
    assert "validation poses" in proc.stdout and "µm" in proc.stdout


def test_cli_select_from_random_targets(cli, tmp_path):
    """``--random N`` draws candidates where the design says it can (a regression: a mechanism without
    ``random_poses`` used to take the capability's default, None, for targets)."""
    d = copy_example(tmp_path / "ex")
    proc = cli("design", "select", "pipeline.yaml", "--random", "300", "--seed", "1", "--count", "12",
               "-o", "chosen.csv", cwd=d)
    assert proc.returncode == 0, proc.stderr
    # the Trijoint has no workspace sampler: the design's pin plate
    assert "random targets over the pin plate's rectangle" in proc.stdout, proc.stdout
    assert "Wrote chosen.csv (12 poses)" in proc.stdout, proc.stdout


@pytest.mark.parametrize("args, needles", [
    (("--criterion", "e_optimal", "--count", "10"), ["--criterion", "unknown criterion 'e_optimal'",
                                                    "d_optimal, o3, o4, condition, task"]),
    (("--count", "500"), ["--count", "500 poses asked for, but there are only 99 candidates"]),
    (("--count", "10", "--candidates", "targets.csv"), ["targets.csv", "outside the workspace",
                                                        "nominal design", "poses 1, 3"]),
])
def test_cli_bad_input(cli, tmp_path, args, needles):
    d = copy_example(tmp_path / "ex")
    (d / "targets.csv").write_text("# units: length=mm\nxV,yV\n0,0\n0,3000\n10,10\n-3000,0\n")
    before = snapshot(d)
    proc = cli("design", "select", "pipeline.yaml", *args, "-o", "chosen.csv", cwd=d)
    assert_user_error(proc, d, before, needles)
