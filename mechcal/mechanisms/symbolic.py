"""Symbolic helper: constraints written once in sympy, fast numpy code generated.

A :class:`SymbolicMechanism` writes its constraints as sympy expressions in
:meth:`~SymbolicMechanism.constraints`.  The helper differentiates them with
respect to ``d``, ``v`` and ``s``, eliminates common subexpressions, prints
vectorised numpy functions and caches the generated module on disk.  The cache
key is a hash of the mechanism's source and settings, so that a warm start
neither imports sympy nor derives anything.

The cache lives in ``$MECHCAL_CACHE_DIR``, else ``$XDG_CACHE_HOME/mechcal``,
else ``~/.cache/mechcal``; where it cannot be written the code is kept in
memory only.
"""

from __future__ import annotations

import hashlib
import importlib.util
import inspect
import os
import sys
import tempfile
import types
from pathlib import Path

import numpy as np

from ..core.mechanism import Mechanism

#: Bump when the generated code changes shape, to invalidate old caches.
GENERATOR_VERSION = "5"

_loaded: dict[str, types.ModuleType] = {}


def cache_dir() -> Path:
    """Directory of the generated-code cache."""
    if os.environ.get("MECHCAL_CACHE_DIR"):
        return Path(os.environ["MECHCAL_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "mechcal"


class SymbolicMechanism(Mechanism):
    """A mechanism whose constraints are sympy expressions.

    Subclasses set the names and kinds (see :class:`~mechcal.core.mechanism.Mechanism`)
    and implement :meth:`constraints`; they may implement :meth:`outputs`
    (explicit forward kinematics) and :meth:`domain` (expressions that must
    stay within bounds, e.g. arccos arguments).
    """

    def __init__(self, design):
        super().__init__(design)
        self._code = compiled_module(self)

    # ----------------------------------------------------------- to implement
    def constraints(self, d: dict, s: dict, v: dict) -> list:
        """Constraint expressions ``f`` (m of them) in the symbols of ``d``, ``s``, ``v``.

        By default, for a mechanism with forward kinematics :meth:`outputs`:
        measured minus computed outputs, ``v - g(d, s)``.
        """
        g = self.outputs(d, s)
        if g is None:
            raise NotImplementedError(f"{type(self).__name__}: implement constraints() or outputs()")
        return [v[name] - expr for name, expr in zip(self.output_names, g, strict=True)]

    def outputs(self, d: dict, s: dict):
        """Forward kinematics ``v = g(d, s)`` as q expressions, or None."""
        return None

    def domain(self, d: dict, s: dict, v: dict) -> list:
        """``[(expression, low, high), ...]`` that every valid pose satisfies."""
        return []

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

    # ----------------------------------------------------------- generated
    @property
    def explicit(self) -> bool:
        return bool(getattr(self._code, "EXPLICIT", False))

    def _f(self, d, S, V):
        return self._code.f(d, S, V)

    def _f_and_df_dd(self, d, S, V):
        return self._code.f_dd(d, S, V)[:2]

    def _f_and_df_dd_domain(self, d, S, V):
        # The domain expressions are intermediate results of f: one generated call.
        f, J, *dom = self._code.f_dd(d, S, V)
        return f, J, (self._outside(dom[0]) if dom else None)

    def _jacobians(self, d, S, V):
        return self._code.jacobians(d, S, V)

    def _f_batch(self, D, S, V):
        d = D.T[:, :, None]            # (p, P, 1): the generated code broadcasts to (P, n, ...)
        check = getattr(self._code, "domain", None)
        outside = np.zeros(len(D), bool) if check is None else self._outside_batch(check(d, S, V)[0])
        return self._code.f(d, S, V), outside

    def _f_and_df_dd_batch(self, D, S, V):
        f, J, *dom = self._code.f_dd(D.T[:, :, None], S, V)
        return f, J, (self._outside_batch(dom[0]) if dom else np.zeros(len(D), bool))

    def _outside_batch(self, values):
        ok = (values >= self._code.DOMAIN_LOW) & (values <= self._code.DOMAIN_HIGH)
        return ~ok.all(axis=(1, 2))

    def _f_and_dv(self, d, S, V):
        return self._code.f_dv(d, S, V)

    def _f_and_ds(self, d, S, V):
        return self._code.f_ds(d, S, V)

    def _forward(self, d, S):
        fwd = getattr(self._code, "forward", None)
        return None if fwd is None else fwd(d, S)

    def _domain_violations(self, d, S, V):
        check = getattr(self._code, "domain", None)
        if check is None:
            return None
        return self._outside(check(d, S, V)[0])

    def _outside(self, values):
        # NaN compares False (and silently): a NaN value counts as outside.
        ok = (values >= self._code.DOMAIN_LOW) & (values <= self._code.DOMAIN_HIGH)
        return ~ok.all(axis=1)


# --------------------------------------------------------------------------- cache
def cache_key(mech: SymbolicMechanism) -> str:
    h = hashlib.sha256()
    for part in (GENERATOR_VERSION, type(mech).__qualname__, mech.source_text(), mech.cache_token(),
                 repr((mech.parameter_names, mech.input_names, mech.output_names))):
        h.update(part.encode())
        h.update(b"\0")
    return h.hexdigest()[:32]


def compiled_module(mech: SymbolicMechanism, generate=None) -> types.ModuleType:
    """The generated module of ``mech``: from memory, the disk cache, or derived anew.

    ``generate(mech) -> source`` writes the code on a cache miss (default:
    :func:`generate_source`; a mechanism may bring a faster generator of its own).
    """
    key = cache_key(mech)
    if key in _loaded:
        return _loaded[key]
    path = cache_dir() / f"{mech.name or 'mechanism'}_{key}.py"
    module = None
    if path.is_file():
        try:
            module = _load(path, key)
        except Exception:  # a corrupt cache entry is regenerated, not fatal
            module = None
    if module is None:
        source = (generate or generate_source)(mech)
        if _write_atomic(path, source):
            module = _load(path, key)
        else:
            module = types.ModuleType(f"mechcal_generated_{key}")
            exec(compile(source, f"<mechcal generated {mech.name}>", "exec"), module.__dict__)
    _loaded[key] = module
    return module


def _load(path: Path, key: str) -> types.ModuleType:
    spec = importlib.util.spec_from_file_location(f"mechcal_generated_{key}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _write_atomic(path: Path, text: str) -> bool:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.replace(tmp, path)
        return True
    except OSError:
        return False


# --------------------------------------------------------------------------- code generation
def symbols_of(mech: SymbolicMechanism):
    """sympy symbols for ``d``, ``s``, ``v`` keyed by name (real-valued)."""
    import sympy as sp

    def make(names):
        return {n: sp.Symbol(n, real=True) for n in names}

    return make(mech.parameter_names), make(mech.input_names), make(mech.output_names)


def derive(mech: SymbolicMechanism):
    """The expressions and their Jacobians: ``dict`` of sympy matrices."""
    import sympy as sp

    d, s, v = symbols_of(mech)
    f = sp.Matrix(mech.constraints(d, s, v))
    if f.shape[0] != len(mech.constraint_names):
        raise TypeError(f"{mech.name}: constraints() gave {f.shape[0]} expressions for "
                        f"{len(mech.constraint_names)} constraint names")
    out = {
        "f": f,
        "dd": f.jacobian(list(d.values())),
        "dv": f.jacobian(list(v.values())) if v else sp.zeros(f.shape[0], 0),
        "ds": f.jacobian(list(s.values())) if s else sp.zeros(f.shape[0], 0),
        "symbols": (d, s, v),
    }
    g = mech.outputs(d, s)
    if g is not None:
        out["forward"] = sp.Matrix(g)
    dom = mech.domain(d, s, v)
    if dom:
        out["domain"] = dom
    return out


def generate_source(mech: SymbolicMechanism) -> str:
    """Python source of the vectorised functions of ``mech``."""
    import sympy as sp

    ex = derive(mech)
    d, s, v = ex["symbols"]
    m = ex["f"].shape[0]
    p, q, r = len(d), len(v), len(s)
    lines = [
        f"# Generated by mechcal's symbolic helper for {mech.name!r}; do not edit.",
        "import numpy",
        f"EXPLICIT = {_is_explicit(ex['dv'], m, q)}",
        "",
    ]
    head = _unpack(d, s, v)
    lines += _function("f", head, [("f", ex["f"], (m,))])
    dd_outputs = [("f", ex["f"], (m,)), ("J", ex["dd"], (m, p))]
    if "domain" in ex:
        dd_outputs.append(("dom", sp.Matrix([e for e, _, _ in ex["domain"]]), (len(ex["domain"]),)))
    lines += _function("f_dd", head, dd_outputs)
    lines += _function("f_dv", head, [("f", ex["f"], (m,)), ("J", ex["dv"], (m, q))])
    lines += _function("f_ds", head, [("f", ex["f"], (m,)), ("J", ex["ds"], (m, r))])
    lines += _function("jacobians", head, [("f", ex["f"], (m,)), ("Jd", ex["dd"], (m, p)),
                                           ("Jv", ex["dv"], (m, q)), ("Js", ex["ds"], (m, r))])
    if "forward" in ex:
        lines += _function("forward", _unpack(d, s, {}),
                           [("V", ex["forward"], (q,))], args="d, S")
    if "domain" in ex:
        exprs = sp.Matrix([e for e, _, _ in ex["domain"]])
        low = [float(lo) for _, lo, _ in ex["domain"]]
        high = [float(hi) for _, _, hi in ex["domain"]]
        body = _function("_domain_values", head, [("values", exprs, (len(low),))])
        lines += body
        lines += [f"DOMAIN_LOW = numpy.array([{_floats(low)}])",
                  f"DOMAIN_HIGH = numpy.array([{_floats(high)}])",
                  "def domain(d, S, V):",
                  "    return _domain_values(d, S, V), DOMAIN_LOW, DOMAIN_HIGH", ""]
    return "\n".join(lines) + "\n"


def _floats(values) -> str:
    return ", ".join(repr(x) if np.isfinite(x) else ("-numpy.inf" if x < 0 else "numpy.inf")
                     for x in values)


def _is_explicit(dv, m, q) -> bool:
    import sympy as sp

    return m == q and dv == sp.eye(m)


def _unpack(d, s, v):
    out = []
    if d:
        out.append(f"    {', '.join(d)}, = d")
    for j, name in enumerate(s):
        out.append(f"    {name} = S[:, {j}]")
    for j, name in enumerate(v):
        out.append(f"    {name} = V[:, {j}]")
    # d may hold one design (p,) or a population (p, P, 1): then every output is (P, n, ...).
    first = next(iter(d), None)
    if first is None:
        out.append("    shape = (S.shape[0],)")
    else:
        out.append(f"    shape = (S.shape[0],) if numpy.ndim({first}) == 0 else "
                   f"numpy.broadcast_shapes(numpy.shape({first}), (S.shape[0],))")
    return out


def _function(fname, head, outputs, args="d, S, V"):
    """One vectorised function returning the given matrices (common subexpressions shared)."""
    import sympy as sp
    from sympy.printing.numpy import NumPyPrinter

    printer = NumPyPrinter({"fully_qualified_modules": True, "allow_unknown_functions": False})
    flat, where = [], []
    for k, (_, mat, _) in enumerate(outputs):
        for i in range(mat.shape[0]):
            for j in range(mat.shape[1]):
                e = mat[i, j]
                if e != 0:
                    flat.append(e)
                    where.append((k, i, j))
    replacements, reduced = sp.cse(flat, symbols=sp.numbered_symbols("_c"), order="none",
                                   optimizations="basic")
    # Out-of-domain poses give NaN, silently: the caller checks the domain and names them.
    body = [f"def {fname}({args}):", "  with numpy.errstate(all='ignore'):"]
    body += ["  " + line for line in head]
    for sym, e in replacements:
        body.append(f"      {sym} = {printer.doprint(e)}")
    for name, _, shape in outputs:
        body.append(f"      {name} = numpy.zeros(shape + {tuple(shape)!r})")
    for (k, i, j), e in zip(where, reduced):
        name, _, shape = outputs[k]
        idx = f"[..., {i}]" if len(shape) == 1 else f"[..., {i}, {j}]"
        body.append(f"      {name}{idx} = {printer.doprint(e)}")
    body.append(f"  return {', '.join(name for name, _, _ in outputs)}")
    body.append("")
    return body
