"""Reading a URDF robot description strictly: the XML tree first, then yourdfpy's model of it.

What a strict XML parse rejects is an error here, in one line naming the
file: a document that is not well-formed, a DOCTYPE (a DTD may declare
entities: none are expanded, none are fetched), an entity reference, a xacro
file (expand it with ``xacro`` first), a root element other than ``<robot>``,
a file over :data:`MAX_BYTES`.  yourdfpy's own loader would recover from a
broken document; it only sees the text once lxml has accepted it, and builds
neither meshes nor scene graphs.

:func:`read_urdf` gives the text (UTF-8), its SHA-256, the lxml tree (kept for
editing: :mod:`mechcal.io.urdf_write`) and the yourdfpy model.
"""

from __future__ import annotations

import hashlib
import io
import logging
from dataclasses import dataclass
from pathlib import Path

from ..errors import UserError
from .csvfile import one_line
from .userfiles import read_bytes

__all__ = ["MAX_BYTES", "UrdfDocument", "read_urdf", "parse_urdf", "strict_tree"]

#: Largest URDF read (bytes).
MAX_BYTES = 10 * 2**20
_XACRO = "xacro"


@dataclass(frozen=True)
class UrdfDocument:
    """A URDF read strictly.

    Attributes
    ----------
    text : str
        The file's text (UTF-8), as read.
    sha256 : str
        Of the file's bytes (of ``text`` encoded as UTF-8).
    source : str
        The file (for messages).
    root : lxml.etree._Element
        The ``<robot>`` element of the strict parse (comments kept).
    robot : yourdfpy.URDF
        yourdfpy's model (no meshes, no scene graph).
    """

    text: str
    sha256: str
    source: str
    root: object
    robot: object


def read_urdf(path) -> UrdfDocument:
    """Read and parse the URDF file ``path`` strictly (see the module docstring)."""
    where = str(path)
    raw = read_bytes(Path(path), where, what="URDF", limit=MAX_BYTES)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise UserError(f"not UTF-8 text (byte {exc.start}): a URDF is read as UTF-8", where) from None
    return parse_urdf(text, where, hashlib.sha256(raw).hexdigest())


def parse_urdf(text: str, where: str, sha256: str | None = None) -> UrdfDocument:
    """Parse URDF ``text`` strictly (the text of a file, or the copy results carry)."""
    raw = text.encode("utf-8")
    if len(raw) > MAX_BYTES:
        raise UserError(f"URDF of {len(raw)} bytes: at most {MAX_BYTES // 2**20} MiB", where)
    digest = hashlib.sha256(raw).hexdigest()
    if sha256 is not None and sha256 != digest:
        raise UserError(f"the URDF's text does not match its recorded SHA-256 ({sha256[:12]}...)", where)
    root = strict_tree(raw, where)
    return UrdfDocument(text, digest, where, root, _yourdfpy_model(raw, where))


def strict_tree(raw: bytes, where: str):
    """The ``<robot>`` element of ``raw`` parsed by lxml with no entity resolution, DTD or network."""
    from lxml import etree

    parser = etree.XMLParser(resolve_entities=False, no_network=True, load_dtd=False, dtd_validation=False,
                             huge_tree=False, recover=False, remove_comments=False, remove_pis=False)
    try:
        root = etree.fromstring(raw, parser)
    except etree.XMLSyntaxError as exc:
        line = getattr(exc, "lineno", None)
        msg = exc.msg if getattr(exc, "msg", None) else str(exc)
        raise UserError(f"not well-formed XML: {one_line(msg)}",
                        f"{where}: line {line}" if line else where) from None
    except ValueError as exc:         # e.g. an encoding declaration lxml refuses for bytes
        raise UserError(f"not an XML document lxml reads strictly ({one_line(exc)})", where) from None
    tree = root.getroottree()
    if tree.docinfo.doctype:
        raise UserError("the URDF has a DOCTYPE (a DTD may declare entities): not accepted; remove it",
                        where)
    for node in root.iter():
        if isinstance(node, etree._Entity):
            raise UserError(f"entity reference {node.text} (entities are not expanded): not accepted",
                            f"{where}: line {node.sourceline}")
        if isinstance(node.tag, str) and _is_xacro(node):
            raise UserError("a xacro file (xacro elements or ${...} expressions): expand it with xacro first",
                            f"{where}: line {node.sourceline}")
    if root.tag != "robot":
        raise UserError(f"the root element is <{root.tag}>, not <robot>: not a URDF", where)
    return root


def _is_xacro(node) -> bool:
    """An element or attribute in a xacro namespace, or a ``${...}`` expression (expanded xacro output
    keeps the namespace's declaration on ``<robot>``: that alone is no xacro file)."""
    if _XACRO in node.tag.partition("}")[0]:
        return True
    return any(_XACRO in key.partition("}")[0] or "${" in value for key, value in node.attrib.items())


def _yourdfpy_model(raw: bytes, where: str):
    """yourdfpy's URDF model of text that lxml accepted (no meshes, no scene graphs)."""
    import yourdfpy

    quiet = logging.getLogger("yourdfpy")
    level = quiet.level
    quiet.setLevel(logging.CRITICAL)        # its messages would be a second, unformatted report
    try:
        return yourdfpy.URDF.load(io.BytesIO(raw), build_scene_graph=False, build_collision_scene_graph=False,
                                  load_meshes=False, load_collision_meshes=False)
    except Exception as exc:   # yourdfpy raises KeyError, AttributeError, ValueError for a bad element
        raise UserError(f"yourdfpy cannot read this URDF ({type(exc).__name__}: {one_line(exc)}): a "
                        f"<link> or <joint> lacks a required element or attribute, or a number is bad",
                        where) from None
    finally:
        quiet.setLevel(level)
