"""Pose selection: choose ``k`` of ``n_c`` candidate poses that maximise an observability criterion.

The information of a set of poses is ``M = Σ_j J_jᵀ J_j`` with ``J_j`` the
whitened, column-scaled Jacobian rows of pose ``j`` at the nominal design
(:func:`mechcal.core.observability.pose_jacobians`: weights, implicit
constraints and unmeasured outputs as in the calibration; the column scale is
the full candidate set's, so that the criterion of a subset does not depend on
the subset).  The criteria, each a function of ``M``:

=============  ==============================================  ===================
criterion      maximises                                       reported value
=============  ==============================================  ===================
``d_optimal``  ``log det M`` (the volume of the information)   ``O1 = det(M)^(1/2r)``
``o3``         ``λ_min(M)``                                    ``O3 = sqrt(λ_min)``
``o4``         ``λ_min / sqrt(λ_max)``                         ``O4``
``condition``  ``λ_min / λ_max`` (minimises ``C``)             ``C = λ_max / λ_min``
``task``       ``-trace(A M⁻¹)``, ``A = mean_t G_tᵀ G_t``       RMS task uncertainty
=============  ==============================================  ===================

``task`` minimises the RMS over the task poses of the predicted positioning
uncertainty (length outputs, the mechanism's length unit; I-optimality).

The search, on per-pose blocks ``J_j (n_c, m, p)`` (:func:`select_indices`):

0. **Reduction.**  Directions no candidate determines (a structural null space:
   the gauge of a self-calibration, a redundancy of the model) would make every
   subset singular and every criterion but ``d_optimal`` a tie.  So the blocks
   are first expressed in the basis of the ``r`` combinations the full candidate
   set determines (right singular vectors of its stacked rows; rank decided as
   the solver does), unchanged when that is all ``p``; the criteria are those of
   the reduced ``M`` (``r x r``).
1. **Greedy forward selection** from the empty set: each step adds the
   candidate that improves the criterion most, evaluated for all candidates at
   once (:mod:`mechcal.core.criteria`: closed-form updates for ``d_optimal``
   and ``task``, bounded batched eigenvalues for the others).  While fewer than
   ``r`` directions are covered ``M`` is singular, so it carries a ridge ``ε I``
   throughout, ``ε = RIDGE · trace(M_all) / (r n_c)``: a millionth of one
   candidate's average information per direction, too small to change the
   criterion of a full-rank set noticeably, large enough to keep ``M``
   invertible (the values reported are computed without it).  While the set is
   still singular the eigenvalue criteria cannot tell candidates apart (every
   ``λ_min`` is the ridge), so those first steps take the ``d_optimal`` gain.
2. **Exchange** (modified Fedorov, after Cook and Nachtsheim): for each position
   of the set in turn, the best candidate to put there instead, from the
   criterion of ``M - M_i + M_j`` for every ``j`` at once; the swap is made if it
   improves the criterion by more than ``TOLERANCE`` (relative).  Passes repeat
   until one makes no swap (at most ``MAX_PASSES``).  Each swap strictly
   improves the criterion, so the exchange never makes the set worse than the
   greedy one.

Deterministic: ties go to the candidate of the lowest index; nothing is random.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..errors import UserError
from .accuracy import output_sensitivities
from .common import column_scale, svd_of
from .criteria import CRITERIA, DOptimal, objective_for
from .data import Measurements
from .observability import (
    MAX_TASK_POSES,
    check_workspace,
    checked_measurements,
    design_problem,
    design_values,
    full_outputs,
    pose_jacobians,
)
from .parameters import resolve_free
from .rank import decide_rank
from .solver import SolverOptions

__all__ = ["CRITERIA", "Selection", "select", "select_poses", "select_indices", "criterion_value",
           "check_criterion"]

#: The most candidates one selection takes (memory grows with n_c m r).
MAX_CANDIDATES = 200_000
#: Singular values below this times the largest are zero (the solver's default).
RCOND = SolverOptions.rcond
#: The ridge, relative to one candidate's mean information per direction (see the module docstring).
RIDGE = 1e-6
#: A swap must improve the criterion by more than this, relative (and absolute, near zero).
TOLERANCE = 1e-10
#: Exchange passes at most (each pass that swaps strictly improves the criterion).
MAX_PASSES = 100


@dataclass(frozen=True)
class Selection:
    """The chosen poses and how they were found.

    Attributes
    ----------
    indices : ndarray of int (k,)
        Rows of the candidates chosen, ascending.
    chosen : Measurements or None
        Those rows of the candidates (None from :func:`select_indices`).
    criterion : str
    value : float
        The criterion of the chosen set, without the ridge (O1, O3, O4, C or the RMS
        task uncertainty, scaled and reduced to the ``rank`` determined combinations).
    greedy_indices : ndarray of int (k,)
        The greedy selection, before the exchange.
    greedy_value : float
    history : ndarray
        The objective (with the ridge; maximised) after the greedy step and after each swap.
    swaps, passes : int
        Exchanges made; passes of the exchange.
    rank : int
        Combinations the full candidate set determines (``r``).
    n_parameters : int
        Free parameters.
    """

    indices: np.ndarray
    chosen: Measurements | None
    criterion: str
    value: float
    greedy_indices: np.ndarray
    greedy_value: float
    history: np.ndarray
    swaps: int
    passes: int
    rank: int
    n_parameters: int


def _triangular(A, rows=4096):
    """``R`` of ``A = QR``, a few thousand rows at a time (bounded work space)."""
    R = np.zeros((0, A.shape[1]))
    for a in range(0, A.shape[0], rows):
        R = np.linalg.qr(np.vstack([R, A[a:a + rows]]), mode="r")
    return R


def reduce_blocks(blocks):
    """The blocks in the basis of the combinations the candidates determine, and that rank."""
    # The SVD of the stacked rows' triangular factor, not eigh of M: that would square the
    # condition and lift exact null directions to 1e-8 of the largest singular value.
    R = _triangular(blocks.reshape(-1, blocks.shape[2]))
    _, sig, Vt = svd_of(R)
    r = decide_rank(sig, RCOND).rank
    if r == blocks.shape[2]:
        return blocks, np.eye(r), r, float(sig @ sig)
    B = Vt[:r].T
    return blocks @ B, B, r, float(sig[:r] @ sig[:r])


def criterion_value(criterion, blocks, rows, A=None) -> float:
    """The reported criterion of the poses ``rows`` of ``blocks`` (no ridge): O1, O3, O4, C or the
    RMS task uncertainty; 0 (or inf) for a set of lower rank than the blocks' columns.

    From the singular values ``σ`` and right singular vectors ``v`` of the stacked rows (not
    the eigenvalues of ``M``, which would square the condition): ``λ = σ²`` and
    ``trace(A M⁻¹) = Σ_k v_kᵀ A v_k / σ_k²``.
    """
    R = _triangular(blocks[rows].reshape(-1, blocks.shape[2]))
    _, sig, Vt = svd_of(R)
    p = blocks.shape[2]
    if sig.size < p or p == 0 or decide_rank(sig, RCOND).rank < p:
        return float("inf") if criterion in ("condition", "task") else 0.0
    top, low = float(sig[0]), float(sig[-1])
    if criterion == "d_optimal":
        return float(np.exp(np.log(sig).mean()))
    if criterion == "o3":
        return low
    if criterion == "o4":
        return low * low / top
    if criterion == "condition":
        return (top / low) ** 2
    return float(np.sqrt(np.sum(np.einsum("kr,rs,ks->k", Vt, A, Vt) / sig**2)))


def select_indices(blocks, count, criterion="d_optimal", A=None, reduction=None) -> Selection:
    """Greedy selection and exchange on per-pose blocks ``(n_c, m, p)`` (whitened, scaled).

    ``A (p, p)``: for ``task``, ``mean_t G_tᵀ G_t`` of the task poses (same coordinates);
    ``reduction``: :func:`reduce_blocks` of ``blocks``, if the caller has it.
    The numbers of the module docstring; no argument checks (see :func:`select`).
    """
    blocks = np.asarray(blocks, dtype=float)
    n, m, p = blocks.shape
    reduced, B, r, trace = reduce_blocks(blocks) if reduction is None else reduction
    A_r = None if A is None else B.T @ A @ B
    objective = objective_for(criterion, reduced, A_r)
    eps = RIDGE * trace / (r * n) if trace > 0 else RIDGE
    M = eps * np.eye(r)
    chosen = []
    free = np.ones(n, bool)
    # While the set is singular every candidate leaves λ_min at the ridge: the eigenvalue
    # criteria cannot tell them apart, so those first steps take the D-optimal gain.
    spectral = criterion in ("o3", "o4", "condition")
    start = DOptimal(reduced) if spectral else objective
    for _ in range(count):
        singular = spectral and np.linalg.eigvalsh(M)[0] < 2.0 * eps
        j, _ = (start if singular else objective).best(M, free)
        chosen.append(j)
        free[j] = False
        M = M + reduced[j].T @ reduced[j]
        objective.moved(M, added=j)
    objective.moved(M)
    greedy = np.array(sorted(chosen))
    current = objective.of(M)
    history = [current]
    swaps = passes = 0
    swapped = True
    while swapped and passes < MAX_PASSES:
        passes += 1
        swapped = False
        for pos in range(count):
            i = chosen[pos]
            j, value = objective.best_swap(M, i, free)
            if value > current + TOLERANCE * max(1.0, abs(current)):
                chosen[pos] = j
                free[i], free[j] = True, False
                M = M - reduced[i].T @ reduced[i] + reduced[j].T @ reduced[j]
                objective.moved(M)
                current = objective.of(M)
                history.append(current)
                swaps += 1
                swapped = True
    indices = np.array(sorted(chosen))
    return Selection(indices, None, criterion, criterion_value(criterion, reduced, indices, A_r), greedy,
                     criterion_value(criterion, reduced, greedy, A_r), np.array(history), swaps, passes,
                     r, p)


def _check_count(count, n) -> int:
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)):
        raise UserError(f"expected a whole number of poses, got {count!r}", key="count")
    if count < 1:
        raise UserError(f"must be at least 1, got {count}", key="count")
    if count > n:
        raise UserError(f"{count} poses asked for, but there are only {n} candidates", key="count")
    return int(count)


def check_criterion(criterion) -> str:
    if criterion not in CRITERIA:
        raise UserError(f"unknown criterion {criterion!r} (known: {', '.join(CRITERIA)})",
                        key="criterion")
    return criterion


def select(mechanism, candidates, count, criterion="d_optimal", *, sigma=None, free=None, fixed=None,
           task=None, d=None) -> Selection:
    """Choose ``count`` of the candidate poses that maximise ``criterion`` (checked; details kept).

    Parameters are those of :func:`select_poses`; returns a :class:`Selection`
    with ``chosen`` set.
    """
    criterion = check_criterion(criterion)
    cands = checked_measurements(candidates, "candidates")
    if cands.n > MAX_CANDIDATES:
        raise UserError(f"{cands.n} candidates; at most {MAX_CANDIDATES}", cands.source, key="candidates")
    count = _check_count(count, cands.n)
    if criterion == "task" and task is None:
        raise UserError("the criterion 'task' needs task poses (task=...)", key="task")
    d = design_values(mechanism, d)
    mask = resolve_free(mechanism, free, fixed)
    check_workspace(mechanism, d, cands, "candidate poses")
    problem = design_problem(mechanism, cands, mask, sigma)
    blocks = pose_jacobians(problem, d)
    scale = column_scale(blocks.reshape(-1, blocks.shape[2]))   # the full candidate set's
    blocks = blocks * scale
    A = None
    if criterion == "task":
        task = checked_measurements(task, "task")
        if task.n > MAX_TASK_POSES:
            raise UserError(f"{task.n} task poses; at most {MAX_TASK_POSES}", task.source, key="task")
        check_workspace(mechanism, d, task, "task poses")
        G = output_sensitivities(mechanism, d, task.S, full_outputs(mechanism, d, task), mask) * scale
        A = np.einsum("nkp,nkq->pq", G, G) / task.n
    per_pose = np.count_nonzero(np.abs(blocks).sum(axis=2) > 0, axis=1)
    most = int(np.sort(per_pose)[::-1][:count].sum())
    reduction = reduce_blocks(blocks)
    reduced_rank = reduction[2]
    if most < reduced_rank:
        raise UserError(f"{count} poses give at most {most} equations, but the candidates determine "
                        f"{reduced_rank} parameter combinations: choose at least "
                        f"{-(-reduced_rank // max(int(per_pose.max()), 1))} poses", key="count")
    sel = select_indices(blocks, count, criterion, A, reduction)
    return replace(sel, chosen=cands.subset(sel.indices))


def select_poses(mechanism, candidates, count, criterion="d_optimal", sigma=None, free=None, fixed=None,
                 task=None):
    """Choose ``count`` candidate poses that maximise an observability criterion.

    Parameters
    ----------
    mechanism : Mechanism
    candidates : Measurements
        The candidate poses at the nominal design (e.g.
        :func:`mechcal.core.observability.candidates_from_targets`, or a data set).
    count : int
        How many to choose (1 ... number of candidates).
    criterion : {'d_optimal', 'o3', 'o4', 'condition', 'task'}
        What to maximise (:data:`CRITERIA`; the module docstring).
    sigma : dict, optional
        Standard deviation per channel, in the candidates' units (default unit weights).
    free, fixed : optional
        The free parameters, as for :func:`mechcal.calibrate`.
    task : Measurements, optional
        Task poses: required for ``criterion='task'`` (and used by it only).

    Returns
    -------
    chosen : Measurements
        The chosen rows of ``candidates``, in their order.
    indices : ndarray of int
        Their rows.

    Raises
    ------
    UserError
        An unknown criterion (listing the known ones), a count below 1 or above
        the number of candidates (or too small to determine the parameters),
        candidates outside the workspace at the nominal design (naming them).
    """
    sel = select(mechanism, candidates, count, criterion, sigma=sigma, free=free, fixed=fixed, task=task)
    return sel.chosen, sel.indices

