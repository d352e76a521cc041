"""Mechanisms written in YAML: parameters, channels and constraint expressions as text.

A mechanism file declares the parameters (nominal value and kind), inputs,
outputs, optional named intermediate results, the constraints ``f(d, s, v)``
and, optionally, closed-form forward kinematics and domain bounds
(``docs/mechanisms.md``, "Mechanisms written in YAML", documents the format).

User text is never evaluated: the file is read by mechcal's YAML front end
(safe loader), its structure is checked by models (:mod:`.schema`), every
expression is parsed with :func:`ast.parse` and its tree checked against a
whitelist (:mod:`.expressions`); the sympy expressions are then built from the
checked trees (:mod:`.mechanism`), and the numpy code generated and cached
exactly as for the built-in mechanisms.
"""

from .expressions import CONSTANTS, FUNCTIONS
from .mechanism import YamlMechanism, load_symbolic_mechanism, symbolic_mechanism_class
from .schema import MechanismFile, read_mechanism_file

__all__ = ["load_symbolic_mechanism", "symbolic_mechanism_class", "read_mechanism_file",
           "MechanismFile", "YamlMechanism", "FUNCTIONS", "CONSTANTS"]
