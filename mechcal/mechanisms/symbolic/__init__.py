"""The symbolic helper: sympy expressions in, cached vectorised numpy code out.

:class:`SymbolicMechanism` (:mod:`.base`) is the class to subclass; the code
generator is :mod:`.codegen` and the verified on-disk cache :mod:`.cache`.
"""

from .base import SymbolicMechanism
from .cache import GENERATOR_VERSION, cache_dir, cache_key, compiled_module
from .codegen import derive, generate_source, symbols_of

__all__ = ["SymbolicMechanism", "compiled_module", "cache_dir", "cache_key", "generate_source", "derive",
           "symbols_of", "GENERATOR_VERSION"]
