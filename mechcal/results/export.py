"""Exporting loaded results: the calibrated design, a compensation table, a URDF (docs/commands.md).

* :func:`calibrated_design`: the design file of the calibrated machine (the
  design the fit started from, its nominal values replaced by the identified
  ones, in the mechanism's units): ``mechcal.load_mechanism(name, design=FILE)``
  builds the calibrated model;
* :func:`compensation_table`: on a regular grid over the positional outputs,
  what a controller that uses the nominal model adds to its target so that
  the machine reaches the target;
* :func:`urdf_joints`: a serial arm's calibrated MDH parameters as URDF joints.
"""

from __future__ import annotations

import math

import numpy as np

from ..core import units as _units
from ..core.rotations import matrix_to_rpy, rpy_to_matrix
from ..errors import DomainError, UserError, describe_rows
from ..io.exports import UrdfJoint
from ..stages.calibration.rebuild import plain
from .commanding import OutsideCompensation

#: Most nodes a table may have (a bound on the work a command line can ask for).
MAX_NODES = 2_000_000
#: Prismatic joints' URDF limits: the calibration poses' range, widened by this fraction of it.
LIMIT_MARGIN = 0.1


def calibrated_design(loaded) -> dict:
    """The calibrated design as a design-file mapping (what :func:`mechcal.io.designs.load_design` reads)."""
    mech, design = loaded.mechanism, loaded.design
    extras = dict(design.extras)
    out = {"description": f"{mech.name} calibrated by mechcal from {loaded.stored.path} "
                          f"(start design: {extras.get('description') or 'as recorded in the results'})",
           "units": {"length": mech.length_unit, "angle": mech.angle_unit},
           "nominal": {n: float(v) for n, v in zip(mech.parameter_names, loaded.d)}}
    for key in ("parameters", "inputs", "outputs"):
        if key in extras:
            out[key] = plain(extras[key])
    if mech.input_ranges:              # the travel limits, in the file's units (the mechanism's)
        out["input_ranges"] = {n: [float(lo), float(hi)] for n, (lo, hi) in mech.input_ranges.items()}
    out.update(plain(dict(design.options)))
    for key, value in extras.items():
        if key not in out and key != "description":
            out[key] = plain(value)
    return out


def decimals_of(*values, most: int = 9) -> int:
    """The fewest decimals (at most ``most``) that write every one of ``values`` exactly enough.

    A value counts as written by ``k`` decimals where rounding it to ``k`` moves
    it by less than ``1e-9`` of the largest magnitude: ``300`` needs 0,
    ``-99.30000000000001`` (float noise of ``-99.3``) 1, ``0.25`` 2.
    """
    size = max((abs(float(v)) for v in values), default=0.0) or 1.0
    for k in range(most + 1):
        if all(abs(round(float(v), k) - float(v)) <= 1e-9 * size for v in values):
            return k
    return most


def spaced_nodes(lo: float, hi: float, spacing: float, digits: int | None = None) -> np.ndarray:
    """Nodes ``lo + k·spacing`` below ``hi``, then ``hi`` itself: the whole range, end included.

    The last interval is shorter where the spacing does not divide the range
    (a node within ``1e-9`` of the spacing from ``hi`` is ``hi``).  The nodes are
    rounded to ``digits`` decimals (default: those of ``lo``, ``hi`` and the
    spacing), so that ``-99.3 + 150`` is ``50.7``, not ``50.70000000000002``.
    """
    digits = decimals_of(lo, hi, spacing) if digits is None else digits
    k = int(np.floor((hi - lo) / spacing + 1e-9))
    regular = lo + spacing * np.arange(k + 1)
    if hi - regular[-1] <= 1e-9 * spacing:
        regular = regular[:-1]
    return np.round(np.append(regular, hi), digits)


def _grid_axes(loaded, box, spacing, nodes):
    """The node values of each grid axis (the positional outputs), in the mechanism's units."""
    mech = loaded.mechanism
    cols = loaded.positional_outputs
    if len(cols) > 3:
        raise UserError(f"a table covers at most three positional outputs; {mech.name} has {len(cols)}")
    if box is None:
        region = loaded.region
        if region is None:
            raise UserError("the results do not record their calibration poses: give the grid's range")
        # The poses' box to a round number (a power of ten within the region's margin): a pin plate's
        # -550.0014 (measured) is the plate's -550.
        unit = 10.0 ** math.floor(math.log10(region.margin)) if region.margin > 0 else 0.0
        box = np.column_stack([region.lower, region.upper])
        if unit > 0:
            box = np.round(np.round(box / unit) * unit, max(0, -int(math.floor(math.log10(unit)))))
    box = np.asarray(box, float).reshape(len(cols), 2)
    if (box[:, 1] <= box[:, 0]).any():
        raise UserError("each range of the grid needs low < high", key="--range")
    if (spacing is None) == (nodes is None):
        raise UserError("give the grid's spacing or its number of nodes per axis (one of the two)",
                        key="--spacing")
    if nodes is not None:
        if any(int(k) > MAX_NODES for k in nodes):       # (before numpy's integers overflow)
            raise UserError(f"{max(nodes)} nodes on an axis: at most {MAX_NODES} in all", key="--nodes")
        counts = np.broadcast_to(np.asarray(nodes, int), (len(cols),))
        if (counts < 2).any():
            raise UserError("at least 2 nodes per axis", key="--nodes")
    else:
        if not (np.isfinite(spacing) and spacing > 0):
            raise UserError(f"the spacing must be a finite number > 0, got {spacing!r}", key="--spacing")
        # The regular nodes, and the range's end where the spacing does not divide it.
        steps = (box[:, 1] - box[:, 0]) / spacing
        with np.errstate(over="ignore"):
            total = float(np.prod(np.floor(steps + 1e-9) + 2))     # counted in floats first (no overflow)
        if not np.isfinite(total) or total > MAX_NODES:
            raise UserError(f"a spacing of {spacing!r} makes {total:.3g} nodes: at most {MAX_NODES} "
                            f"(a larger spacing)", key="--spacing")
        counts = np.floor(steps + 1e-9).astype(int) + 1 + (steps - np.floor(steps + 1e-9) > 1e-9)
    if float(np.prod(counts.astype(float))) > MAX_NODES:
        raise UserError(f"{' x '.join(map(str, counts))} nodes: at most {MAX_NODES} (a larger spacing)",
                        key="--spacing" if spacing is not None else "--nodes")
    if nodes is not None:
        return cols, [np.linspace(lo, hi, int(k)) for (lo, hi), k in zip(box, counts)]
    return cols, [spaced_nodes(lo, hi, spacing) for lo, hi in box]


def compensation_table(loaded, *, spacing=None, nodes=None, box=None, compensate: bool = True):
    """The correction on a regular grid over the positional outputs (mechanism units).

    At each node ``t`` the machine is commanded by the calibrated (and
    compensated) model, ``s = IK_cal(t)``; a controller that uses the nominal
    model reaches the same inputs when told to go to ``FK_nom(s)``.  The
    correction is ``c(t) = FK_nom(IK_cal(t)) - t``, per commanded output: the
    controller adds ``c(t)`` to its target ``t``.  To first order it is minus
    the nominal model's position error in the calibrated machine.

    Returns
    -------
    axes : list of str
        The grid's outputs (first varies fastest).
    grid : ndarray (N, k)
        The nodes.
    corrections : dict of str to ndarray (N,)
        ``d<output>`` per commanded output.
    held : dict
        The commanded outputs that are not grid axes, held at the calibration poses' median.
    outside : ndarray of bool (N,)
        Nodes outside the calibrated region (the calibration poses' hull, as
        :meth:`LoadedResults.command` flags targets): the model extrapolates there.
        All False where the results record no poses.
    """
    mech = loaded.mechanism
    if loaded.needs_start:
        raise UserError(f"{mech.name} has more inputs than commanded outputs: its inverse kinematics needs "
                        f"start values per node, so it has no compensation table")
    cols, axes_nodes = _grid_axes(loaded, box, spacing, nodes)
    mesh = np.meshgrid(*axes_nodes, indexing="ij")
    grid = np.column_stack([m.transpose(*range(len(cols) - 1, -1, -1)).ravel() for m in mesh])
    commanded = loaded.commanded_outputs
    T = np.full((len(grid), len(mech.output_names)), np.nan)
    T[:, cols] = grid
    held = {}
    V_cal = loaded.calibration_outputs
    for j in commanded:
        if j not in cols:
            value = 0.0 if V_cal is None else float(np.nanmedian(V_cal[:, j]))
            T[:, j] = value
            held[mech.output_names[j]] = value
    try:
        S = loaded.inputs_for(T, None, compensate)[0]
    except OutsideCompensation as exc:
        raise UserError(f"{len(exc.poses)} grid node(s) outside the region the compensation was fitted "
                        f"on: a smaller range (or --no-compensation)", key="--range") from None
    except DomainError as exc:
        raise UserError(f"{len(exc.poses)} grid node(s) outside the workspace of {mech.name} (e.g. "
                        f"{', '.join(f'{v:.6g}' for v in grid[exc.poses[0]])}): a smaller range",
                        key="--range") from None
    with np.errstate(all="ignore"):
        V_nom = mech.forward(loaded.d_nominal, S)
    bad = ~np.isfinite(V_nom[:, commanded]).all(axis=1)
    if bad.any():
        raise UserError(f"the nominal model has no forward kinematics at {int(bad.sum())} node(s) (rows "
                        f"{describe_rows(np.flatnonzero(bad))}): a smaller range", key="--range")
    corrections = {f"d{mech.output_names[j]}": V_nom[:, j] - T[:, j] for j in commanded}
    region = loaded.region
    outside = np.zeros(len(grid), bool) if region is None else ~region.inside(T)
    return [mech.output_names[j] for j in cols], grid, corrections, held, outside


# --------------------------------------------------------------------------- URDF
def urdf_joints(loaded) -> list:
    """The calibrated arm as URDF joints: ``base`` (fixed), ``joint1`` ... ``jointn``, ``tool`` (fixed).

    Link ``i`` of the modified DH chain is ``Rx(alpha) Tx(a) Rz(theta) Tz(d)``
    followed by the joint's motion about (along) its z axis, so joint ``i``'s
    origin is ``xyz = (a, -d sin(alpha), d cos(alpha))``, rotation
    ``Rx(alpha) Rz(theta)``; the base is ``Trans(base_x, base_y, base_z)
    Rz(base_rz) Ry(base_ry) Rx(base_rx)``: rpy ``(base_rx, base_ry, base_rz)``.
    Lengths in metres (URDF's unit), prismatic joints' values likewise.
    """
    mech = loaded.mechanism
    if mech.name != "serial_mdh":
        raise UserError(f"URDF is exported for serial arms (serial_mdh, urdf); these results are of "
                        f"{mech.name}")
    p = dict(zip(mech.parameter_names, loaded.d))
    to_m = _units.factor(mech.length_unit, "m")
    to_rad = _units.factor(mech.angle_unit, "rad")
    joints = [UrdfJoint("base", "fixed", "world", "base_link",
                        tuple(p[f"base_{k}"] * to_m for k in "xyz"),
                        tuple(p[f"base_r{k}"] * to_rad for k in "xyz"))]
    S = loaded.calibration_inputs
    parent = "base_link"
    for i, kind in enumerate(mech.joints, start=1):
        alpha, theta = p[f"alpha{i}"] * to_rad, p[f"theta{i}"] * to_rad
        a, d = p[f"a{i}"] * to_m, p[f"d{i}"] * to_m
        xyz = (a, -d * math.sin(alpha), d * math.cos(alpha))
        rpy = matrix_to_rpy(rpy_to_matrix(alpha, 0.0, 0.0) @ rpy_to_matrix(0.0, 0.0, theta))   # Rx Rz
        limits = None
        if kind == "P":
            lo, hi = ((-1.0, 1.0) if S is None else (float(S[:, i - 1].min()), float(S[:, i - 1].max())))
            pad = LIMIT_MARGIN * max(hi - lo, 1.0)
            limits = ((lo - pad) * to_m, (hi + pad) * to_m)
        joints.append(UrdfJoint(f"joint{i}", "continuous" if kind == "R" else "prismatic", parent,
                                f"link{i}", xyz, rpy, limits))
        parent = f"link{i}"
    rpy = (tuple(p[f"tool_r{k}"] * to_rad for k in "xyz") if mech.tool_orientation else (0.0, 0.0, 0.0))
    joints.append(UrdfJoint("tool", "fixed", parent, "tool", tuple(p[f"tool_{k}"] * to_m for k in "xyz"),
                            rpy))
    return joints
