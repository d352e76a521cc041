"""Which error functions a mechanism has: its own declaration, else the ones mechcal provides.

A mechanism plugin declares its axes with a method ``error_axes()`` returning
:class:`mechcal.core.compensation.extended.ErrorAxes` (docs/compensation.md).
For the built-in Trijoint 900H, whose plugin does not (yet) declare them,
:mod:`.trijoint_axes` provides the declaration.
"""

from __future__ import annotations

from ...core.compensation.extended import ErrorAxes


def _trijoint(mechanism) -> ErrorAxes | None:
    from ...mechanisms.trijoint_900h import Trijoint900H
    from .trijoint_axes import error_axes

    return error_axes(mechanism) if isinstance(mechanism, Trijoint900H) else None


#: Declarations mechcal provides for mechanisms that do not declare their own, by registry name.
PROVIDED = {"trijoint_900h": _trijoint}


def error_axes(mechanism) -> ErrorAxes | None:
    """The mechanism's error axes, or None where it has none (no extended model)."""
    own = getattr(mechanism, "error_axes", None)
    if callable(own):
        declared = own()
    elif mechanism.name in PROVIDED:
        declared = PROVIDED[mechanism.name](mechanism)
        if declared is None:
            return None
    else:
        return None
    if not isinstance(declared, ErrorAxes):
        raise TypeError(f"{mechanism.name}.error_axes() must return ErrorAxes, got {type(declared).__name__}")
    return declared if declared.axes else None
