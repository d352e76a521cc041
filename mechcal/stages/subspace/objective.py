"""The objective contract: error norms over a population of error sets.

An objective turns the computed errors of a whole population of candidate
calibrations, ``E`` of shape ``(P, n, q)`` (P candidates, n poses, q output
channels, in the data's units), into one value per candidate, ``(P,)``, in
one vectorised call.  Objectives that need the poses' geometry (straightness
needs the line each pose belongs to) get it once, in :meth:`Objective.prepare`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import ClassVar

import numpy as np

from ...errors import UserError


class Objective(ABC):
    """Abstract error norm.

    Class attributes
    ----------------
    name : str
        Registry name, e.g. ``"max_abs"``.
    description : str
        One line for ``mechcal plugins``.
    needs_lines : bool
        True if the objective needs line labels in the data (straightness).
    options : dict
        Option name -> default value accepted by the constructor.

    The value has the unit of the errors (the data's length unit).
    """

    name: ClassVar[str] = ""
    description: ClassVar[str] = ""
    needs_lines: ClassVar[bool] = False
    options: ClassVar[dict] = {}

    def __init__(self, **options):
        unknown = [k for k in options if k not in self.options]
        if unknown:
            known = ", ".join(self.options) or "none"
            raise UserError(f"objective {self.name!r}: unknown option {unknown[0]!r} (options: {known})")
        self.settings = {**self.options, **options}
        self._check_settings()

    def _check_settings(self) -> None:  # noqa: B027  (a hook with nothing to check by default)
        """Validate ``self.settings`` (raise UserError); override where there are options."""

    @property
    def label(self) -> str:
        """Name with options, e.g. ``percentile(p=95)``."""
        if not self.settings:
            return self.name
        return f"{self.name}({', '.join(f'{k}={v}' for k, v in self.settings.items())})"

    def prepare(self, positions, lines=None, where: str = "data"):
        """Bind the objective to a set of poses; return ``E (P, n, q) -> (P,)``.

        Parameters
        ----------
        positions : ndarray (n, q)
            Measured outputs of the poses (the data's units).
        lines : ndarray (n,) of str, optional
            Line label of each pose (``""``: on no line).
        where : str
            Name of the data, for error messages.
        """
        positions = np.asarray(positions, dtype=float)
        if self.needs_lines and (lines is None or not np.any(np.asarray(lines) != "")):
            raise UserError(f"objective {self.name!r} needs line labels (a 'line' column) in the data",
                            where)
        try:
            impl = self._prepare(positions, lines)
        except UserError as exc:
            raise exc.located(where) from None
        n, q = positions.shape

        def evaluate(E):
            E = np.asarray(E, dtype=float)
            if E.ndim != 3 or E.shape[1:] != (n, q):
                raise ValueError(f"errors: expected shape (P, {n}, {q}), got {E.shape}")
            out = impl(E)
            if out.shape != (E.shape[0],):
                raise ValueError(f"objective {self.name!r} returned shape {out.shape}, "
                                 f"expected ({E.shape[0]},)")
            return out

        return evaluate

    def evaluate(self, E, positions=None, lines=None) -> np.ndarray:
        """Values ``(P,)`` for errors ``E`` ``(P, n, q)`` (convenience: prepare and call)."""
        E = np.asarray(E, dtype=float)
        if positions is None:
            if self.needs_lines:
                raise UserError(f"objective {self.name!r} needs the measured positions of the poses")
            positions = np.zeros(E.shape[1:])
        return self.prepare(positions, lines)(E)

    @abstractmethod
    def _prepare(self, positions, lines):
        """Return a function ``E (P, n, q) -> (P,)``, vectorised over P."""
