"""Writing a calibrated URDF: the robot's own file with its joints' ``<origin>`` replaced, nothing else.

The recorded URDF text is parsed strictly again (:func:`mechcal.io.urdf.strict_tree`)
and edited in its XML tree: the ``xyz`` and ``rpy`` attributes of the named
joints' ``<origin>`` elements change; every other element, attribute, comment
and their order stay as they were (a joint without ``<origin>`` gets one,
after its other children).  A comment before ``<robot>`` says where the file
comes from and how the base frame and the measured points are placed.
(yourdfpy's writer is not used: it drops transmissions, ``<gazebo>`` and
``ros2_control`` elements and comments.)
"""

from __future__ import annotations

import math

import yaml

from ..errors import UserError
from .urdf import strict_tree

__all__ = ["edited_urdf", "frames_yaml", "numbers"]


def numbers(values) -> str:
    """``"x y z"`` with each float in its shortest exact form."""
    out = []
    for v in values:
        v = float(v)
        if not math.isfinite(v):
            raise UserError(f"a calibrated value is not finite ({v!r}): nothing written")
        out.append(repr(v + 0.0))          # -0.0 -> 0.0
    return " ".join(out)


def edited_urdf(text: str, origins: dict, header, where: str) -> bytes:
    """``text`` with ``origins = {joint: (xyz, rpy)}`` written into those joints' ``<origin>``.

    ``header``: lines of the comment put before ``<robot>``.
    """
    from lxml import etree

    root = strict_tree(text.encode("utf-8"), where)
    joints = {j.get("name"): j for j in root.findall("joint")}
    for name, (xyz, rpy) in origins.items():
        joint = joints.get(name)
        if joint is None:
            raise UserError(f"the recorded URDF has no joint {name!r}", where)
        origin = joint.find("origin")
        if origin is None:
            origin = etree.SubElement(joint, "origin")
            last = joint[-2] if len(joint) > 1 else None
            if last is not None:                 # the indentation of its siblings
                origin.tail, last.tail = last.tail, (joint.text or "\n")
        origin.set("xyz", numbers(xyz))
        origin.set("rpy", numbers(rpy))
    # A comment may not hold "--".
    body = "\n".join("  " + line.replace("--format", "-f").replace("--", "- -") for line in header)
    comment = etree.Comment(f"\n{body}\n")
    # The nodes around <robot> one per line, the declaration as it was (lxml keeps no text between them).
    start = text.lstrip()
    parts = [start[:start.index("?>") + 2]] if start.startswith("<?xml") else []
    parts += [_node(n) for n in reversed(list(root.itersiblings(preceding=True)))]
    parts += [_node(comment), _node(root)] + [_node(n) for n in root.itersiblings()]
    return ("\n".join(parts) + "\n").encode("utf-8")


def _node(node) -> str:
    from lxml import etree

    return etree.tostring(node, encoding="unicode", with_tail=False)


def frames_yaml(record: dict, comments) -> bytes:
    """The frames file beside an exported URDF: the base frame and the measured points (YAML)."""
    head = "".join(f"# {c}\n" for c in comments)
    return (head + yaml.safe_dump(record, sort_keys=False, default_flow_style=None)).encode()
