"""mechcal's built-in error norms (objectives of the weak-subspace optimisation).

Each objective maps the computed errors of a population of candidate
calibrations, ``E`` of shape ``(P, n, q)`` (measured minus computed, in the
data's length unit), to ``(P,)`` values in the same unit, in a few numpy
calls (no Python loop over candidates or poses).

===============  ==========================================================
``mean_abs``     ``sum_j sum_q |e_jq| / n``: the paper's
                 ``sum_j (|dx_j| + |dy_j|) / n``.  Divided by the number of
                 poses n only, so a constant error c gives ``q |c|``.
``max_abs``      ``max_j max_q |e_jq|``: the paper's
                 ``max_j max(|dx_j|, |dy_j|)``.
``rms``          ``sqrt(mean_jq e_jq^2)``.
``percentile``   The p-th percentile (option ``p``, default 95, in (0, 100])
                 of ``|e_jq|`` over all poses and outputs, with numpy's
                 default (linear) interpolation.
``straightness`` What a straightness test along the commanded lines reports:
                 the largest deviation of the errors across a line from
                 their best-fit (least-squares) reference line, max over the
                 lines.  Needs line labels.
===============  ==========================================================

Straightness in detail.  The poses with the same non-empty label lie on one
commanded straight line (at least 3 of them); ``positions`` are the measured
outputs, nearly on it.  For each line, the direction ``u`` is the principal
direction of the centred positions (SVD) and ``t_j = (x_j - mean) . u`` the
position along the line.  The errors' components across the line are their
coordinates in an orthonormal basis ``N`` (q x (q-1)) of the complement of
``u``; for q = 2 that is ``e . n`` with ``n`` perpendicular to ``u``.  Each
coordinate is detrended against the line (its least-squares fit ``a + b t``
removed, i.e. ``H = I - A (A^T A)^-1 A^T`` with ``A = [1, t]``), so the
line's offset and tilt do not count, and the straightness of the line is
``max_j |H e_perp|_j`` (for q > 2 the Euclidean norm of the detrended
across-line vector of each pose; it does not depend on the choice of ``N``).
The error component along the line (a positioning error) does not count.
Poses labelled ``""`` are on no line and are ignored.
"""

from __future__ import annotations

import numbers

import numpy as np

from ..errors import UserError
from ..hookspecs import hookimpl
from ..stages.subspace.objective import Objective

__all__ = ["MeanAbs", "MaxAbs", "Rms", "Percentile", "Straightness", "mechcal_register"]

#: A line whose spread across it exceeds this fraction of its spread along it is not a line.
MAX_CROSS_SPREAD = 0.1


def _require_poses(objective: Objective, positions) -> int:
    n = positions.shape[0]
    if n == 0:
        raise UserError(f"objective {objective.name!r}: the data has no poses")
    return n


class MeanAbs(Objective):
    """``sum_j sum_q |e_jq| / n``: the paper's ``sum_j (|dx_j| + |dy_j|) / n``."""

    name = "mean_abs"
    description = "sum over poses of the absolute errors of all outputs, divided by the number of poses"

    def _prepare(self, positions, lines):
        n = _require_poses(self, positions)
        return lambda E: np.abs(E).sum(axis=(1, 2)) / n


class MaxAbs(Objective):
    """``max_j max_q |e_jq|``: the largest absolute error of any output at any pose."""

    name = "max_abs"
    description = "largest absolute error over all poses and outputs"

    def _prepare(self, positions, lines):
        _require_poses(self, positions)
        return lambda E: np.abs(E).max(axis=(1, 2))


class Rms(Objective):
    """``sqrt(mean_jq e_jq^2)``: root mean square over all poses and outputs."""

    name = "rms"
    description = "root mean square of the errors over all poses and outputs"

    def _prepare(self, positions, lines):
        _require_poses(self, positions)
        return lambda E: np.sqrt(np.mean(np.square(E), axis=(1, 2)))


class Percentile(Objective):
    """The ``p``-th percentile of ``|e_jq|`` over all poses and outputs (linear interpolation).

    Options
    -------
    p : float, default 95
        In (0, 100]; ``p=100`` is ``max_abs``, ``p=50`` the median absolute error.
    """

    name = "percentile"
    description = "p-th percentile of the absolute errors over all poses and outputs (option p, default 95)"
    options = {"p": 95}

    def _check_settings(self) -> None:
        p = self.settings["p"]
        if isinstance(p, bool) or not isinstance(p, numbers.Real) or not 0 < p <= 100:
            raise UserError(f"objective {self.name!r}: option 'p' must be a number in (0, 100], got {p!r}")

    def _prepare(self, positions, lines):
        _require_poses(self, positions)
        p = float(self.settings["p"])
        return lambda E: np.percentile(np.abs(E).reshape(E.shape[0], -1), p, axis=1)


class _LineFit:
    """The precomputed geometry of the lines: which poses, positions along, bases across.

    The poses on lines are gathered line by line (``idx``), so each line is a
    contiguous segment starting at ``starts``; the least-squares detrending
    ``H c`` of a segment is ``c - mean(c) - t (t . c) / (t . t)`` with ``t``
    centred (the projector onto ``span(1, t)`` in an orthogonal basis), done
    for all lines at once with ``np.add.reduceat``.
    """

    def __init__(self, name: str, positions: np.ndarray, lines):
        n, q = positions.shape
        if q < 2:
            raise UserError(f"objective {name!r} needs at least 2 output channels "
                            f"(a line has no across direction in {q})")
        labels = ["" if lab is None else str(lab) for lab in np.asarray(lines, dtype=object).ravel()]
        if len(labels) != n:
            raise UserError(f"objective {name!r}: {len(labels)} line labels for {n} poses")
        groups: dict[str, list[int]] = {}
        for j, lab in enumerate(labels):
            if lab != "":
                groups.setdefault(lab, []).append(j)
        idx, t_all, bases = [], [], []
        for lab, rows in groups.items():
            if len(rows) < 3:
                raise UserError(f"objective {name!r}: line {lab!r} has {len(rows)} pose(s); "
                                f"a straightness test needs at least 3")
            X = positions[rows]
            Xc = X - X.mean(axis=0)
            _, s, Vt = np.linalg.svd(Xc, full_matrices=True)
            scale = np.abs(X).max()
            if s[0] == 0 or s[0] <= 1e-12 * np.sqrt(len(rows)) * scale:
                raise UserError(f"objective {name!r}: line {lab!r}: its {len(rows)} poses are all "
                                f"at the same position")
            if len(s) > 1 and s[1] > MAX_CROSS_SPREAD * s[0]:
                raise UserError(f"objective {name!r}: line {lab!r}: its {len(rows)} poses do not lie "
                                f"on a straight line (spread across it {100 * s[1] / s[0]:.0f}% of the "
                                f"spread along it)")
            t = Xc @ Vt[0]
            t -= t.mean()
            idx.extend(rows)
            t_all.append(t)
            bases.append(np.broadcast_to(Vt[1:].T, (len(rows), q, q - 1)))
        self.labels = tuple(groups)
        counts = np.array([len(rows) for rows in groups.values()])
        self.idx = np.array(idx, dtype=np.intp)
        self.starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.intp)
        self.counts = counts.astype(float)
        self.group = np.repeat(np.arange(len(counts)), counts)
        self.t = np.concatenate(t_all)
        self.tt = np.add.reduceat(self.t ** 2, self.starts)
        self.N = np.concatenate(bases)  # (M, q, q-1): basis across the line of each pose

    def deviations(self, E: np.ndarray) -> np.ndarray:
        """``(P, M)``: each line pose's across-line deviation from its line's best-fit line."""
        C = np.einsum("pmq,mqk->pmk", E[:, self.idx], self.N)
        mean = np.add.reduceat(C, self.starts, axis=1) / self.counts[:, None]
        slope = np.add.reduceat(C * self.t[:, None], self.starts, axis=1) / self.tt[:, None]
        R = C - mean[:, self.group] - self.t[:, None] * slope[:, self.group]
        return np.abs(R[..., 0]) if R.shape[2] == 1 else np.linalg.norm(R, axis=2)

    def per_line(self, E: np.ndarray) -> np.ndarray:
        """``(P, L)``: the straightness of each line (in the order of ``labels``)."""
        return np.maximum.reduceat(self.deviations(E), self.starts, axis=1)


class Straightness(Objective):
    """Largest deviation across a commanded line from its best-fit line, max over the lines.

    See the module docstring for the definition (direction by SVD of the
    measured positions, across-line component, least-squares detrending).
    """

    name = "straightness"
    description = ("largest deviation of the errors across a line from its best-fit line, "
                   "max over the lines (needs line labels)")
    needs_lines = True

    def _prepare(self, positions, lines):
        _require_poses(self, positions)
        fit = _LineFit(self.name, positions, lines)
        return lambda E: fit.deviations(E).max(axis=1)

    def per_line(self, E, positions, lines):
        """The straightness of each line: ``(labels, values (P, L))``, labels in order of appearance."""
        E = np.asarray(E, dtype=float)
        positions = np.asarray(positions, dtype=float)
        self.prepare(positions, lines)  # the checks of the contract
        fit = _LineFit(self.name, positions, lines)
        if E.ndim != 3 or E.shape[1:] != positions.shape:
            raise ValueError(f"errors: expected shape (P, {positions.shape[0]}, {positions.shape[1]}), "
                             f"got {E.shape}")
        return fit.labels, fit.per_line(E)


@hookimpl
def mechcal_register(registry):
    for cls in (MeanAbs, MaxAbs, Rms, Percentile, Straightness):
        registry.add_objective(cls)
