"""Observability indices and the predicted positioning uncertainty (mechcal.core.observability).

Every index is checked against an independent computation: the whitened
Jacobian built here from ``mech.jacobians`` and sigma (a symmetric inverse
square root of each pose's constraint covariance, not the engine's Cholesky
factor; a Schur complement for unmeasured outputs, not variable projection),
its singular values by numpy's SVD, the indices by their definitions.
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import mechcal
from mechcal.core.data import from_arrays
from mechcal.core.identifiability import identifiable_subset
from mechcal.core.observability import (
    candidate_scale,
    candidates_from_targets,
    indices_of,
    observability,
    pose_jacobians,
)
from mechcal.core.problem import CalibrationProblem
from mechcal.errors import UserError
from mechcal.simulation import grid, random_targets

sys.path.insert(0, str(Path(__file__).parent))
from test_serial import make_arm  # noqa: E402

SIGMA_XY = {"xV": 0.002, "yV": 0.002}


# ----------------------------------------------------------------------------- independent reference
def whitened_jacobian(mech, d, S, V, sigma, free):
    """``J (n m, p_free)``: each pose's ``df/dd`` times ``cov_j^(-1/2)`` (symmetric root, by eigh)."""
    _, Jd, Js, Jv = mech.derivatives(d, S, V)
    sv = np.array([sigma.get(n, 1.0) for n in mech.output_names])
    ss = np.array([sigma.get(n, 0.0) for n in mech.input_names])
    cov = np.einsum("nik,k,njk->nij", Jv, sv**2, Jv) + np.einsum("nik,k,njk->nij", Js, ss**2, Js)
    lam, U = np.linalg.eigh(cov)
    W = np.einsum("nik,nk,njk->nij", U, 1.0 / np.sqrt(lam), U)
    return np.einsum("nij,njp->nip", W, Jd[:, :, free]).reshape(-1, int(np.sum(free)))


def reference_indices(J, rank=None):
    s = np.linalg.svd(J, compute_uv=False)
    p = s.size
    if rank is not None and rank < p:
        return {"C": np.inf, "O1": 0.0, "O2": 0.0, "O3": 0.0, "O4": 0.0, "O5": 0.0}, s
    return {"C": (s[0] / s[-1]) ** 2, "O1": np.prod(s ** (1.0 / p)), "O2": s[-1] / s[0], "O3": s[-1],
            "O4": s[-1] ** 2 / s[0], "O5": 1.0 / np.sum(1.0 / s)}, s


def assert_indices(ix, ref, s_ref, rtol):
    np.testing.assert_allclose(ix.singular_values, s_ref, rtol=rtol, atol=1e-12 * s_ref[0])
    got = ix.as_dict()
    for key, value in ref.items():
        if np.isinf(value):
            assert got[key] == np.inf, key
        else:
            np.testing.assert_allclose(got[key], value, rtol=rtol, err_msg=key)


def check_against_reference(mech, data, sigma, free_mask, V_full=None, rtol=1e-7, rank=None):
    obs = observability(mech, data, free=free_mask, sigma=sigma)
    V = data.V if V_full is None else V_full
    J = whitened_jacobian(mech, mech.nominal, data.S, V, sigma, free_mask)
    ref, s = reference_indices(J, rank)
    assert_indices(obs.own, ref, s, rtol)
    D = 1.0 / np.linalg.norm(J, axis=0)
    np.testing.assert_allclose(obs.scale, D, rtol=1e-10)
    ref_s, s_s = reference_indices(J * D, rank)
    assert_indices(obs.scaled, ref_s, s_s, rtol)
    return obs


# ----------------------------------------------------------------------------- the three mechanisms
def test_trijoint_plate_against_svd(trijoint, plate):
    data = candidates_from_targets(trijoint, plate)
    obs = check_against_reference(trijoint, data, SIGMA_XY, np.ones(10, bool))
    assert obs.own.rank == obs.scaled.rank == 10 and obs.n_equations == 198 and obs.weighted
    # the calibration on the same poses reports the same calibrability
    sim = mechcal.simulate(trijoint, plate, noise=0.002, machine_seed=3, seed=4)
    r = mechcal.calibrate(trijoint, sim.data, sigma=SIGMA_XY)
    np.testing.assert_allclose(obs.scaled.calibrability, r.calibrability["scaled"], rtol=0.05)


@pytest.fixture(scope="module")
def hexapod7(mechcal_cache_dir):
    return mechcal.load_mechanism("hexapod", legs=7)


HEX_SIGMA = {"x": 0.002, "y": 0.002, "z": 0.002, "phi_x": 5e-6, "phi_y": 5e-6, "phi_z": 5e-6,
             **{f"s{i}": 0.001 for i in range(1, 8)}}


def test_seven_leg_hexapod_implicit_against_svd(hexapod7):
    """Implicit constraints with input and output noise: each pose whitened by its own covariance."""
    mech = hexapod7
    data = candidates_from_targets(mech, mech.random_poses(80, 3))
    obs = check_against_reference(mech, data, HEX_SIGMA, np.ones(49, bool), rtol=1e-6)
    assert obs.scaled.rank == 49


def test_seven_leg_hexapod_self_calibration_against_schur_complement(hexapod7):
    """Unmeasured poses: the reduced normal matrix is the Schur complement of the joint one."""
    mech = hexapod7
    cands = candidates_from_targets(mech, mech.random_poses(60, 5), unmeasured=mech.output_names)
    sigma = {f"s{i}": 0.001 for i in range(1, 8)}
    obs = observability(mech, cands, sigma=sigma)
    V = mech.forward(mech.nominal, cands.S, mech.random_poses(60, 5))
    _, Jd, Js, Jv = mech.derivatives(mech.nominal, cands.S, V)
    w = 1.0 / np.sqrt(np.einsum("nik,nik->ni", Js, Js) * 0.001**2)    # leg readings: diagonal covariance
    A, B = Jd * w[:, :, None], Jv * w[:, :, None]
    # (I - B B⁺) A per pose: its Gram matrix is the Schur complement A'A - A'B (B'B)⁻¹ B'A (formed
    # as rows, not as the normal matrix, whose eigenvalues would lose half the digits)
    P = np.eye(7) - B @ np.linalg.pinv(B)
    s_ref = np.linalg.svd((P @ A).reshape(-1, 49), compute_uv=False)
    rank = obs.scaled.rank
    assert 36 <= rank < 49 and obs.n_equations == 60           # one equation per pose; a gauge
    np.testing.assert_allclose(obs.own.singular_values[:rank], s_ref[:rank], rtol=1e-6)
    assert obs.own.calibrability == np.inf and obs.own.o1 == 0.0 and obs.scaled.o3 == 0.0


def test_serial_arm_default_design(mechcal_cache_dir):
    """The UR10 with all 33 parameters is rank deficient (C = inf); its identifiable subset is not."""
    mech = make_arm()
    rng = np.random.default_rng(0)
    S = rng.uniform(-np.pi, np.pi, (60, 6))
    data = from_arrays(mech, S, mech.forward(mech.nominal, S))
    sigma = {"x": 0.01, "y": 0.01, "z": 0.02}
    everything = observability(mech, data, sigma=sigma)
    J = whitened_jacobian(mech, mech.nominal, data.S, data.V, sigma, np.ones(33, bool))
    s = np.linalg.svd(J / np.linalg.norm(J, axis=0), compute_uv=False)
    assert everything.scaled.rank == int(np.sum(s > 1e-10 * s[0])) < 33
    assert everything.scaled.calibrability == np.inf and everything.scaled.o1 == 0.0
    kept = identifiable_subset(mech, data, sigma=sigma).kept
    check_against_reference(mech, data, sigma, kept)


def test_trijoint_self_calibration_encoder(trijoint, plate):
    """Unmeasured xV, yV with the O54 encoder: one equation per pose, the encoder's row alone."""
    mech = mechcal.load_mechanism("trijoint_900h", encoder="O54")
    cands = candidates_from_targets(mech, np.column_stack([plate, np.full(len(plate), np.nan)]),
                                    unmeasured=("xV", "yV"))
    assert np.isnan(cands.V[:, :2]).all() and np.isfinite(cands.S).all()
    sigma = {"phi54": 5e-6}
    free = ~np.isin(mech.parameter_names, ("x1P5", "y1P5", "beta5", "x4V", "y4V"))  # gauge and unseen
    obs = observability(mech, cands, free=free, sigma=sigma)
    V = mech.forward(mech.nominal, cands.S)
    _, Jd, _, _ = mech.derivatives(mech.nominal, cands.S, V)
    J = Jd[:, 2, free] / 5e-6
    ref, s = reference_indices(J)
    assert_indices(obs.own, ref, s, 1e-7)
    assert obs.n_equations == 99 and obs.scaled.rank == 6
    assert observability(mech, cands, sigma=sigma).scaled.rank == 6       # all 11 free: rank 6


# ----------------------------------------------------------------------------- task uncertainty
def test_task_uncertainty_against_finite_differences(trijoint, plate):
    """``sqrt(trace(G C Gᵀ))`` per task pose, G by central differences of the forward kinematics."""
    mech = trijoint
    data = candidates_from_targets(mech, plate)
    task = candidates_from_targets(mech, grid(mech, (7, 6), (-500, 500), (-400, 400)))
    obs = observability(mech, data, sigma=SIGMA_XY, task=task)
    J = whitened_jacobian(mech, mech.nominal, data.S, data.V, SIGMA_XY, np.ones(10, bool))
    C = np.linalg.inv(J.T @ J)
    h = np.where(np.array(mech.parameter_kinds) == "length", 1e-3, 1e-6)
    d0 = mech.nominal
    G = np.stack([(mech.forward(d0 + e, task.S) - mech.forward(d0 - e, task.S)) / (2 * e[k])
                  for k, e in enumerate(np.diag(h))], axis=2)
    per = np.sqrt(np.einsum("nip,pq,niq->n", G, C, G))
    np.testing.assert_allclose(obs.task.per_pose, per, rtol=1e-6)
    np.testing.assert_allclose(obs.task.rms, np.sqrt(np.mean(per**2)), rtol=1e-6)
    assert obs.task.max == pytest.approx(per.max(), rel=1e-6) and obs.task.unit == "mm"
    assert 1e-5 < obs.task.rms < 0.002          # below the 2 µm probing noise: 99 pins average it


def test_rank_deficient_set_is_reported_not_raised(trijoint, plate):
    data = candidates_from_targets(trijoint, plate[[0, 50, 98]])       # 6 equations, 10 parameters
    task = candidates_from_targets(trijoint, plate[3:9])
    obs = observability(trijoint, data, sigma=SIGMA_XY, task=task)
    assert obs.scaled.rank <= 6 and not obs.scaled.full_rank
    for ix in (obs.own, obs.scaled):
        assert ix.calibrability == np.inf
        assert (ix.o1, ix.o2, ix.o3, ix.o4, ix.o5) == (0.0, 0.0, 0.0, 0.0, 0.0)
    assert obs.task.rms == obs.task.max == np.inf
    assert indices_of(np.array([2.0, 0.5]), 2).calibrability == 16.0
    assert indices_of(np.array([], float), 0).calibrability == np.inf


# ----------------------------------------------------------------------------- units
YAML_ARM = """\
name: planar_rr_{unit}
units: {{length: {unit}, angle: rad}}
parameters:
  x0: {{value: {x0}, kind: length}}
  y0: {{value: {y0}, kind: length}}
  l1: {{value: {l1}, kind: length}}
  l2: {{value: {l2}, kind: length}}
  t1: {{value: 0.05, kind: angle}}
  t2: {{value: -0.03, kind: angle}}
inputs: {{q1: angle, q2: angle}}
outputs: {{x: length, y: length}}
constraints:
  x: x - (x0 + l1*cos(q1 + t1) + l2*cos(q1 + q2 + t1 + t2))
  y: y - (y0 + l1*sin(q1 + t1) + l2*sin(q1 + q2 + t1 + t2))
forward:
  x: x0 + l1*cos(q1 + t1) + l2*cos(q1 + q2 + t1 + t2)
  y: y0 + l1*sin(q1 + t1) + l2*sin(q1 + q2 + t1 + t2)
"""


def planar_arm(tmp_path, unit):
    f = {"mm": 1.0, "m": 1e-3}[unit]
    path = tmp_path / f"arm_{unit}.yaml"
    path.write_text(YAML_ARM.format(unit=unit, x0=20.0 * f, y0=-10.0 * f, l1=400.0 * f, l2=300.0 * f))
    return mechcal.load_mechanism(symbolic=path)


def test_scaled_indices_do_not_depend_on_units(tmp_path):
    """The same arm in mm and in m: scaled indices equal, own-unit O1 ratios between pose sets equal."""
    mm, m = planar_arm(tmp_path, "mm"), planar_arm(tmp_path, "m")
    rng = np.random.default_rng(2)
    Q = rng.uniform([-1.5, 0.3], [1.5, 2.5], (200, 2))
    sets = {}
    for mech, sig in ((mm, 0.002), (m, 2e-6)):
        data = from_arrays(mech, Q, mech.forward(mech.nominal, Q))
        sigma = {"x": sig, "y": sig}
        D = candidate_scale(mech, data, sigma=sigma)
        sets[mech.length_unit] = [observability(mech, data.subset(rows), sigma=sigma, scale=D)
                                  for rows in (np.arange(0, 200, 7), np.arange(3, 200, 11))]
    a, b = sets["mm"], sets["m"]
    for oa, ob in zip(a, b):
        for key in ("C", "O1", "O2", "O3", "O4", "O5"):
            np.testing.assert_allclose(oa.scaled.as_dict()[key], ob.scaled.as_dict()[key], rtol=1e-8)
    ratio_mm, ratio_m = a[0].own.o1 / a[1].own.o1, b[0].own.o1 / b[1].own.o1
    np.testing.assert_allclose(ratio_mm, ratio_m, rtol=1e-8)
    np.testing.assert_allclose(a[0].scaled.o1 / a[1].scaled.o1, ratio_mm, rtol=1e-8)
    # ... while the own-unit indices themselves change with the units (so the test can fail)
    assert not np.isclose(a[0].own.o1, b[0].own.o1, rtol=1e-3)
    assert not np.isclose(a[0].own.calibrability, b[0].own.calibrability, rtol=1e-3)


# ----------------------------------------------------------------------------- candidates, checks
def test_candidates_from_targets_and_pose_jacobians(trijoint):
    T = random_targets(trijoint, 300, (-550, 550), (-450, 450), np.random.default_rng(1))
    c = candidates_from_targets(trijoint, T, pose=np.arange(300) + 1000)
    np.testing.assert_allclose(trijoint.forward(trijoint.nominal, c.S), T, atol=1e-9)
    assert c.pose[0] == 1000 and c.length_unit == "mm"
    problem = CalibrationProblem(trijoint, c, np.ones(10, bool), SIGMA_XY)
    blocks = pose_jacobians(problem, trijoint.nominal)
    R = problem.linearize(trijoint.nominal).R
    np.testing.assert_allclose(np.linalg.svd(blocks.reshape(-1, 10), compute_uv=False),
                               np.linalg.svd(R, compute_uv=False), rtol=1e-9)


def test_bad_input(trijoint, plate):
    with pytest.raises(UserError, match=r"2 candidate target\(s\) outside the workspace .* nominal design.*"
                                        r"poses 11, 13"):
        candidates_from_targets(trijoint, [[0, 0], [0, 3000], [5, 5], [-3000, 0]], pose=[10, 11, 12, 13])
    with pytest.raises(UserError, match="not finite"):
        candidates_from_targets(trijoint, [[0, np.nan]])
    with pytest.raises(UserError, match=r"expected shape \(n, 2\)"):
        candidates_from_targets(trijoint, np.zeros((3, 3)))
    data = candidates_from_targets(trijoint, plate)
    with pytest.raises(UserError, match="positive finite column scales"):
        observability(trijoint, data, scale=np.ones(3))
    with pytest.raises(UserError, match="expected Measurements"):
        observability(trijoint, plate)
    with pytest.raises(UserError, match="unknown parameter"):
        observability(trijoint, data, fixed=["l5"])
    bad = replace(data, S=data.S.copy())
    bad.S[[4, 7]] = [[5000.0, -3000.0], [0.0, 4000.0]]
    with pytest.raises(UserError, match=r"2 poses outside the workspace .* poses 4, 7"):
        observability(trijoint, bad)
