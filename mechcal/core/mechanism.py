"""The mechanism contract: what the engine needs from a mechanism plugin.

A mechanism has ``p`` dimensions ``d``, ``r`` input coordinates ``s`` (drive
and joint sensors), ``q`` output coordinates ``v`` (the end-effector pose) and
``m`` constraints per pose ``f(d, s, v) = 0``.  All functions are vectorised
over ``n`` poses: ``S`` is ``(n, r)``, ``V`` is ``(n, q)``.

Concrete mechanisms implement the private methods (``_f``, ``_f_and_df_dd``,
``_jacobians`` and, optionally, ``_forward``, ``_inverse``, ``_initial_outputs``,
``_initial_inputs``, ``_domain_violations``); the public methods check
arguments and shapes, then call them.  The engine never imports a concrete
mechanism.
"""

from __future__ import annotations

import re
from abc import ABC, abstractmethod
from typing import ClassVar

import numpy as np

from ..errors import DomainError, UserError, describe_rows
from .design import Design, load_design
from .kinematics import solve_per_pose

_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


class Mechanism(ABC):
    """Abstract mechanism.

    Class attributes (metadata, read without instantiating)
    ---------------------------------------------------------
    name : str
        Registry name, e.g. ``"trijoint_900h"``.
    description : str
        One line for ``mechcal plugins``.
    option_names : tuple of str
        Mechanism-specific keys a design file may have.

    Instance attributes (set by the subclass before ``Mechanism.__init__``)
    ------------------------------------------------------------------------
    parameter_names, parameter_kinds : tuple of str
        Names of ``d`` and the kind (``'length'``/``'angle'``) of each.
    input_names, input_kinds, output_names, output_kinds : tuple of str
        Names and kinds of ``s`` and ``v``.
    constraint_names, constraint_kinds : tuple of str
        Names and kinds of the ``m`` constraint values ``f``.
    length_unit, angle_unit : str
        The units the mechanism computes in (e.g. ``"mm"``, ``"rad"``).
    """

    name: ClassVar[str] = ""
    description: ClassVar[str] = ""
    option_names: ClassVar[tuple[str, ...]] = ()
    length_unit: ClassVar[str] = "mm"
    angle_unit: ClassVar[str] = "rad"

    parameter_names: tuple[str, ...]
    parameter_kinds: tuple[str, ...]
    input_names: tuple[str, ...]
    input_kinds: tuple[str, ...]
    output_names: tuple[str, ...]
    output_kinds: tuple[str, ...]
    constraint_names: tuple[str, ...]
    constraint_kinds: tuple[str, ...]

    def __init__(self, design: Design):
        self.design = design
        for group in ("parameter", "input", "output", "constraint"):
            names = tuple(getattr(self, f"{group}_names"))
            kinds = tuple(getattr(self, f"{group}_kinds"))
            if len(names) != len(kinds):
                raise TypeError(f"{type(self).__name__}: {group}_names and {group}_kinds differ in length")
            bad = [n for n in names if not _NAME.match(n)]
            if bad:
                raise TypeError(f"{type(self).__name__}: invalid {group} name {bad[0]!r}")
            if len(set(names)) != len(names):
                raise TypeError(f"{type(self).__name__}: duplicate {group} names")
        channels = self.input_names + self.output_names
        if len(set(channels)) != len(channels):
            raise TypeError(f"{type(self).__name__}: an input and an output share a name")
        self.nominal = design.values(self.parameter_names, self.parameter_kinds,
                                     self.units_of(self.parameter_kinds))

    # ------------------------------------------------------------------ metadata
    @classmethod
    def default_design(cls) -> Design:
        """The design used when the user names none."""
        raise UserError(f"mechanism {cls.name!r} has no default design: give one")

    @classmethod
    def from_design(cls, design=None) -> "Mechanism":
        """Build the mechanism from a design file, mapping or :class:`Design` (None: default)."""
        if design is None:
            design = cls.default_design()
        elif not isinstance(design, Design):
            design = load_design(design, cls.option_names)
        return cls(design)

    def units_of(self, kinds) -> tuple[str, ...]:
        """The mechanism's unit for each kind in ``kinds``."""
        return tuple(self.length_unit if k == "length" else self.angle_unit for k in kinds)

    @property
    def parameter_units(self) -> tuple[str, ...]:
        return self.units_of(self.parameter_kinds)

    @property
    def shape(self) -> dict:
        """Sizes ``p, r, q, m``."""
        return {"p": len(self.parameter_names), "r": len(self.input_names),
                "q": len(self.output_names), "m": len(self.constraint_names)}

    @property
    def explicit(self) -> bool:
        """True if ``f = v - g(d, s)`` (measured minus computed outputs)."""
        return False

    # ------------------------------------------------------------------ checks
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

    def check_domain(self, d, S, V) -> None:
        """Raise :class:`DomainError` naming the poses outside the model's domain."""
        self._raise_domain(self._domain_violations(d, S, V))

    def _raise_domain(self, bad) -> None:
        if bad is not None and bad.any():
            rows = np.flatnonzero(bad)
            raise DomainError(
                f"{len(rows)} pose(s) outside the domain of {self.name} "
                f"(unreachable or on another assembly branch): rows {describe_rows(rows)}",
                rows)

    # ------------------------------------------------------------------ public API
    def f(self, d, S, V) -> np.ndarray:
        """Constraint values ``f(d, s_j, v_j)`` for every pose: ``(n, m)``."""
        d, S, V = self._check(d, S, V)
        self.check_domain(d, S, V)
        return self._f(d, S, V)

    def f_and_df_dd(self, d, S, V):
        """``f`` ``(n, m)`` and ``df/dd`` ``(n, m, p)`` in one call (the solver's hot path)."""
        d, S, V = self._check(d, S, V)
        f, J, bad = self._f_and_df_dd_domain(d, S, V)
        self._raise_domain(bad)
        return f, J

    def jacobians(self, d, S, V):
        """``f, df/dd, df/dv, df/ds`` with shapes ``(n,m), (n,m,p), (n,m,q), (n,m,r)``."""
        d, S, V = self._check(d, S, V)
        self.check_domain(d, S, V)
        return self._jacobians(d, S, V)

    def f_batch(self, D, S, V):
        """``f (P, n, m)`` for a population of designs ``D (P, p)`` at once, and a mask
        ``(P,)`` of the designs that put some pose outside the model's domain.

        Such designs are flagged, not raised: the caller decides (the subspace
        search scores them as infeasible).
        """
        D = self._check_batch(D)
        return self._f_batch(D, np.asarray(S, float), np.asarray(V, float))

    def f_and_df_dd_batch(self, D, S, V):
        """``f (P, n, m)``, ``df/dd (P, n, m, p)`` and a mask ``(P,)`` of designs that
        put some pose outside the domain, for a population ``D (P, p)``."""
        D = self._check_batch(D)
        return self._f_and_df_dd_batch(D, np.asarray(S, float), np.asarray(V, float))

    def _check_batch(self, D):
        D = np.asarray(D, dtype=float)
        if D.ndim != 2 or D.shape[1] != len(self.parameter_names):
            raise ValueError(f"D: expected shape (P, {len(self.parameter_names)}), got {D.shape}")
        return D

    def df_dd(self, d, S, V):
        """``df/dd``: ``(n, m, p)``."""
        return self.jacobians(d, S, V)[1]

    def df_dv(self, d, S, V):
        """``df/dv``: ``(n, m, q)``."""
        return self.jacobians(d, S, V)[2]

    def df_ds(self, d, S, V):
        """``df/ds``: ``(n, m, r)``."""
        return self.jacobians(d, S, V)[3]

    def forward(self, d, S, V0=None) -> np.ndarray:
        """Outputs ``V`` ``(n, q)`` reached with inputs ``S`` (forward kinematics).

        Uses the mechanism's own solution where it has one; otherwise solves
        ``f = 0`` for ``v`` pose by pose with Newton's method on ``df/dv``,
        starting from ``V0`` or the mechanism's initial guess.
        """
        d, S, _ = self._check(d, S)
        V = self._forward(d, S)
        if V is not None:
            return V
        return self._newton("forward", lambda V: self._f_and_dv(d, S, V),
                            V0 if V0 is not None else self._initial_outputs(d, S), "V0")

    def inverse(self, d, V, S0=None) -> np.ndarray:
        """Inputs ``S`` ``(n, r)`` that bring the mechanism to outputs ``V`` (inverse kinematics)."""
        d, _, V = self._check(d, None, V)
        S = self._inverse(d, V)
        if S is not None:
            return S
        return self._newton("inverse", lambda S: self._f_and_ds(d, S, V),
                            S0 if S0 is not None else self._initial_inputs(d, V), "S0")

    def _newton(self, which, f_and_jac, start, argument):
        """Solve ``f = 0`` pose by pose from ``start`` (the engine's fallback kinematics)."""
        if start is None:
            raise NotImplementedError(f"{self.name}: no {which} kinematics and no initial guess; "
                                      f"pass {argument}")
        return solve_per_pose(f_and_jac, np.array(start, dtype=float),
                              what=f"{which} kinematics of {self.name}")

    # ------------------------------------------------------------------ to implement
    @abstractmethod
    def _f(self, d, S, V) -> np.ndarray: ...

    @abstractmethod
    def _f_and_df_dd(self, d, S, V): ...

    @abstractmethod
    def _jacobians(self, d, S, V): ...

    def _f_and_df_dd_domain(self, d, S, V):
        """``f``, ``df/dd`` and the domain mask in one call (override to share the work)."""
        f, J = self._f_and_df_dd(d, S, V)
        return f, J, self._domain_violations(d, S, V)

    def _f_and_dv(self, d, S, V):
        f, _, Jv, _ = self._jacobians(d, S, V)
        return f, Jv

    def _f_and_ds(self, d, S, V):
        f, _, _, Js = self._jacobians(d, S, V)
        return f, Js

    def _f_batch(self, D, S, V):
        """Override to evaluate the population in one call (the default loops over designs)."""
        outside = np.array([bool(np.any(self._domain_violations(d, S, V))) for d in D])
        return np.stack([self._f(d, S, V) for d in D]), outside

    def _f_and_df_dd_batch(self, D, S, V):
        out = [self._f_and_df_dd_domain(d, S, V) for d in D]
        outside = np.array([bad is not None and bool(bad.any()) for _, _, bad in out])
        return np.stack([o[0] for o in out]), np.stack([o[1] for o in out]), outside

    def _domain_violations(self, d, S, V):
        """Boolean mask ``(n,)`` of poses outside the model's domain, or None."""
        return None

    def _forward(self, d, S):
        """Closed-form forward kinematics, or None to let the engine solve ``f = 0``."""
        return None

    def _inverse(self, d, V):
        """Closed-form inverse kinematics, or None to let the engine solve ``f = 0``."""
        return None

    def _initial_outputs(self, d, S):
        return None

    def _initial_inputs(self, d, V):
        return None

    def __repr__(self):
        s = self.shape
        return f"<{type(self).__name__} {self.name!r}: p={s['p']}, r={s['r']}, q={s['q']}, m={s['m']}>"
