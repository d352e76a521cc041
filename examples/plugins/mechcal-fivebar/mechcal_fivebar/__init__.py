"""mechcal-fivebar: a planar five-bar parallel mechanism as a mechcal plugin.

mechcal imports this module through the entry point ``fivebar`` in the group
``mechcal`` (see ``pyproject.toml``) and calls its ``mechcal_register`` hook
with a registrar.  Importing it is cheap: sympy is imported only when the
constraints are derived (once per code cache).
"""

from __future__ import annotations

from mechcal.plugin import hookimpl

from .fivebar import FiveBar

__version__ = "0.1.0"
__all__ = ["FiveBar"]


@hookimpl
def mechcal_register(registry):
    """Register what this plugin adds (see mechcal.hookspecs)."""
    registry.add_mechanism(FiveBar)
