"""Files of ``mechcal export`` (docs/commands.md): a design file, a compensation table, a URDF.

* :func:`design_yaml`: a design mapping as a design file that
  :func:`mechcal.io.designs.load_design` reads back (floats in their shortest
  exact form: the values load back bit for bit);
* :func:`table_csv`, :func:`read_table_csv`: a compensation table, the grid
  axes then the correction per output, ``# units:`` and the grid in comments;
* :func:`urdf_xml`: links and joints as URDF (metres, radians).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

from ..errors import UserError
from . import csvfile
from .csvwrite import csv_bytes
from .measurements import read_file_bytes, units_from_comments

__all__ = ["design_yaml", "table_csv", "read_table_csv", "Table", "urdf_xml", "UrdfJoint", "OUTSIDE_COLUMN"]


def design_yaml(mapping: dict, comments=()) -> bytes:
    """A design file: ``# comments``, then ``mapping`` (description, units, nominal, options, ...)."""
    import yaml

    head = "".join(f"# {c}\n" for c in comments)
    body = yaml.safe_dump(mapping, sort_keys=False, default_flow_style=None, allow_unicode=True, width=100)
    return (head + body).encode("utf-8")


@dataclass(frozen=True)
class Table:
    """A compensation table read back.

    Attributes
    ----------
    axes : tuple of str
        The grid's coordinates (output names), in the file's order.
    nodes : tuple of ndarray
        The node values of each axis (sorted), in the file's length unit.
    corrections : dict of str to ndarray
        The correction of each output, on the grid (``shape = [len(n) for n in nodes]``).
    units : dict
        The file's ``# units:``.
    """

    axes: tuple
    nodes: tuple
    corrections: dict
    units: dict

    def interpolate(self, points) -> dict:
        """The corrections at ``points (n, k)`` (the axes' order), by linear interpolation on the grid."""
        from scipy.interpolate import RegularGridInterpolator

        P = np.atleast_2d(np.asarray(points, float))
        return {name: RegularGridInterpolator(self.nodes, values, method="linear")(P)
                for name, values in self.corrections.items()}


#: The compensation table's flag of nodes outside the calibrated region (not a correction).
OUTSIDE_COLUMN = "outside_calibrated"


def table_csv(axes, grid, corrections: dict, comments=()) -> bytes:
    """The table: the axes' columns (``grid (N, k)``), then ``corrections`` (name -> ``(N,)``)."""
    columns = {name: grid[:, j] for j, name in enumerate(axes)}
    columns.update(corrections)
    return csv_bytes(columns, comments)


def read_table_csv(path) -> Table:
    """Read a compensation table written by :func:`table_csv` (``mechcal export --format table``).

    The axis columns are those named on the ``# grid:`` comment; every other
    column is a correction.  The rows must be a full regular grid.
    """
    where = str(path)
    raw, _ = read_file_bytes(path, where)
    table = csvfile.read_table(raw, where, lambda header, line: dict.fromkeys(header, csvfile.FLOAT))
    grid_line = next((t for _, t in table.comments if t.lstrip("# ").startswith("grid:")), None)
    if grid_line is None:
        raise UserError("no '# grid: AXIS, ...' comment: not a compensation table of mechcal export", where)
    axes = tuple(a.strip() for a in grid_line.lstrip("# ").split(":", 1)[1].split(";")[0].split(","))
    values = {name: np.concatenate([csvfile.values(c) for c in table.chunks[name]]) for name in table.chunks}
    missing = [a for a in axes if a not in values]
    if missing:
        raise UserError(f"the grid's axis column(s) {', '.join(missing)} are missing", where)
    nodes = tuple(np.unique(values[a]) for a in axes)
    shape = tuple(len(n) for n in nodes)
    if int(np.prod(shape)) != table.n:
        raise UserError(f"{table.n} rows are not the full grid of {' x '.join(map(str, shape))} nodes", where)
    index = tuple(np.searchsorted(n, values[a]) for n, a in zip(nodes, axes))
    corrections = {}
    for name in values:
        if name in axes or name == OUTSIDE_COLUMN:
            continue
        grid = np.full(shape, np.nan)
        grid[index] = values[name]
        corrections[name] = grid
    if any(np.isnan(g).any() for g in corrections.values()):
        raise UserError("the rows do not cover every node of the grid once", where)
    return Table(axes, nodes, corrections, units_from_comments(table.comments, where))


@dataclass(frozen=True)
class UrdfJoint:
    """One URDF joint: ``kind`` (``fixed``, ``continuous``, ``revolute``, ``prismatic``), its parent and
    child links, the origin ``xyz`` (m) and ``rpy`` (rad), and the limits ``(lower, upper)`` or None."""

    name: str
    kind: str
    parent: str
    child: str
    xyz: tuple
    rpy: tuple
    limits: tuple | None = None


def urdf_xml(robot: str, joints, comments=()) -> bytes:
    """A URDF robot of ``joints`` (:class:`UrdfJoint`, parents first), every link declared once."""
    root = ET.Element("robot", name=robot)
    links = []
    for j in joints:
        for link in (j.parent, j.child):
            if link not in links:
                links.append(link)
    for link in links:
        ET.SubElement(root, "link", name=link)
    for j in joints:
        el = ET.SubElement(root, "joint", name=j.name, type=j.kind)
        ET.SubElement(el, "parent", link=j.parent)
        ET.SubElement(el, "child", link=j.child)
        ET.SubElement(el, "origin", xyz=" ".join(map(repr, map(float, j.xyz))),
                      rpy=" ".join(map(repr, map(float, j.rpy))))
        if j.kind != "fixed":
            ET.SubElement(el, "axis", xyz="0 0 1")
        if j.limits is not None:
            ET.SubElement(el, "limit", lower=repr(float(j.limits[0])), upper=repr(float(j.limits[1])),
                          effort="0", velocity="0")
    ET.indent(root)
    head = '<?xml version="1.0" encoding="utf-8"?>\n' + "".join(f"<!-- {c} -->\n" for c in comments)
    return (head + ET.tostring(root, encoding="unicode") + "\n").encode("utf-8")
