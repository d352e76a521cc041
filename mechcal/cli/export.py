"""``mechcal export RESULTS_DIR --format design|table|urdf -o FILE`` (docs/commands.md)."""

from __future__ import annotations

from pathlib import Path

from ..errors import warn

FORMATS = ("design", "table", "urdf")


def add(sub) -> None:
    p = sub.add_parser("export", help="the calibrated machine as a design file, a compensation table or URDF",
                       description="design: the calibrated design file (mechcal.load_mechanism(name, "
                                   "design=FILE) builds the calibrated model); table: the correction a "
                                   "controller with the nominal model adds to its target, on a regular "
                                   "grid over the positional outputs; urdf: a serial arm's calibrated "
                                   "kinematics as URDF (metres, radians); of a urdf calibration, the "
                                   "robot's own URDF with its joints' origins calibrated, and "
                                   "FILE.frames.yaml (base frame, measured points).")
    p.add_argument("results", help="results directory of 'mechcal run'")
    p.add_argument("--format", "-f", required=True, choices=FORMATS)
    p.add_argument("--output", "-o", required=True, help="the file to write")
    grid = p.add_mutually_exclusive_group()
    grid.add_argument("--spacing", type=float,
                      help="table: the grid's spacing (the results' unit of the axes' kind: length, or angle "
                           "where every axis is one)")
    grid.add_argument("--nodes", type=int, nargs="+",
                      help="table: nodes per axis (one number, or one per axis)")
    p.add_argument("--range", type=float, nargs="+", metavar="LOW HIGH",
                   help="table: the grid's range per axis, low high for each (default: the box of the "
                        "calibration poses)")
    p.add_argument("--no-compensation", dest="compensate", action="store_false",
                   help="table: the calibrated model alone (ignore the results' compensation)")
    p.set_defaults(handler=_export)


def _export(args) -> int:
    from .._version import __version__
    from ..errors import UserError, checkpoint
    from ..io.atomic import atomic_files, atomic_write, writable_target
    from ..results.loaded import load_results

    out = Path(args.output)
    if not str(args.output).strip():
        raise UserError("the output file is an empty name", key="--output")
    if out.is_dir():
        raise UserError("is a directory: refusing to replace it", str(out), key="--output")
    if args.format != "table" and (args.spacing is not None or args.nodes or args.range):
        raise UserError(f"--spacing, --nodes and --range are for --format table, not {args.format}")
    checkpoint("reading")
    loaded = load_results(args.results)
    writable_target(out, "--output")             # not a directory, a device, or a file of the results
    source = (f"mechcal {__version__} export --format {args.format}: {loaded.mechanism.name}, results "
              f"{loaded.stored.path} (sha256 {loaded.stored.sha256[:16]})")
    data = _FORMATS[args.format](loaded, args, source)
    checkpoint("writing")
    if isinstance(data, list):               # several files, written as one: all or none
        atomic_files(data)
        print("Wrote " + " and ".join(str(path) for path, _ in data))
        return 0
    atomic_write(out, data)
    print(f"Wrote {args.output}")
    return 0


def _design(loaded, args, source) -> bytes:
    from ..io.exports import design_yaml
    from ..results.export import calibrated_design

    return design_yaml(calibrated_design(loaded), [
        source, f"the calibrated design: mechcal.load_mechanism({loaded.mechanism.name!r}, design=FILE)"
        if "mechanism_file_sha256" not in loaded.attrs else
        "the calibrated design: mechcal.load_mechanism(symbolic=MECHANISM_FILE, design=FILE)"])


def _table(loaded, args, source) -> bytes:
    import numpy as np

    from ..core import units as _units
    from ..errors import UserError
    from ..io.exports import OUTSIDE_COLUMN, table_csv
    from ..results.export import compensation_table, decimals_of

    mech = loaded.mechanism
    units = {"length": loaded.attrs.get("length_unit", mech.length_unit),
             "angle": loaded.attrs.get("angle_unit", mech.angle_unit)}
    # --range and --spacing are in the data's unit of the grid axes' kind (angles on an all-angle machine).
    kind = mech.output_kinds[loaded.positional_outputs[0]]
    to_mech = _units.factor(units[kind], mech.length_unit if kind == "length" else mech.angle_unit)
    k = len(loaded.positional_outputs)
    box = None
    if args.range is not None:
        if len(args.range) != 2 * k:
            raise UserError(f"--range needs low and high for each of the {k} grid axes "
                            f"({2 * k} numbers), got {len(args.range)}")
        box = [v * to_mech for v in args.range]
    nodes = args.nodes
    if nodes is not None and len(nodes) not in (1, k):
        raise UserError(f"--nodes: one number or one per grid axis ({k}), got {len(nodes)}")
    spacing = None if args.spacing is None else args.spacing * to_mech
    axes, grid, corrections, held, outside = compensation_table(loaded, spacing=spacing, nodes=nodes,
                                                                box=box, compensate=args.compensate)
    kinds = dict(zip(mech.output_names, mech.output_kinds))
    factor = {n: _units.factor(mech.length_unit if kinds[n] == "length" else mech.angle_unit,
                               units[kinds[n]]) for n in mech.output_names}
    grid = grid * np.array([factor[a] for a in axes])
    if args.spacing is not None:        # written with the decimals of the spacing and the range's ends
        grid = np.round(grid, decimals_of(args.spacing, *grid.min(axis=0), *grid.max(axis=0)))
    corrections = {c: v * factor[c[1:]] for c, v in corrections.items()}
    comments = [source, f"units: length={units['length']}, angle={units['angle']}",
                "grid: " + _grid_line(axes, grid, args.spacing, units[kind]),
                "correction d<output> = FK_nominal(IK_calibrated(target)) - target: what a controller that "
                "uses the nominal model adds to its target to reach it"]
    if held:
        comments.append("held: " + ", ".join(f"{n} = {v * factor[n]!r}" for n, v in held.items()))
    if outside.any():
        warn(f"{int(outside.sum())} of {len(grid)} nodes outside the calibrated region (the "
             f"calibration poses' {loaded.region.method}): the model extrapolates there; flagged "
             f"{OUTSIDE_COLUMN}", UserWarning)
    comments.append(f"{OUTSIDE_COLUMN}: 1 where the node lies outside the calibrated region (extrapolated)")
    return table_csv(axes, grid, {**corrections, OUTSIDE_COLUMN: outside.astype(float)}, comments)


def _grid_line(axes, grid, spacing, unit) -> str:
    """``xV, yV; 5 x 4 nodes, ...``: the axes, the nodes, and where the last interval is short."""
    import numpy as np

    nodes = [np.unique(grid[:, j]) for j in range(len(axes))]
    text = (f"{', '.join(axes)}; {' x '.join(str(len(n)) for n in nodes)} nodes, the first axis varying "
            f"fastest")
    if spacing is None:
        return text
    text += f"; spacing {spacing:g} {unit} from each axis' low end, the range's end a node"
    short = [f"{a} {n[-1] - n[-2]:g} {unit} ({n[-2]:g} to {n[-1]:g})" for a, n in zip(axes, nodes)
             if len(n) > 1 and n[-1] - n[-2] < spacing * (1 - 1e-9)]
    if short:
        text += "; the last interval shorter (the spacing does not divide the range): " + ", ".join(short)
    return text


def _urdf(loaded, args, source):
    from ..io.exports import urdf_xml
    from ..results.export import urdf_joints

    if loaded.mechanism.name == "urdf":      # the robot's own URDF, its origins calibrated
        from ..results.urdf_export import urdf_export

        return urdf_export(loaded, args.output, source)

    return urdf_xml(loaded.mechanism.name, urdf_joints(loaded), [
        source, "calibrated modified DH parameters: lengths in m, angles in rad; "
                "joint i's origin is Rx(alpha_i) Tx(a_i) Rz(theta_i) Tz(d_i)"])


_FORMATS = {"design": _design, "table": _table, "urdf": _urdf}
