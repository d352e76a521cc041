"""The mechanism of a mechanism file: a :class:`SymbolicMechanism` built from checked trees.

:func:`symbolic_mechanism_class` makes one subclass per file content (its
names, kinds, units and a model of its options as class attributes);
:func:`load_symbolic_mechanism` builds it with the file's nominal design or
another design.  The sympy expressions are built from the checked trees
(:mod:`.expressions`) only when code is generated.
"""

from __future__ import annotations

import hashlib
import inspect
import sys
from pathlib import Path
from typing import Annotated, ClassVar, Union

import numpy as np
from pydantic import AfterValidator, create_model

from ...core.design import Design
from ...errors import UserError
from ...io.designs import check_options, load_design, options_of
from ...io.models import Model
from ...io.userfiles import read_bytes
from ...io.yamlfile import MAX_BYTES
from ..symbolic import SymbolicMechanism
from . import expressions
from .expressions import finite_real, to_sympy
from .schema import MechanismFile, read_mechanism_file


def _choices(name, choices):
    def check(value):
        if choices is not None and value not in choices:
            raise ValueError(f"must be one of {', '.join(repr(c) for c in choices)}, got {value!r}")
        return value
    return check


def _options_model(spec: MechanismFile):
    """The model of the file's options: a number each, from its choices where it has some."""
    fields = {name: (Annotated[Union[int, float], AfterValidator(_choices(name, choices))], default)
              for name, (default, choices) in spec.options.items()}
    return create_model(f"{spec.name}_options", __base__=Model, **fields)


class YamlMechanism(SymbolicMechanism):
    """A :class:`SymbolicMechanism` whose expressions come from a mechanism file."""

    spec: ClassVar[MechanismFile]

    def __init__(self, design: Design):
        options = options_of(type(self), design)
        self.option_values = {} if options is None else options.model_dump()
        super().__init__(design)

    @classmethod
    def default_design(cls) -> Design:
        spec = cls.spec
        return Design(nominal={n: v for n, (v, _) in spec.parameters.items()},
                      units={"length": spec.length_unit, "angle": spec.angle_unit},
                      options={n: default for n, (default, _) in spec.options.items()},
                      extras=dict(spec.extras), source=spec.source)

    # ------------------------------------------------------------- cache key
    def source_text(self) -> str:
        # The meaning of the file (not its comments or nominal values) and this builder.
        package = __name__.rsplit(".", 1)[0]
        builder = "".join(inspect.getsource(sys.modules[f"{package}.{m}"])
                          for m in ("expressions", "mechanism"))
        return self.spec.canonical + "\n" + builder

    def cache_token(self) -> str:
        return repr(sorted((k, repr(v)) for k, v in self.option_values.items()))

    # ------------------------------------------------------------- expressions
    def _env(self, d, s, v):
        import sympy as sp

        env = {**d, **s, **(v or {})}
        for name, value in self.option_values.items():
            env[name] = sp.Integer(value) if type(value) is int else sp.Float(repr(float(value)))
        if v is None:       # forward kinematics: the outputs do not enter (checked on reading)
            env.update({n: sp.Symbol(n, real=True) for n in self.output_names})
        for name, expr in self.spec.intermediates:
            env[name] = self._build(expr, env)
        return env

    def _build(self, expr, env):
        return finite_real(to_sympy(expr.tree, env), expr.key, self.spec.source)

    def constraint_expressions(self, d, s, v):
        env = self._env(d, s, v)
        return [self._build(e, env) for _, _, e in self.spec.constraints]

    def forward_expressions(self, d, s):
        import sympy as sp

        if self.spec.forward is not None:
            env = self._env(d, s, None)
            return [self._build(e, env) for e in self.spec.forward]
        # Constraints "output - g(d, s)", one per output in order: the forward kinematics is g.
        q = len(self.output_names)
        if not q or len(self.constraint_names) != q:
            return None
        v = {n: sp.Symbol(n, real=True) for n in self.output_names}
        f = sp.Matrix(self.constraint_expressions(d, s, v))
        if f.jacobian(list(v.values())) != sp.eye(q):
            return None
        return list(-f.subs({sym: 0 for sym in v.values()}))

    def domain_expressions(self, d, s, v):
        env = self._env(d, s, v)
        return [(self._build(e, env), lo, hi) for e, lo, hi in self.spec.domain]

    # ------------------------------------------------------------- Newton's start values
    def initial_inputs(self, d, V):
        guess = self.spec.initial_inputs
        return None if guess is None else np.tile(np.array(guess, float), (len(V), 1))

    def initial_outputs(self, d, S):
        guess = self.spec.initial_outputs
        return None if guess is None else np.tile(np.array(guess, float), (len(S), 1))


_classes: dict[tuple, type] = {}


def symbolic_mechanism_class(path) -> type[YamlMechanism]:
    """The mechanism class of a mechanism file (one per file content, reused)."""
    path = Path(path)
    try:
        digest = hashlib.sha256(read_bytes(path, what="mechanism file", limit=MAX_BYTES)).hexdigest()
    except UserError:
        digest = None           # read_mechanism_file says what is wrong
    key = (str(path.resolve()) if digest else str(path), digest)
    if digest is not None and key in _classes:
        return _classes[key]
    spec = read_mechanism_file(path)
    attrs = {
        "__module__": __name__,
        "__qualname__": "YamlMechanism",
        "__doc__": spec.description or f"Mechanism {spec.name} from {spec.source}",
        "spec": spec,
        "name": spec.name,
        "description": spec.description or f"mechanism from {spec.source}",
        "options_model": _options_model(spec) if spec.options else None,
        "length_unit": spec.length_unit,
        "angle_unit": spec.angle_unit,
        "parameters": {n: k for n, (_, k) in spec.parameters.items()},
        "inputs": dict(spec.inputs),
        "outputs": dict(spec.outputs),
        "constraints": {n: k for n, k, _ in spec.constraints},
    }
    cls = type("YamlMechanism", (YamlMechanism,), attrs)
    _classes[key] = cls
    return cls


def load_symbolic_mechanism(path, options=None, *, design=None) -> YamlMechanism:
    """A mechanism from a mechanism file, ready to calibrate and simulate.

    Parameters
    ----------
    path : str or Path
        The mechanism file (``docs/mechanisms.md``, "Mechanisms written in YAML").
    options : dict, optional
        Values of the options the file declares (overriding their defaults).
    design : str, Path, dict or Design, optional
        Another design (a design file with ``nominal:`` values for the file's
        parameters); default the file's own nominal values, pin plate and
        manufacturing errors.

    Raises
    ------
    UserError
        The file is missing, not valid YAML, or a section, name or expression
        is wrong (the message names the file, the key and, for an expression,
        the line and column); an unknown option.
    """
    cls = symbolic_mechanism_class(path)
    base = cls.default_design() if design is None else load_design(design, cls)
    return cls(check_options(cls, base, options or {}))


__all__ = ["YamlMechanism", "symbolic_mechanism_class", "load_symbolic_mechanism", "expressions"]
