"""Exceptions and warnings raised by mechcal.

A :class:`UserError` is a problem with the user's input (a file, a key of a
pipeline, a row of a data file, a keyword argument).  The command line prints
its message as one line and exits with status 2; anything else is an internal
error (status 1).
"""

from __future__ import annotations

import copy
import os
import sys
import warnings

__all__ = [
    "UserError",
    "DomainError",
    "FitFailed",
    "GrossError",
    "RankDeficiencyWarning",
    "PluginWarning",
    "FitWarning",
    "CacheWarning",
    "describe_rows",
    "warn",
]


class UserError(ValueError):
    """Bad input: one line naming the file, key or row and what is wrong.

    Parameters
    ----------
    message : str
        What is wrong.
    where : str, optional
        The file (or file and row) the problem is in.
    key : str, optional
        The dotted key (or keyword argument) the problem is at, e.g.
        ``solver.max_iterations``.
    line : int, optional
        The line of the file where that key is (1-based).

    The message reads ``"where: key: message (line L)"`` with the parts that
    are known; ``bare_message`` is the message alone, the same whichever
    route (file or Python keyword) the value came through.
    """

    def __init__(self, message: str, where: str | None = None, *, key: str | None = None,
                 line: int | None = None):
        self.where = where
        self.key = key
        self.line = line
        self.bare_message = message
        super().__init__(self._text())

    def _text(self) -> str:
        text = ": ".join([p for p in (self.where, self.key) if p] + [self.bare_message])
        return text if self.line is None else f"{text} (line {self.line})"

    def _copy(self, **changes) -> "UserError":
        err = copy.copy(self)
        for k, v in changes.items():
            setattr(err, k, v)
        err.args = (err._text(),)
        return err

    def __str__(self) -> str:
        return self._text()

    def located(self, where: str, line: int | None = None) -> "UserError":
        """This error located in ``where`` (a file, or file and key), if it has no location yet."""
        if self.where:
            return self
        return self._copy(where=where, line=self.line if line is None else line)

    def under(self, prefix: str) -> "UserError":
        """This error with its key inside ``prefix`` (``solver`` + ``max_iterations``)."""
        if self.where:
            return self
        return self._copy(key=f"{prefix}.{self.key}" if self.key else prefix)


class DomainError(UserError):
    """Poses outside the model's domain (unreachable, other assembly branch).

    Attributes
    ----------
    poses : tuple of int
        Indices (0-based rows) of the offending poses.
    """

    def __init__(self, message: str, poses=(), where: str | None = None):
        self.poses = tuple(int(p) for p in poses)
        super().__init__(message, where)


class GrossError(UserError):
    """The data cannot be right at the design values (a pose, or every pose, far off).

    Attributes
    ----------
    every : bool
        True if every pose is off (units, column order, assembly mode), False
        for a few poses (wrong rows).
    """

    def __init__(self, message: str, where: str | None = None, every: bool = False):
        self.every = every
        super().__init__(message, where)


class FitFailed(UserError):
    """A pipeline's calibration does not explain its data (``result.verdict.code == "fails"``).

    Attributes
    ----------
    result : Result
        The failed result (written only with ``keep_failed``).
    written : list of Path
        The files written (``keep_failed``), else empty.
    """

    def __init__(self, message: str, where: str | None = None, result=None, written=()):
        self.result = result
        self.written = list(written)
        super().__init__(message, where)


class RankDeficiencyWarning(UserWarning):
    """The calibration is rank deficient: some parameter combinations are not determined."""


class PluginWarning(UserWarning):
    """A plugin could not be loaded or registered; the others still are."""


class CacheWarning(UserWarning):
    """The generated-code cache cannot be used as it should (code kept in memory)."""


class FitWarning(UserWarning):
    """The fit does not explain its data to the stated noise (model error or outliers)."""


_PACKAGE = os.path.dirname(os.path.abspath(__file__)) + os.sep


def warn(message: str, category: type[Warning] = UserWarning) -> None:
    """:func:`warnings.warn` at the line that called mechcal: the caller of the outermost mechcal
    frame, so that a warning names the script's or notebook's line (``analysis.py:12: FitWarning: ...``),
    not ours, nor a library's that calls mechcal back (pymoo evaluating the subspace stage's designs)."""
    frame, level, outermost = sys._getframe(1), 1, 1     # level 1: warn's caller
    while frame is not None:
        if frame.f_code.co_filename.startswith(_PACKAGE):
            outermost = level
        frame, level = frame.f_back, level + 1
    warnings.warn(message, category, stacklevel=outermost + 2)


def describe_rows(rows, limit: int = 8) -> str:
    """Format row/pose indices for an error message: ``'3, 17, 42 (and 5 more)'``."""
    rows = [int(r) for r in rows]
    head = ", ".join(str(r) for r in rows[:limit])
    return head + (f" (and {len(rows) - limit} more)" if len(rows) > limit else "")


#: Environment variable naming a checkpoint at which to simulate Ctrl-C (tests of the command line).
INTERRUPT_ENV = "MECHCAL_TEST_INTERRUPT_AT"


def checkpoint(name: str, signal: bool = False) -> None:
    """A named point where an interrupt is tested: raises KeyboardInterrupt if asked to.

    The command line's promise is that Ctrl-C at any moment prints
    ``mechcal: interrupted`` and exits 130 with nothing half-written; the tests
    set ``MECHCAL_TEST_INTERRUPT_AT`` to ``start-up``, ``reading``, ``solving``,
    ``writing`` or ``renaming`` to interrupt there deterministically.  ``signal``:
    by a real SIGINT (where signals are deferred, as between the renames of a pair).
    """
    if os.environ.get(INTERRUPT_ENV) == name:
        if signal:
            import signal as _signal

            _signal.raise_signal(_signal.SIGINT)
        else:
            raise KeyboardInterrupt(name)
