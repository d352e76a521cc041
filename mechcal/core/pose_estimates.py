"""Self-calibration's unmeasured outputs in the problem: estimated per pose, and their uncertainty.

A mixin of :class:`~mechcal.core.problem.CalibrationProblem`: the pose-by-pose
estimates live in the solve's :class:`~mechcal.core.solve_state.SolveState`.
"""

from __future__ import annotations

import numpy as np

from ..errors import UserError
from .poses import output_covariance, project, solve_outputs
from .solve_state import SolveState


class PoseEstimates:
    """The problem's unmeasured outputs: estimates and standard errors (needs ``_chunks``, ``_sigma``)."""

    def estimate_outputs(self, d, sl, unknown, state: SolveState):
        """Solve the poses of ``sl`` for their unmeasured outputs at ``d`` (kept in ``state.outputs``)."""
        V = state.outputs[sl]
        if not state.estimated:
            V = V.copy()
            V[:, unknown] = self._start_outputs(d, self.data.S[sl])[:, unknown]
        state.outputs[sl] = solve_outputs(self.mechanism, d, self.data.S[sl], V, unknown,
                                          *self._sigma(), what=self.mechanism.name)
        return state.outputs[sl]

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
