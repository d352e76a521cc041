"""The compiled evaluator: the generated code's loop variant compiled by numba, one design at a time.

Every generated function ``f``, ``f_dd``, ... has a twin ``_loop_f``, ...
(:func:`.codegen.loop_function`, kept as text ``_LOOP_f``, ... so that the
numpy path does not pay for compiling it): the same assignments on one
pose's scalars inside one loop over the poses.  With numba installed (``pip install
mechcal[fast]``) and chosen, a call with one design ``(p,)`` runs the
compiled loop, and a population ``(p, P, 1)`` (the vectorised code's layout of
``P`` designs) the population's twin ``_loop_pop_f``, ...: the same body once per
design, without the vectorised code's one temporary array per intermediate.
For 50-100 poses the loop does the work of hundreds of small numpy operations
without their per-call overhead (benchmarks/bench_evaluator.py; the numbers in
docs/architecture.md).

The choice is the environment variable ``MECHCAL_EVALUATOR``: ``numpy`` (the
default), ``compiled`` (an error without numba) or ``auto`` (compiled where
numba imports, numpy otherwise).  numpy is the default because numba costs
start-up: ``import numba`` and loading the cached machine code add about 2 s
to every process, compiling a mechanism's code the first time 10-60 s; a
compiled call saves a fraction of a millisecond.  It pays for long jobs
(studies, Monte Carlo, 10^4 poses and more), not for one calibration.  numba
keeps the machine code next to the generated module (``<cache>/__pycache__``,
or ``$NUMBA_CACHE_DIR``): a warm start loads it instead of compiling.  Code
numba cannot compile (a function a mechanism file uses that numba lacks) runs
on numpy, with one warning.
"""

from __future__ import annotations

import os
import sys
import types

import numpy as np

from ...errors import UserError, warn

__all__ = ["ENV", "Evaluator", "choice", "evaluator", "loop_functions", "numba_available"]

#: The environment variable that chooses the evaluator.
ENV = "MECHCAL_EVALUATOR"
_CHOICES = ("auto", "numpy", "compiled")

_evaluators: dict[tuple[str, str], "Evaluator"] = {}


def numba_available() -> bool:
    """Whether numba imports (the optional extra ``mechcal[fast]``)."""
    try:
        import numba  # noqa: F401
    except Exception:          # not installed, or broken (an llvmlite that does not load): numpy then
        return False
    return True


def choice() -> str:
    """``"numpy"`` or ``"compiled"``: what ``$MECHCAL_EVALUATOR`` asks for, on this installation."""
    value = (os.environ.get(ENV) or "numpy").strip().lower()
    if value not in _CHOICES:
        raise UserError(f"{ENV}: unknown evaluator {value!r} (known: {', '.join(_CHOICES)})")
    if value == "numpy":
        return "numpy"
    if numba_available():
        return "compiled"
    if value == "compiled":
        raise UserError(f"{ENV}=compiled needs numba: pip install 'mechcal[fast]' (or set {ENV}=numpy)")
    return "numpy"


def evaluator(module: types.ModuleType, kind: str | None = None):
    """The generated ``module`` as called by a mechanism: itself (numpy) or an :class:`Evaluator`.

    ``kind``: ``"numpy"`` or ``"compiled"``; default :func:`choice`.  One
    evaluator per module and kind (compiled once per process).
    """
    kind = choice() if kind is None else kind
    if kind == "numpy" or not any(name.startswith("_LOOP_") for name in vars(module)):
        return module
    key = (module.__name__, kind)
    if key not in _evaluators:
        _evaluators[key] = Evaluator(module)
    return _evaluators[key]


class Evaluator:
    """A generated module whose functions run numba's compiled loops for one design or a population.

    Attributes not compiled (``EXPLICIT``, ``DOMAIN_LOW``, ...) are the
    module's; ``numpy_module`` is the module itself.
    """

    def __init__(self, module: types.ModuleType):
        import numba

        self.numpy_module = module
        self._failed = False
        path = getattr(module, "__file__", None)
        # numba caches machine code keyed by the source file: only for a module stored on disk.
        cache = bool(path) and os.path.isfile(path)
        loops = loop_functions(module, lambda fn: numba.njit(fn, cache=cache, error_model="numpy"))
        for target, jit in loops.items():
            if not target.startswith("pop_"):
                population = loops.get(f"pop_{target}")
                setattr(self, target, self._dispatch(getattr(module, target), jit, population))
        if "_domain_values" in loops:
            low, high = module.DOMAIN_LOW, module.DOMAIN_HIGH
            self.domain = lambda d, S, V: (self._domain_values(d, S, V), low, high)

    def __getattr__(self, name):
        return getattr(self.numpy_module, name)

    def _dispatch(self, vectorised, jit, population=None):
        from numba.core.errors import NumbaError

        compiled = [False]      # the fast path only once this function has compiled without error
        # The population's loop compiles on its first call: if numba cannot compile it, populations
        # run on numpy from then on (the one-design loop, compiled or not, is unaffected).
        many_failed = [population is None]

        def call(d, *arrays):
            if compiled[0] and not self._failed and _as_compiled_takes(d, arrays):
                return jit(d, *arrays)        # the solver's own arrays: straight to the machine code
            d = np.asarray(d, dtype=float)
            arrays = [np.asarray(a) for a in arrays]
            # One design (p,), or a population as the vectorised code takes it (p, P, 1), with a row of
            # V per row of S; anything else (broadcasting) on numpy.
            one = d.ndim == 1
            many = not many_failed[0] and d.ndim == 3 and d.shape[2] == 1
            if (not (one or many) or self._failed or any(a.ndim != 2 for a in arrays)
                    or any(len(a) != len(arrays[0]) for a in arrays)):
                return vectorised(d, *arrays)
            arrays = [np.ascontiguousarray(a, dtype=float) for a in arrays]
            try:
                out = (jit(np.ascontiguousarray(d), *arrays) if one
                       else population(np.ascontiguousarray(d[:, :, 0].T), *arrays))
                compiled[0] = compiled[0] or one
                return out
            except NumbaError as exc:       # a function numba lacks: numpy from now on
                if many:
                    many_failed[0] = True
                else:
                    self._failed = True
                first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
                where = getattr(self.numpy_module, "__file__", None) or self.numpy_module.__name__
                what = "a population's loop" if many else "this mechanism's code"
                warn(f"{where}: the compiled evaluator cannot compile {what} ({first}); "
                     f"using numpy{' for populations' if many else ''}", RuntimeWarning)
                return vectorised(d, *arrays)

        call.__name__ = call.__qualname__ = getattr(vectorised, "__name__", "call")
        return call


def _as_compiled_takes(d, arrays) -> bool:
    """Whether ``d`` and ``arrays`` are as a compiled loop takes them, unconverted: one C-contiguous
    float design ``(p,)`` and 2-D C-contiguous float arrays of one length."""
    if type(d) is not np.ndarray or d.ndim != 1 or d.dtype != np.float64 or not d.flags.c_contiguous:
        return False
    n = None
    for a in arrays:
        if (type(a) is not np.ndarray or a.ndim != 2 or a.dtype != np.float64
                or not a.flags.c_contiguous or (n is not None and len(a) != n)):
            return False
        n = len(a)
    return True


def loop_functions(module: types.ModuleType, wrap) -> dict:
    """``{name: wrap(_loop_<name>)}`` of a generated module (from its texts ``_LOOP_<name>``).

    ``wrap`` is ``numba.njit(...)`` for the evaluator; the identity runs the
    loops as plain Python (slow; the tests do, to check the loop code where
    numba is not installed).  The loops' globals are the module's, with each
    name of ``LOOP_HELPERS`` bound to ``wrap(<name>__scalar)`` (else
    ``wrap(<name>)``), in a module of its own registered in ``sys.modules``:
    numba imports it back when it loads cached machine code.
    """
    loops = types.ModuleType(f"{module.__name__}_loops")
    space = loops.__dict__
    space.update({k: v for k, v in vars(module).items() if not k.startswith("__")})
    space["__file__"] = getattr(module, "__file__", None)
    sys.modules[loops.__name__] = loops

    def bound(fn, name):
        return wrap(types.FunctionType(fn.__code__, space, name))

    for name in getattr(module, "LOOP_HELPERS", ()):
        space[name] = bound(space.get(f"{name}__scalar", space[name]), name)
    out = {}
    for name, text in vars(module).items():
        if name.startswith("_LOOP_"):
            target = name[len("_LOOP_"):]
            # (named by the module's file: numba keys its cache by the file and the function's name)
            exec(compile(text, space["__file__"] or "<generated loops>", "exec"), space)  # noqa: S102
            out[target] = bound(space[f"_loop_{target}"], f"_loop_{target}")
            if f"_loop_pop_{target}" in space:        # the population's loop (compiled when first called)
                out[f"pop_{target}"] = bound(space[f"_loop_pop_{target}"], f"_loop_pop_{target}")
    return out
