"""The per-solve state: what changes while one solve runs (the problem itself never does)."""

from __future__ import annotations


class SolveState:
    """What changes while one solve runs; the problem itself never does.

    Attributes
    ----------
    outputs : ndarray (n, q)
        Every pose's outputs: measured, or the current estimates of the
        unmeasured ones (self-calibration: each linearisation solves the poses
        from the last estimates).
    damping : Damping or None
        The solver's step control (:mod:`mechcal.core.step_control`), kept
        across the robust loss's passes.
    """

    def __init__(self, problem):
        V = problem.data.V
        self.outputs = V.copy() if problem.self_calibration else V
        self.estimated = False
        self.damping = None
        self.residuals = None     # (d bytes, raw residuals) of the last linearisation
        self.white = None         # (d bytes, whitened residuals, pose weights)
        #: (d bytes, raw df/dd (n, m, p) of every pose) of the last linearisation where it has them in
        #: one piece (every output measured, no more than accuracy.MAX_POSES poses): the predicted
        #: accuracy at the solution then evaluates only df/dv.
        self.jacobian = None
