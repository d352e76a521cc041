"""Where a calibration starts: the design, a closed-form estimate of its frames, or values given.

The design stays the reference (``Result.d_nominal``): the rank at the design
caps the iterates' (:mod:`mechcal.core.rank`), the verdict compares the fit
with it, tables of corrections are relative to it.  The start actually used
is recorded beside it (``Result.start``), with how it was chosen and its cost.

``initial: auto`` (the default) estimates the frames a mechanism declares
(:mod:`mechcal.core.frames`: base frame, tool points) in closed form at the
design and starts there when that lowers the cost; ``initial: design`` starts
at the design; ``d0`` given starts at ``d0``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import UserError
from .frames import estimate_frames

INITIALS = ("auto", "design")


@dataclass(frozen=True)
class Start:
    """The start of a calibration.

    Attributes
    ----------
    d : ndarray (p,)
        The start values.
    initial : str
        ``"design"``, ``"auto"`` (the design with its frames estimated) or ``"given"``.
    cost, design_cost : float
        The whitened cost at the start and at the design (inf where poses
        leave the model's domain there).
    note : str
        How the start was chosen, where it is not plain (an estimate not used, and why).
    estimated : tuple of str
        The parameters the closed-form estimate set (``initial == "auto"``).
    """

    d: np.ndarray
    initial: str
    cost: float
    design_cost: float
    note: str = ""
    estimated: tuple = ()


def choose_start(mechanism, problem, state, initial: str = "auto", d0=None, cost=None) -> Start:
    """The start values: ``d0`` if given, else the design or (``auto``) its frames estimated.

    The estimate is used where its cost is lower than the design's.  ``cost(d)``
    gives the whitened cost (default :meth:`CalibrationProblem.cost`, from the
    constraints alone where the whitening allows); inf where poses leave the
    model's domain.
    """
    def _cost(d) -> float:
        try:
            return float(problem.cost(d, state) if cost is None else cost(d))
        except UserError:
            return float("inf")

    nominal = mechanism.nominal.copy()
    design_cost = _cost(nominal)
    if d0 is not None:
        d = np.asarray(d0, float).copy()
        return Start(d, "given", _cost(d), design_cost)
    note = ""
    if initial == "auto" and mechanism.frames is not None:
        estimate = _estimate(mechanism, problem, nominal)
        if isinstance(estimate, str):
            note = f"no closed-form start: {estimate}"
        else:
            auto_cost = _cost(estimate.d)
            if auto_cost < design_cost:
                return Start(estimate.d, "auto", auto_cost, design_cost, estimate.note, estimate.estimated)
            note = ("the closed-form estimate of the frames was no better than the design: started at "
                    "the design")
    elif initial == "auto":
        note = "the mechanism declares no frames: started at the design"
    return Start(nominal, "design", design_cost, design_cost, note)


def _estimate(mechanism, problem, d):
    """The frames' closed-form estimate at ``d``, or why there is none (a string)."""
    data = problem.data
    if data.self_calibration:
        return "unmeasured outputs"
    try:
        with np.errstate(all="ignore"):
            estimate = estimate_frames(mechanism, d, data.S, data.V, problem.free)
    except (UserError, ValueError, np.linalg.LinAlgError, NotImplementedError) as exc:
        return str(exc)
    if not np.isfinite(estimate.d).all():
        return "the estimate is not finite"
    if not estimate.estimated:
        return estimate.note or "nothing to estimate"
    return estimate


__all__ = ["Start", "choose_start", "INITIALS"]
