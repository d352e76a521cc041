"""Plugins: discovery, the registry, the contract's checks, and building mechanisms.

What is checked, and when (the contract is :mod:`mechcal.hookspecs`):

at registration (every process that touches the registry; cheap: no mechanism is built)
    each class subclasses the base class of its kind and has a unique, valid
    ``name``; a mechanism's declarations, where the class has them, pass the
    one name validator (:mod:`mechcal.core.names`).  A class that fails is not
    registered: a PluginWarning names the plugin, its distribution and version,
    the class, and what is wrong.
at first use of a mechanism (:func:`mechanism_class`, so ``mechcal.load_mechanism``)
    the mechanism is built from its default design, its names are checked again
    (they may be set in ``__init__``) and :func:`check_shapes` evaluates it on a
    sample pose, for one design and a population.  A failure rejects it for the
    rest of the process: a PluginWarning and a :class:`PluginError` name the
    plugin, distribution and class.
``mechcal plugins --check NAME`` (:func:`check_plugin`)
    the first-use checks, then the Jacobians against central finite differences
    on a few sample poses at the default design, the constraints at those poses,
    and the agreement of the single-design, combined and population evaluations.
"""

from __future__ import annotations

from ..errors import PluginWarning
from .build import build_mechanism, check_shapes, load_mechanism
from .check import CheckReport, check_plugin, sample_poses
from .contract import PluginError, check_mechanism_names
from .registry import BUILTIN_PLUGINS, DISABLE_ENV, KINDS, PluginInfo, Registrar, Registry, refresh, registry

__all__ = ["registry", "refresh", "Registry", "Registrar", "PluginInfo", "PluginError", "KINDS",
           "BUILTIN_PLUGINS", "DISABLE_ENV", "PluginWarning", "mechanism_class", "objective_class",
           "optimizer_class", "build_mechanism", "load_mechanism", "check_shapes", "check_mechanism_names",
           "check_plugin", "CheckReport", "sample_poses"]


def mechanism_class(name: str) -> type:
    """The registered mechanism class called ``name`` (checked on first use)."""
    return registry().mechanism(name).cls


def objective_class(name: str) -> type:
    """The registered objective (error norm) class called ``name``."""
    return registry().objective_class(name)


def optimizer_class(name: str) -> type:
    """The registered optimizer class called ``name``."""
    return registry().optimizer_class(name)
