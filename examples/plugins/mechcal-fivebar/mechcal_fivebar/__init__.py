"""mechcal-fivebar: a planar five-bar parallel mechanism as a mechcal plugin.

mechcal imports this module through the entry point ``fivebar`` in the group
``mechcal`` (see ``pyproject.toml``) and calls the hooks marked
``@mechcal.hookimpl``.  Importing it is cheap: sympy is imported only when the
constraints are derived (once per code cache).
"""

from __future__ import annotations

import mechcal

from .fivebar import FiveBar

__version__ = "0.1.0"
__all__ = ["FiveBar"]


@mechcal.hookimpl
def mechcal_mechanisms():
    """The mechanisms this plugin adds (see mechcal.hookspecs)."""
    return [FiveBar]
