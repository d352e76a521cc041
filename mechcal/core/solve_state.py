"""The per-solve state: what changes while one solve runs (the problem itself never does)."""

from __future__ import annotations

import numpy as np

from .accuracy import MAX_POSES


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
        #: (d bytes, raw df/dd (n, m, p), df/dv (n, m, q) or None) of every pose at the last
        #: linearisation, where it has them in one piece (:meth:`keep_jacobian`): what the predicted
        #: accuracy at the solution needs of the poses (core/accuracy.py).
        self.jacobian = None
        #: Self-calibration: per chunk (its first pose) the last linearisation's
        #: :class:`~mechcal.core.pose_prediction.PosePrediction`: the next solve's start (used once).
        self.predictions = {}

    def keep_jacobian(self, d, rows: slice, n: int, lost, df_dd, df_dv=None) -> None:
        """Keep the linearisation's ``df/dd`` (and ``df/dv``) of the poses ``rows`` if they are all ``n``
        poses, at most :data:`~mechcal.core.accuracy.MAX_POSES`, every output measured (``lost`` None)."""
        if lost is None and rows.start == 0 and rows.stop == n <= MAX_POSES:
            self.jacobian = (np.asarray(d, dtype=float).tobytes(), df_dd, df_dv)
