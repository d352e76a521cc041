"""The declared names of a mechanism (``parameter_names``, ``input_kinds``, ... read off its mappings)
and the shape checks of the public methods' arguments."""

from __future__ import annotations

import numpy as np


class _Declared:
    """``parameter_names``, ``parameter_kinds``, ...: the names or kinds of a declared mapping,
    read on the class as on the instance (whose ``__init__`` may declare its own)."""

    def __init__(self, attr: str, part: str):
        self.attr, self.part = attr, part
        self.key = f"{attr}.{part}"
        self.__doc__ = f"The {part} of ``{attr}``, in order."

    def __get__(self, obj, owner):
        if obj is not None:
            cached = obj.__dict__.get("_declared")
            if cached is not None:       # fixed once Mechanism.__init__ has checked them
                return cached[self.key]
        target = owner if obj is None else obj
        value = getattr(target, self.attr)
        if value is None and self.attr == "constraints":
            value = target.outputs        # measured minus computed outputs
        return tuple(value) if self.part == "names" else tuple(value.values())


class ArgumentChecks:
    """Shape checks of ``d``, ``S``, ``V`` and of a population ``D`` (a mixin of Mechanism)."""

    def _check(self, d, S=None, V=None):
        p, r, q = len(self.parameter_names), len(self.input_names), len(self.output_names)
        d = np.asarray(d, dtype=float)
        if d.shape != (p,):
            raise ValueError(f"d: expected shape ({p},), got {d.shape}")
        n = None
        if S is not None:
            S = np.asarray(S, dtype=float)
            if S.ndim != 2 or S.shape[1] != r:
                raise ValueError(f"S: expected shape (n, {r}), got {S.shape}")
            n = S.shape[0]
        if V is not None:
            V = np.asarray(V, dtype=float)
            if V.ndim != 2 or V.shape[1] != q or (n is not None and V.shape[0] != n):
                raise ValueError(f"V: expected shape ({n if n is not None else 'n'}, {q}), got {V.shape}")
        return d, S, V

    def _check_batch(self, D):
        D = np.asarray(D, dtype=float)
        if D.ndim != 2 or D.shape[1] != len(self.parameter_names):
            raise ValueError(f"D: expected shape (P, {len(self.parameter_names)}), got {D.shape}")
        return D
