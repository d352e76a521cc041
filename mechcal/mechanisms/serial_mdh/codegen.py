"""Code generation of the serial arm: its MDH chain through the shared chain code generator.

The derivatives come in closed form from how each parameter moves the distal
arm (:mod:`mechcal.mechanisms.chain_code.derive`), printed by mechcal's one
code generator.
"""

from __future__ import annotations

from ..chain_code.derive import derive_chain, generate_chain_source
from ..chain_code.tape import ROTATION_OUTPUTS
from .chain import _chain


def derive_serial(mech):
    """The tape and the output matrices (as lists of rows of sympy expressions)."""
    return derive_chain(mech, _chain, [("x", "y", "z")],
                        ROTATION_OUTPUTS if mech.measure == "pose" else None)


def generate_serial_source(mech) -> str:
    """Python source of the vectorised functions of ``mech``."""
    return generate_chain_source(derive_serial(mech), f"serial_mdh plugin, joints {''.join(mech.joints)}, "
                                 f"measure {mech.measure}", mech.measure == "position")
