"""Exceptions and warnings raised by mechcal.

A :class:`UserError` is a problem with the user's input (a file, a key of a
pipeline, a row of a data file).  The command line prints its message as one
line and exits with status 2; anything else is an internal error (status 1).
"""

from __future__ import annotations

__all__ = [
    "UserError",
    "DomainError",
    "RankDeficiencyWarning",
    "PluginWarning",
]


class UserError(ValueError):
    """Bad input: one line naming the file, key or row and what is wrong.

    Parameters
    ----------
    message : str
        What is wrong.
    where : str, optional
        The file, file and key, or file and row the problem is in; prefixed
        to the message as ``"where: message"``.
    """

    def __init__(self, message: str, where: str | None = None):
        self.where = where
        self.bare_message = message
        super().__init__(f"{where}: {message}" if where else message)

    def located(self, where: str) -> "UserError":
        """Return a copy of this error located at ``where`` (if it has no location yet)."""
        if self.where:
            return self
        err = type(self).__new__(type(self))
        UserError.__init__(err, self.bare_message, where)
        for k, v in vars(self).items():
            if k not in ("where", "bare_message"):
                setattr(err, k, v)
        return err


class DomainError(UserError):
    """Poses outside the model's domain (unreachable, other assembly branch).

    Attributes
    ----------
    poses : numpy.ndarray
        Indices (0-based rows) of the offending poses.
    """

    def __init__(self, message: str, poses=(), where: str | None = None):
        self.poses = tuple(int(p) for p in poses)
        super().__init__(message, where)


class RankDeficiencyWarning(UserWarning):
    """The calibration is rank deficient: some parameter combinations are not determined."""


class PluginWarning(UserWarning):
    """A plugin could not be loaded or registered; the others still are."""


def describe_rows(rows, limit: int = 8) -> str:
    """Format row/pose indices for an error message: ``'3, 17, 42 (and 5 more)'``."""
    rows = [int(r) for r in rows]
    head = ", ".join(str(r) for r in rows[:limit])
    return head + (f" (and {len(rows) - limit} more)" if len(rows) > limit else "")
