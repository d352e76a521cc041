"""Self-calibration's unmeasured outputs in the problem: estimated per pose, and their uncertainty.

A mixin of :class:`~mechcal.core.problem.CalibrationProblem`: the pose-by-pose
estimates live in the solve's :class:`~mechcal.core.solve_state.SolveState`.
"""

from __future__ import annotations

import numpy as np

from ..errors import UserError
from .pose_prediction import PosePrediction
from .poses import output_covariance, project, solve_outputs
from .solve_state import SolveState


class PoseEstimates:
    """The problem's unmeasured outputs: estimates and standard errors (needs ``_chunks``, ``_sigma``)."""

    def estimate_outputs(self, d, sl, unknown, state: SolveState, jacobians=False):
        """Solve the poses of ``sl`` for their unmeasured outputs at ``d`` (kept in ``state.outputs``).

        Starts from the last estimates, moved by the first-order prediction of the last
        linearisation (:meth:`_predicted`) where it left one.  With ``jacobians`` returns
        ``(V, (f, df/dd, df/dS, df/dV))`` at the solved poses
        (:func:`~mechcal.core.poses.solve_outputs`).
        """
        V = state.outputs[sl]
        warm = False
        if not state.estimated:
            V = V.copy()
            V[:, unknown] = self._start_outputs(d, self.data.S[sl])[:, unknown]
        else:
            V, warm = self._predicted(d, sl, unknown, state, V)
        out = solve_outputs(self.mechanism, d, self.data.S[sl], V, unknown, *self._sigma(),
                            what=self.mechanism.name, jacobians=jacobians, warm=warm)
        V, kept = out if jacobians else (out, None)
        state.outputs[sl] = V
        return (state.outputs[sl], kept) if jacobians else state.outputs[sl]

    def _predicted(self, d, sl, unknown, state, V):
        """``(start values, predicted)``: the last estimates moved by the last linearisation's
        prediction (:class:`~mechcal.core.pose_prediction.PosePrediction`), used once; a pose whose
        constraints or predicted start are non-finite or outside the domain keeps its last estimate."""
        prediction = state.predictions.pop(sl.start, None)
        if prediction is None:
            return V, False
        S = self.data.S[sl]
        V = V.copy()
        if np.array_equal(prediction.d, np.asarray(d, dtype=float)):
            return V, True
        start = V.copy()
        with np.errstate(all="ignore"):
            f, outside = self.mechanism.evaluate_f(d, S, V)
            V[:, unknown] += prediction.shift(f)
            f2, outside2 = self.mechanism.evaluate_f(d, S, V)
        bad = ~np.isfinite(f).all(axis=1) | ~np.isfinite(f2).all(axis=1) | ~np.isfinite(V).all(axis=1)
        for o in (outside, outside2):
            if o is not None:
                bad |= o
        V[bad] = start[bad]
        return V, True

    def whitened_poses(self, d, sl, unknown, state: SolveState):
        """``(raw f, reduced whitened residuals, Jacobian)`` of the poses ``sl`` with unmeasured outputs
        at ``d`` (solved, then projected: :func:`~mechcal.core.poses.project`); keeps the next
        solve's first-order prediction in ``state``."""
        mech = self.mechanism
        V, (f, Jd, Js, Jv) = self.estimate_outputs(d, sl, unknown, state, jacobians=True)
        mech.raise_domain(mech.poses_outside(f, mech.outside_domain(d, self.data.S[sl], V)))
        r, J, kept = project(f, Jd, Js, Jv, unknown, *self._sigma(), what=mech.name, prediction=True)
        state.predictions[sl.start] = PosePrediction(d, *kept)
        return f, r, J

    def _start_outputs(self, d, S):
        mech = self.mechanism
        V = mech.forward_kinematics(d, S)
        if V is None:
            V = mech.initial_outputs(d, S)
        if V is None:
            raise UserError(f"{mech.name} has neither forward kinematics nor initial outputs: "
                            f"its unmeasured outputs have no start values")
        return np.asarray(V, dtype=float)

    def output_estimates(self, d, cov_free, s2, state: SolveState | None = None):
        """``(V, std_error)`` ``(n, q)`` of the unmeasured outputs at ``d`` (NaN where measured).

        ``cov_free``: the covariance of the free parameters; ``s2`` the residual variance.
        """
        state = self.new_state() if state is None else state
        V = np.full(self.data.V.shape, np.nan)
        se = np.full(self.data.V.shape, np.nan)
        mech = self.mechanism
        free = self.free
        for sl, unknown in self._chunks():
            if not len(unknown):
                continue
            Vs = self.estimate_outputs(d, sl, unknown, state)
            f, Jd, Js, Jv = mech.evaluate(d, self.data.S[sl], Vs)
            _, _, (Aw, Jw, _) = project(f, Jd, Js, Jv, unknown, *self._sigma(), what=mech.name,
                                        whitened=True)
            cov = output_covariance(Aw, Jw, free, cov_free, s2)
            V[sl, unknown] = Vs[:, unknown]
            se[sl, unknown] = np.sqrt(np.maximum(np.diagonal(cov, axis1=1, axis2=2), 0.0))
        return V, se
