"""A robot described by its URDF, calibrated as corrections to the URDF's own joints (docs/urdf.md).

``mechanism: {name: urdf, design: robot.urdf, options: {base: LINK, tip: LINK}}``.
The chain runs from link ``base`` to link ``tip`` (:mod:`.model`); its
revolute, continuous and prismatic joints are the inputs, named as in the URDF,
in its units (rad, m).  Parameters, in this order:

* for each movable joint ``J``: ``J_x, J_y, J_z`` (m), the correction of its
  origin's translation (in its parent's frame), ``J_rx, J_ry, J_rz`` (rad), the
  correction of the origin's rotation (``Rz(J_rz) Ry(J_ry) Rx(J_rx)`` before the
  URDF's ``rpy``), and ``J_offset`` (rad or m), the joint's zero offset;
* the base frame ``base_x, base_y, base_z, base_rz, base_ry, base_rx``: where
  ``base`` stands in the measuring instrument's frame (``Trans Rz Ry Rx``);
* one measured point ``tool_x, tool_y, tool_z`` on the tip link (``markers: 1``,
  outputs ``x, y, z``; ``measure: pose`` adds the tool frame's orientation,
  outputs ``rx, ry, rz`` and parameters ``tool_rz, tool_ry, tool_rx``), or
  ``markers: K`` points ``marker1_x ... markerK_z`` (outputs ``x1 y1 z1 ... xK yK zK``).

Nominal values: the URDF's (every correction 0), the base frame at the
instrument's origin, the points from ``marker_points`` (else 0).  A data file
may lose a marker (motion capture): an empty cell drops that marker's three
equations for that pose.  The code is the shared serial-chain generator
(:mod:`mechcal.mechanisms.chain_code`), with the URDF's numbers as constants.
"""

from __future__ import annotations

import functools
import inspect
import sys
from dataclasses import replace
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import Field, model_validator

from ...core.design import Design
from ...core.frames import FramePoint, Frames
from ...errors import UserError
from ...hookspecs import hookimpl
from ...io.designs import ErrorRanges, FiniteFloat, options_of
from ...io.models import Model, validate
from ...io.urdf import parse_urdf, read_urdf
from ..chain_code import ChainKinematics
from ..chain_code.derive import derive_chain, generate_chain_source
from ..chain_code.tape import (
    BASE_NAMES,
    ROTATION_OUTPUTS,
    TOOL_NAMES,
    TOOL_ROTATION_NAMES,
    inline,
    rotation_vector_expressions,
)
from ..chain_code.tape import orientation_error as _orientation_error
from ..chain_code.tape import rodrigues as _rodrigues
from ..symbolic import SymbolicMechanism
from .chain import Constants, urdf_chain
from .model import check_names, extract_chain

__all__ = ["UrdfMechanism", "UrdfOptions", "MAX_MARKERS"]

#: Most markers on the tip link.
MAX_MARKERS = 64
#: Bump when the generated code of this plugin changes shape.
URDF_GENERATOR_VERSION = "1"
#: The simulator's manufacturing errors where the options give none.
DEFAULT_ERRORS = {"length_mm": [0.0, 0.5], "angle_rad": [0.0, 0.001]}

Point = Annotated[list[FiniteFloat], Field(min_length=3, max_length=3)]


class UrdfOptions(Model):
    """Design options of the ``urdf`` mechanism (``mechanism.options`` or ``--option KEY=VALUE``)."""

    base: str = Field(min_length=1)
    tip: str = Field(min_length=1)
    markers: int = Field(1, ge=1, le=MAX_MARKERS)
    marker_points: list[Point] | None = Field(None, max_length=MAX_MARKERS)
    measure: Literal["position", "pose"] = "position"
    #: Ranges of |manufacturing error| of the simulated machine (as a YAML design's manufacturing_errors).
    simulation_errors: ErrorRanges | None = None

    @model_validator(mode="after")
    def _consistent(self):
        if self.measure == "pose" and self.markers != 1:
            raise ValueError(f"measure: pose needs markers: 1 (the orientation of one tool frame), got "
                             f"markers: {self.markers}")
        points = self.marker_points
        if points is not None:
            if len(points) != self.markers:
                raise ValueError(f"marker_points: {len(points)} point(s) for markers: {self.markers}")
            for a in range(len(points)):
                for b in range(a):
                    if points[a] == points[b]:
                        raise ValueError(f"marker_points: points {b + 1} and {a + 1} are the same "
                                         f"{points[a]}: markers must be distinct")
        return self


@functools.lru_cache(maxsize=16)
def _parsed(text: str, sha256: str, source: str, base: str, tip: str):
    """The URDF text parsed and its chain (cached: results and studies build the same model often)."""
    doc = parse_urdf(text, source, sha256)
    return doc, extract_chain(doc.robot, base, tip, source)


class UrdfMechanism(ChainKinematics, SymbolicMechanism):
    """A serial chain of a URDF, its base frame and measured points (see the module docstring)."""

    name = "urdf"
    description = ("a robot's URDF from base to tip link: corrections of its joints' origins and zero "
                   "offsets, base frame, tool point or K markers, position or pose measured; m, rad")
    length_unit = "m"
    angle_unit = "rad"
    options_model = UrdfOptions

    def __init__(self, design):
        options = options_of(type(self), design)
        record = design.extras.get("urdf")
        if not isinstance(record, dict) or "text" not in record:
            raise UserError("the urdf mechanism reads its design from a URDF file (mechanism: {name: urdf, "
                            "design: robot.urdf, options: {base: LINK, tip: LINK}})", design.source)
        self.urdf = record
        self.document, self.chain = _parsed(record["text"], record.get("sha256"),
                                            record.get("source", design.source), options.base, options.tip)
        self.measure, self.markers = options.measure, options.markers
        self.point_parameters = _point_parameters(self.markers)
        self.parameters = _parameters(self.chain, self.point_parameters, self.measure)
        self.inputs = {j.name: "angle" if j.kind == "R" else "length" for j in self.chain.joints}
        self.outputs = dict.fromkeys(_position_outputs(self.markers) + (
            ROTATION_OUTPUTS if self.measure == "pose" else ()), "length")
        if self.measure == "pose":
            self.outputs.update(dict.fromkeys(ROTATION_OUTPUTS, "angle"))
        owners = {n: "an output" for n in self.outputs}
        owners.update(dict.fromkeys(BASE_NAMES, "the base frame"))
        owners.update({n: "a measured point" for names in self.point_parameters for n in names})
        owners.update(dict.fromkeys(TOOL_ROTATION_NAMES if self.measure == "pose" else (), "the tool frame"))
        check_names(self.chain, owners, record.get("source", design.source))
        pose = self.measure == "pose"
        self.frames = Frames(base=BASE_NAMES, points=tuple(
            FramePoint(outputs=outs, parameters=params,
                       rotation_outputs=ROTATION_OUTPUTS if pose else None,
                       rotation_parameters=TOOL_ROTATION_NAMES if pose else None)
            for outs, params in zip(_point_outputs(self.markers), self.point_parameters)))
        ranges = {j.name: j.limits for j in self.chain.joints if j.limits is not None}
        super().__init__(replace(design, input_ranges=ranges))

    # ------------------------------------------------------------------ the design
    @classmethod
    def read_design(cls, path, options):
        """The URDF file ``path`` with ``options`` (base, tip, markers, ...) as a design."""
        where = str(path)
        try:
            opts = validate(UrdfOptions, dict(options), None)
        except UserError as exc:
            raise exc._copy(key=f"options.{exc.key}" if exc.key else "options") from None
        doc = read_urdf(path)
        _, chain = _parsed(doc.text, doc.sha256, where, opts.base, opts.tip)
        points = _point_parameters(opts.markers)
        values = opts.marker_points or [[0.0, 0.0, 0.0]] * opts.markers
        nominal = dict.fromkeys(_parameters(chain, points, opts.measure), 0.0)
        for names, xyz in zip(points, values):
            nominal.update(zip(names, map(float, xyz)))
        extras = {"urdf": {"text": doc.text, "sha256": doc.sha256, "source": where,
                           "path": str(Path(path).resolve())},
                  "manufacturing_errors": dict(opts.simulation_errors or DEFAULT_ERRORS),
                  "description": f"URDF {where}: robot {doc.root.get('name')!r}, {chain.base} to {chain.tip}"}
        return Design(nominal=nominal, units={"length": "m", "angle": "rad"}, options=opts.model_dump(),
                      extras=extras, source=where)

    @classmethod
    def default_design(cls):
        raise UserError("the urdf mechanism has no default design: give the robot's URDF (design: robot.urdf "
                        "or --design robot.urdf) and its chain (options base and tip, or --option base=LINK "
                        "--option tip=LINK)")

    # ------------------------------------------------------------------ code generation
    def _derive(self, constants):
        def chain(mech, d, s, let):
            return urdf_chain(mech, d, s, let, constants)

        return derive_chain(self, chain, _point_outputs(self.markers),
                            ROTATION_OUTPUTS if self.measure == "pose" else None)

    def generate(self) -> str:
        constants = Constants()
        ex = self._derive(constants)
        title = (f"urdf plugin, {self.chain.base} to {self.chain.tip} of {self.urdf.get('sha256', '')[:16]}, "
                 f"{self.markers} point(s), measure {self.measure}")
        return generate_chain_source(ex, title, self.measure == "position", constants.values)

    def source_text(self) -> str:
        shared = "mechcal.mechanisms.chain_code"
        modules = [sys.modules[__name__]] + [sys.modules[f"{__name__}.{m}"] for m in ("chain", "model")] \
            + [sys.modules[f"{shared}.{m}"] for m in ("tape", "derive", "helpers")]
        return "\n".join(inspect.getsource(m) for m in modules)

    def cache_token(self) -> str:
        return (f"urdf={self.urdf.get('sha256')};base={self.chain.base};tip={self.chain.tip};"
                f"markers={self.markers};measure={self.measure};generator={URDF_GENERATOR_VERSION}")

    # ------------------------------------------------------------------ sympy model
    def constraint_expressions(self, d, s, v):
        """Measured minus computed points (and the orientation error), as sympy expressions."""
        kin = urdf_chain(self, d, s, inline, Constants(inline=True))
        f = [v[n] - p[j] for p, names in zip(kin["points"], _point_outputs(self.markers))
             for j, n in enumerate(names)]
        if self.measure == "pose":
            f += _orientation_error(kin["R"], _rodrigues(v, inline)["R"], inline)[0]
        return f

    def forward_expressions(self, d, s):
        """Forward kinematics: the measured points (and the tool frame's rotation vector)."""
        kin = urdf_chain(self, d, s, inline, Constants(inline=True))
        out = [x for p in kin["points"] for x in p]
        if self.measure == "pose":
            out += rotation_vector_expressions(kin["R"])
        return out

    def parameter_groups(self) -> dict:
        """The report's parameter table by joint (``J (revolute joint)``), then the base frame, the points."""
        out = {}
        for j in self.chain.joints:
            out.update(dict.fromkeys((f"{j.name}_{c}" for c in ("x", "y", "z", "rx", "ry", "rz", "offset")),
                                     f"{j.name} ({'revolute' if j.kind == 'R' else 'prismatic'} joint)"))
        out.update(dict.fromkeys(BASE_NAMES, "base frame (in the instrument's frame)"))
        for k, names in enumerate(self.point_parameters, start=1):
            out.update(dict.fromkeys(names, f"marker {k} (on {self.chain.tip})" if self.markers > 1
                                     else f"tool point (on {self.chain.tip})"))
        out.update(dict.fromkeys(TOOL_ROTATION_NAMES if self.measure == "pose" else (),
                                 f"tool frame (on {self.chain.tip})"))
        return out

    # ------------------------------------------------------------------ poses
    def random_inputs(self, n: int, rng) -> np.ndarray:
        """``n`` joint values drawn uniformly within the URDF's limits (continuous joints: [-pi, pi])."""
        lo = np.array([(j.limits or (-np.pi, np.pi))[0] for j in self.chain.joints])
        hi = np.array([(j.limits or (-np.pi, np.pi))[1] for j in self.chain.joints])
        return lo + (hi - lo) * rng.uniform(0.0, 1.0, (int(n), len(lo)))


def _point_parameters(markers: int) -> tuple:
    if markers == 1:
        return (TOOL_NAMES,)
    return tuple(tuple(f"marker{k}_{c}" for c in "xyz") for k in range(1, markers + 1))


def _point_outputs(markers: int) -> tuple:
    if markers == 1:
        return (("x", "y", "z"),)
    return tuple(tuple(f"{c}{k}" for c in "xyz") for k in range(1, markers + 1))


def _position_outputs(markers: int) -> tuple:
    return tuple(n for names in _point_outputs(markers) for n in names)


def _parameters(chain, points, measure) -> dict:
    out = {}
    for j in chain.joints:
        out.update(dict.fromkeys((f"{j.name}_x", f"{j.name}_y", f"{j.name}_z"), "length"))
        out.update(dict.fromkeys((f"{j.name}_rx", f"{j.name}_ry", f"{j.name}_rz"), "angle"))
        out[f"{j.name}_offset"] = "angle" if j.kind == "R" else "length"
    out.update(zip(BASE_NAMES, ("length",) * 3 + ("angle",) * 3))
    for names in points:
        out.update(dict.fromkeys(names, "length"))
    if measure == "pose":
        out.update(dict.fromkeys(TOOL_ROTATION_NAMES, "angle"))
    return out


@hookimpl
def mechcal_register(registry):
    registry.add_mechanism(UrdfMechanism)
