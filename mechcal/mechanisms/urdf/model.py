"""The kinematic chain of a URDF from ``base`` to ``tip``: its movable joints, the fixed ones folded in.

Walking up from ``tip`` through each link's parent joint must reach
``base``.  Revolute, continuous and prismatic joints move; fixed joints are
constant transforms, folded into the next movable joint (``pre``) or, after
the last one, into the tip's frame (``post``).  A mimic joint, a floating or
planar joint, a link that is the child of two joints (a closed loop) on the
chain are refused with one line naming the joint or link.
"""

from __future__ import annotations

import difflib
import keyword
import re
from dataclasses import dataclass

import numpy as np

from ...core.names import RESERVED, normal_form_problem
from ...errors import UserError
from ...io.columns import OPTIONAL_COLUMNS
from ...io.orientation import form_columns

__all__ = ["ChainJoint", "Chain", "extract_chain", "check_names", "FILE_COLUMNS"]

MOVABLE = {"revolute": "R", "continuous": "R", "prismatic": "P"}
#: Column names a data file may have besides the mechanism's channels: the optional columns, a pose
#: measurement's rotation vector and the other orientation forms (io/columns.py, io/orientation.py).
FILE_COLUMNS = (*OPTIONAL_COLUMNS, "rx", "ry", "rz", *form_columns())
_SUFFIXES = ("x", "y", "z", "rx", "ry", "rz", "offset")


@dataclass(frozen=True)
class ChainJoint:
    """A movable joint of the chain (URDF units: m, rad).

    Attributes
    ----------
    name, urdf_type : str
        As in the URDF; ``kind`` is ``'R'`` (revolute, continuous) or ``'P'``.
    pre : ndarray (4, 4)
        The fixed joints between the previous movable joint's child (or
        ``base``) and this joint's parent link, multiplied out.
    origin : ndarray (4, 4)
        The joint's ``<origin>`` (``Trans(xyz) Rz(yaw) Ry(pitch) Rx(roll)``).
    axis : ndarray (3,)
        The joint's axis in its own frame, normalised.
    limits : (float, float) or None
        ``<limit lower upper>`` of a revolute or prismatic joint with ``lower < upper``.
    """

    name: str
    urdf_type: str
    kind: str
    pre: np.ndarray
    origin: np.ndarray
    axis: np.ndarray
    limits: tuple | None


@dataclass(frozen=True)
class Chain:
    """``base`` to ``tip``: the movable joints in order and the fixed transform after the last one."""

    base: str
    tip: str
    joints: tuple
    post: np.ndarray
    fixed: tuple          # names of the fixed joints folded in


def _link_hint(name, links) -> str:
    close = difflib.get_close_matches(str(name), links, n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def extract_chain(robot, base: str, tip: str, where: str) -> Chain:
    """The chain of yourdfpy's ``robot`` (a ``yourdfpy.URDF``) from link ``base`` to link ``tip``."""
    model = robot.robot
    links = [link.name for link in model.links]
    for key, name in (("base", base), ("tip", tip)):
        if name not in links:
            raise UserError(f"{name!r} is no link of the URDF{_link_hint(name, links)}", where,
                            key=f"options.{key}")
    seen, parents = set(), {}
    for joint in model.joints:
        if joint.name in seen:
            raise UserError(f"joint {joint.name!r} is declared twice in the URDF", where)
        seen.add(joint.name)
        parents.setdefault(joint.child, []).append(joint)
    if base == tip:
        raise UserError(f"tip {tip!r} is the base link: no joint between them", where, key="options.tip")
    path, link, visited = [], tip, {tip}
    while link != base:
        up = parents.get(link, [])
        if len(up) > 1:
            raise UserError(f"link {link!r} is the child of joints {up[0].name!r} and {up[1].name!r}: a "
                            f"closed loop, not supported", where)
        if not up:
            raise UserError(f"tip {tip!r} is not below base {base!r}: going up from the tip ends at the "
                            f"root link {link!r}", where, key="options.tip")
        joint = up[0]
        path.append(joint)
        link = joint.parent
        if link in visited:
            raise UserError(f"the joints above link {link!r} form a cycle: a closed loop, not supported",
                            where)
        visited.add(link)
    path.reverse()
    joints, fixed, pre = [], [], np.eye(4)
    for joint in path:
        origin = np.eye(4) if joint.origin is None else np.asarray(joint.origin, float)
        if joint.mimic is not None:
            raise UserError(f"joint {joint.name!r} mimics {joint.mimic.joint!r}: mimic joints on the chain "
                            f"are not supported", where)
        if joint.type == "fixed":
            pre = pre @ origin
            fixed.append(joint.name)
            continue
        if joint.type not in MOVABLE:
            raise UserError(f"joint {joint.name!r} is {joint.type!r}: only revolute, continuous, prismatic "
                            f"and fixed joints are supported on the chain", where)
        axis = np.asarray(joint.axis if joint.axis is not None else (1.0, 0.0, 0.0), float)
        norm = float(np.linalg.norm(axis)) if axis.shape == (3,) else 0.0
        if not (np.isfinite(norm) and norm > 1e-12):
            raise UserError(f"joint {joint.name!r}: its <axis> is not a direction", where)
        limits = None
        lim = joint.limit
        if joint.type != "continuous" and lim is not None and lim.lower is not None \
                and lim.upper is not None and lim.lower < lim.upper:
            limits = (float(lim.lower), float(lim.upper))
        if not np.isfinite(origin).all():
            raise UserError(f"joint {joint.name!r}: its <origin> is not finite", where)
        joints.append(ChainJoint(joint.name, joint.type, MOVABLE[joint.type], pre, origin, axis / norm,
                                 limits))
        pre = np.eye(4)
    if not joints:
        raise UserError(f"no revolute, continuous or prismatic joint between {base!r} and {tip!r}", where)
    if not np.isfinite(pre).all():
        raise UserError("a fixed joint's <origin> on the chain is not finite", where)
    return Chain(base, tip, tuple(joints), pre, tuple(fixed))


#: Names of the generated code's own intermediates start with "_".
_PRIVATE = re.compile(r"^_")


def check_names(chain: Chain, owners: dict, where: str) -> None:
    """Every joint's input and parameter names are identifiers, not reserved, and collide with nothing.

    ``owners``: the names already taken (outputs, base frame, tool or markers)
    and what owns each, e.g. ``{"base_x": "the base frame"}``.
    """
    taken = dict(owners)
    for name in FILE_COLUMNS:
        taken.setdefault(name, "a column of the data files")
    for name in RESERVED:
        taken.setdefault(name, "mechcal's generated code")
    for joint in chain.joints:
        name = joint.name
        if not name.isidentifier() or keyword.iskeyword(name) or _PRIVATE.match(name):
            raise UserError(f"joint {name!r}: its name is not an identifier (letters, digits and '_', not "
                            f"starting with a digit or '_'): rename the joint in the URDF", where)
        unnormal = normal_form_problem(name)
        if unnormal:
            raise UserError(f"joint {unnormal}: rename the joint in the URDF", where)
        own = [name] + [f"{name}_{k}" for k in _SUFFIXES]
        for n in own:
            if n in taken:
                what = "its name" if n == name else f"its parameter {n!r}"
                raise UserError(f"joint {name!r}: {what} collides with {taken[n]}: rename the joint in the "
                                f"URDF", where)
            taken[n] = f"joint {name!r}" if n == name else f"a parameter of joint {name!r}"
