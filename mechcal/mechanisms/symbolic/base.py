"""Symbolic helper: constraints written once in sympy, fast numpy code generated and cached.

A :class:`SymbolicMechanism` writes its constraints as sympy expressions in
:meth:`~SymbolicMechanism.constraint_expressions` (or its forward kinematics
in :meth:`~SymbolicMechanism.forward_expressions`: the constraints are then
measured minus computed outputs).  The helper differentiates them with
respect to ``d``, ``v`` and ``s``, eliminates common subexpressions, prints
vectorised numpy functions (:mod:`.codegen`) and caches the generated module
on disk (:mod:`.cache`), keyed by a hash of the mechanism's source and
options, so that a warm start neither imports sympy nor derives anything.
"""

from __future__ import annotations

import inspect
import sys
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from ...core.common import rows_within
from ...core.design import Design
from ...core.mechanism import Mechanism
from .cache import compiled_module
from .codegen import generate_source
from .compiled import evaluator


class SymbolicMechanism(Mechanism):
    """A mechanism whose constraints are sympy expressions.

    Subclasses declare their names and kinds (see
    :class:`~mechcal.core.mechanism.Mechanism`) and implement
    :meth:`constraint_expressions` or :meth:`forward_expressions`; they may
    implement :meth:`domain_expressions` (expressions that must stay within
    bounds, e.g. arccos arguments).  :meth:`evaluate` and every other method
    of the contract come from the generated code.
    """

    def __init__(self, design):
        super().__init__(design)
        # The generated module, or its compiled evaluator (numba, one design; :mod:`.compiled`).
        self._code = evaluator(compiled_module(self, lambda mech: mech.generate()))

    @classmethod
    def from_design(cls, design=None) -> "SymbolicMechanism":
        """Build from a :class:`Design`, a design file or a mapping (None: the default design)."""
        if design is not None and not isinstance(design, Design):
            from ...io.designs import load_design

            if not isinstance(design, (str, Path, Mapping)):
                raise TypeError(f"design: expected a file, a mapping or a Design, got "
                                f"{type(design).__name__}")
            design = load_design(design, cls)
        return super().from_design(design)

    # ----------------------------------------------------------- to implement
    def constraint_expressions(self, d: dict, s: dict, v: dict) -> list:
        """Constraint expressions ``f`` (m of them) in the symbols of ``d``, ``s``, ``v``.

        By default, for a mechanism with forward kinematics
        :meth:`forward_expressions`: measured minus computed outputs, ``v - g(d, s)``.
        """
        g = self.forward_expressions(d, s)
        if g is None:
            raise NotImplementedError(f"{type(self).__name__}: implement constraint_expressions() or "
                                      f"forward_expressions()")
        return [v[name] - expr for name, expr in zip(self.output_names, g, strict=True)]

    def forward_expressions(self, d: dict, s: dict):
        """Forward kinematics ``v = g(d, s)`` as q expressions, or None."""
        return None

    def domain_expressions(self, d: dict, s: dict, v: dict) -> list:
        """``[(expression, low, high), ...]`` that every valid pose satisfies."""
        return []

    def generate(self) -> str:
        """The generated module's source (the generic helper; a mechanism may bring its own)."""
        return generate_source(self)

    def cache_token(self) -> str:
        """Everything besides the source code that changes the expressions (options)."""
        return repr(sorted((k, repr(v)) for k, v in self.design.options.items()))

    def source_text(self) -> str:
        """Text that defines the expressions; hashed into the cache key."""
        parts = []
        for klass in type(self).__mro__:
            if klass in (SymbolicMechanism, Mechanism, object) or klass.__module__ == "abc":
                continue
            try:
                parts.append(inspect.getsource(sys.modules[klass.__module__]))
            except (OSError, TypeError, KeyError):
                parts.append(klass.__qualname__)
        return "\n".join(parts)

    # ----------------------------------------------------------- the contract, generated
    @property
    def explicit(self) -> bool:
        return bool(getattr(self._code, "EXPLICIT", False))

    @staticmethod
    def _d(d):
        """``(p,)`` as is; a population ``(P, p)`` as ``(p, P, 1)`` (the generated code broadcasts)."""
        d = np.asarray(d, dtype=float)
        return d.T[:, :, None] if d.ndim == 2 else d

    def _mask(self, values):
        # NaN compares False (and silently): a NaN value counts as outside.
        return ~rows_within(values, self._code.DOMAIN_LOW, self._code.DOMAIN_HIGH)

    def evaluate(self, d, S, V):
        f, Jd, Jv, Js = self._code.jacobians(self._d(d), S, V)
        return f, Jd, Js, Jv

    def evaluate_f(self, d, S, V):
        dd = self._d(d)
        return self._code.f(dd, S, V), self._domain_mask(dd, S, V)

    def evaluate_f_dd(self, d, S, V):
        # The domain expressions are intermediate results of f: one generated call.
        f, J, *dom = self._code.f_dd(self._d(d), S, V)
        return f, J, (self._mask(dom[0]) if dom else None)

    def outside_domain(self, d, S, V):
        return self._domain_mask(self._d(d), S, V)

    def evaluate_poses(self, d, S, V):
        f, Jv = self._code.f_dv(d, S, V)
        return f, self._code.f_ds(d, S, V)[1], Jv

    def _domain_mask(self, dd, S, V):
        check = getattr(self._code, "domain", None)
        return None if check is None else self._mask(check(dd, S, V)[0])

    def _f_and_dv(self, d, S, V):
        return self._code.f_dv(d, S, V)

    def _f_and_ds(self, d, S, V):
        return self._code.f_ds(d, S, V)

    def forward_kinematics(self, d, S):
        fwd = getattr(self._code, "forward", None)
        return None if fwd is None else fwd(d, S)

    def capabilities(self) -> dict:
        # Closed-form forward kinematics only where the expressions are explicit (generated ``forward``).
        out = super().capabilities()
        out["forward_kinematics"] = (hasattr(self._code, "forward"), out["forward_kinematics"][1])
        return out
