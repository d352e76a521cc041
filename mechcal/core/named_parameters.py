"""Parameters by name: ``result.parameters["l3"]`` is ``l3 = 1200.5897 ± 0.040 mm``.

:class:`Parameters` is a small read-only mapping, name → :class:`Parameter`
(value, standard error, unit, nominal value, note), in the mechanism's order.
:attr:`mechcal.core.result.Result.parameters` builds it from a fit; results
read back from a file use the same class (:meth:`Parameters.from_arrays`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

__all__ = ["Parameter", "Parameters", "decimals"]


def decimals(std_error: float) -> int:
    """Decimals that show a standard error to two significant digits (the value to the same place);
    the reports print identified values by the same rule."""
    return min(12, max(0, 1 - math.floor(math.log10(std_error))))


@dataclass(frozen=True)
class Parameter:
    """One parameter of a result.

    Attributes
    ----------
    name, unit : str
    value : float
        The identified value (``float(parameter)`` gives it too).
    std_error : float
        Its standard error; 0 for a fixed parameter, NaN where the data do not
        determine it (``note`` says why).
    nominal : float
        The design (start) value.
    note : str
        ``""``, ``"fixed"``, or why there is no standard error.
    free : bool
        True if the parameter was calibrated.
    """

    name: str
    value: float
    std_error: float
    unit: str
    nominal: float
    note: str = ""
    free: bool = True

    @property
    def change(self) -> float:
        """Identified minus nominal, in ``unit``."""
        return self.value - self.nominal

    def __float__(self) -> float:
        return float(self.value)

    def __str__(self) -> str:
        se = self.std_error
        if math.isfinite(se) and se > 0 and math.isfinite(self.value):
            k = decimals(se)
            return f"{self.name} = {self.value:.{k}f} ± {se:.{k}f} {self.unit}"
        why = self.note or ("fixed" if not self.free else "no standard error")
        return f"{self.name} = {self.value:.10g} {self.unit} ({why})"

    __repr__ = __str__


class Parameters(Mapping):
    """Read-only mapping name → :class:`Parameter`, in the mechanism's order.

    Examples
    --------
    >>> result.parameters["l3"]                       # doctest: +SKIP
    l3 = 1200.5897 ± 0.040 mm
    >>> result.parameters["l3"].std_error             # doctest: +SKIP
    0.0403386...
    """

    __slots__ = ("_items",)

    def __init__(self, items=()):
        self._items = {p.name: p for p in items}

    @classmethod
    def from_arrays(cls, names, values, std_errors, units, nominals, notes=None, free=None) -> "Parameters":
        """From parallel sequences (e.g. the variables of results.nc); ``free`` defaults to
        "has a standard error or a note other than ``fixed``"."""
        notes = [""] * len(names) if notes is None else list(notes)
        if free is None:
            free = [not (float(se) == 0.0 or note == "fixed") for se, note in zip(std_errors, notes)]
        rows = zip(names, values, std_errors, units, nominals, notes, free)
        return cls(Parameter(str(n), float(v), float(se), str(u), float(nom), str(note), bool(f))
                   for n, v, se, u, nom, note, f in rows)

    def __getitem__(self, name: str) -> Parameter:
        return self._items[name]

    def __iter__(self):
        return iter(self._items)

    def __len__(self) -> int:
        return len(self._items)

    def __repr__(self) -> str:
        if not self._items:
            return "Parameters()"
        width = max(len(n) for n in self._items)
        rows = [str(p).replace(" = ", " " * (width - len(p.name)) + " = ", 1) for p in self._items.values()]
        return "Parameters(\n" + "".join(f"  {r},\n" for r in rows) + ")"
