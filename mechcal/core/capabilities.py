"""What a mechanism may do beyond its constraints: every optional capability, declared with a default.

A mechanism has its constraints (``evaluate``) and, where it can do more, says
so by overriding one of these (as xarray's backend entry points declare what
they support); :meth:`Capabilities.capabilities` lists which it does, and
``mechcal plugins --check NAME`` prints the list.  The engine never looks a
capability up by name: it calls these and takes the default's answer (None,
or empty) as "not supported".

===========================  =====================================================
``gauge_directions(d)``      self-calibration: the parameter motions the machine's
                             own sensors cannot see, by name (:mod:`mechcal.core.gauge`)
``invariants(d)``            the quantities those motions leave unchanged, by name
``random_poses(n, rng)``     outputs ``(n, q)`` drawn over the design's workspace
                             (``--targets random``, studies, pose selection)
``error_axes()``             the axes of the compensation stage's extended model
                             (guide straightness, drive errors)
``parameter_groups()``       labels of the parameters, grouping the report's table
``frames``                   the base frame and measured points (the closed-form start)
``input_ranges``             travel limits of the inputs (commanding refuses beyond them)
``read_design(path, opts)``  a design file in the mechanism's own format (a URDF)
``unmodelled_supported``     the unmodelled errors the simulator can give the machine
``forward_kinematics``       closed-form outputs for inputs (else Newton)
``inverse_kinematics``       closed-form inputs for outputs (else Newton)
===========================  =====================================================
"""

from __future__ import annotations

from typing import Any, ClassVar


def default_capability(method):
    """Mark ``method`` as the default of a capability: a mechanism that keeps it does not support it."""
    method._mechcal_default = True
    return method


class Capabilities:
    """The optional capabilities of :class:`~mechcal.core.mechanism.Mechanism`, with their defaults."""

    #: Names of the unmodelled errors (:class:`mechcal.simulation.UnmodelledErrors`) the simulator can
    #: give this mechanism's machines.
    unmodelled_supported: ClassVar[tuple] = ()

    #: The workspace ``random_poses`` draws from, as ``(low, high)`` per output (or None): for the record.
    workspace: ClassVar[Any] = None

    @property
    def input_ranges(self) -> dict:
        """Travel limits ``name -> (low, high)`` in the mechanism's units (the design's ``input_ranges``)."""
        from . import units as _units

        design = self.design
        units = design.input_range_units or design.units
        kinds = dict(zip(self.input_names, self.input_kinds))
        out = {}
        for name, (lo, hi) in (design.input_ranges or {}).items():
            unit = self.units_of((kinds[name],))[0]
            f = _units.factor(units.get(kinds[name], unit), unit)
            out[name] = (float(lo) * f, float(hi) * f)
        return out

    @default_capability
    def gauge_directions(self, d) -> dict | None:
        """``{name: direction (p,)}``: parameter motions the mechanism's own sensors cannot see at ``d``
        (self-calibration's gauge), or None."""
        return None

    @default_capability
    def invariants(self, d) -> dict | None:
        """``{name: (value, kind)}``: quantities the gauge motions leave unchanged at ``d``, or None."""
        return None

    @default_capability
    def random_poses(self, n: int, rng) -> Any:
        """``(n, q)`` outputs drawn over the design's workspace with the generator ``rng``, or None."""
        return None

    @default_capability
    def error_axes(self) -> Any:
        """The :class:`~mechcal.core.compensation.extended.ErrorAxes` of the extended model, or None."""
        return None

    @default_capability
    def parameter_groups(self) -> dict | None:
        """``{parameter name: label}``: how reports group the parameters (a robot's by joint), or None."""
        return None

    #: (name, how to tell, what it is for): the list ``capabilities()`` and ``plugins --check`` give.
    CAPABILITIES: ClassVar[tuple] = (
        ("gauge_directions", "method", "the gauge of a self-calibration, by name"),
        ("invariants", "method", "gauge-invariant quantities with standard errors"),
        ("random_poses", "method", "random targets over the design's workspace"),
        ("error_axes", "method", "the compensation stage's extended model"),
        ("parameter_groups", "method", "the report's parameters grouped (a robot's by joint)"),
        ("frames", "attribute", "the closed-form start (base frame, measured points)"),
        ("input_ranges", "attribute", "travel limits of the inputs"),
        ("read_design", "method", "a design file in its own format"),
        ("unmodelled_supported", "attribute", "unmodelled errors the simulator gives its machines"),
        ("forward_kinematics", "method", "closed-form forward kinematics (else Newton)"),
        ("inverse_kinematics", "method", "closed-form inverse kinematics (else Newton)"),
    )

    def supports(self, name: str) -> bool:
        """Whether the mechanism has the capability ``name`` (one of :attr:`CAPABILITIES`)."""
        return self.capabilities()[name][0]

    def capabilities(self) -> dict:
        """``{name: (supported, what it is for)}`` of every optional capability."""
        out = {}
        for name, how, what in self.CAPABILITIES:
            value = getattr(self, name)  # every name has a default
            supported = not getattr(value, "_mechcal_default", False) if how == "method" else bool(value)
            out[name] = (supported, what)
        return out


__all__ = ["Capabilities", "default_capability"]
