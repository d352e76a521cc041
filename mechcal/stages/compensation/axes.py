"""Which error functions a mechanism has: its declaration (``error_axes()``: docs/compensation.md)."""

from __future__ import annotations

from ...core.compensation.extended import ErrorAxes


def error_axes(mechanism) -> ErrorAxes | None:
    """The mechanism's error axes, or None where it has none (no extended model)."""
    declared = mechanism.error_axes()
    if declared is None:
        return None
    if not isinstance(declared, ErrorAxes):
        raise TypeError(f"{mechanism.name}.error_axes() must return ErrorAxes, got {type(declared).__name__}")
    return declared if declared.axes else None
