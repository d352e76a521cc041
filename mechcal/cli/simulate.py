"""``mechcal simulate``: a synthetic dataset and its truth file, written as a pair."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from ..errors import DomainError, UserError, describe_rows
from .options import add_option_argument, build, parse_options


def add(sub) -> None:
    sim = sub.add_parser("simulate", help="write a synthetic dataset and its truth file")
    sim.add_argument("--mechanism", "-m", required=True,
                     help="a registered mechanism (mechcal plugins lists them) or a mechanism file (.yaml)")
    sim.add_argument("--design", help="design YAML (default: the mechanism's own; a file without "
                                      "'nominal' changes the packaged design's options or sections only)")
    add_option_argument(sim)
    sim.add_argument("--targets", metavar="KIND|FILE",
                     help="where the machine is sent: pin_plate (default), grid, random, lines, or a CSV "
                          "file of targets (a column per output, a '# units:' comment; e.g. chosen poses)")
    sim.add_argument("--inputs", metavar="FILE",
                     help="drive the machine to given inputs instead: a CSV file with a column per input "
                          "and a '# units:' comment; the outputs are the true machine's forward kinematics")
    sim.add_argument("--nx", type=int, default=50, help="grid points along the first output")
    sim.add_argument("--ny", type=int, default=50, help="grid points along the second output")
    sim.add_argument("--n", "--count", dest="n", type=int, default=100, metavar="N",
                     help="--targets random: number of targets")
    sim.add_argument("--lines-h", type=int, default=3, metavar="N",
                     help="--targets lines: number of horizontal lines (along the first output)")
    sim.add_argument("--lines-v", type=int, default=3, metavar="N",
                     help="--targets lines: number of vertical lines (along the second output)")
    sim.add_argument("--line-points", type=int, default=50, metavar="N",
                     help="--targets lines: points per line")
    sim.add_argument("--x", type=float, nargs=2, metavar=("LOW", "HIGH"),
                     help="range of the first output (mechanism units; default: the pin plate's); "
                          "a mechanism with random_poses draws --targets random from its workspace")
    sim.add_argument("--y", type=float, nargs=2, metavar=("LOW", "HIGH"),
                     help="range of the second output (default: the pin plate's)")
    sim.add_argument("--noise", default="2um",
                     help="noise of the length outputs, 1 sigma, with unit (e.g. 2um)")
    sim.add_argument("--angle-noise", default="5urad",
                     help="noise of the angle outputs (an orientation, a joint encoder), 1 sigma, with unit")
    sim.add_argument("--unmeasured", metavar="OUTPUTS",
                     help="self-calibration data: 'outputs' (all) or a comma-separated list of outputs "
                          "the file leaves out (e.g. xV,yV); the truth file still has the machine")
    sim.add_argument("--encoder-noise", default="0",
                     help="input noise, 1 sigma, with a unit of the inputs' kind (e.g. 0.5um, 2urad)")
    sim.add_argument("--machine-seed", type=int, default=1, help="seed of the manufacturing errors")
    sim.add_argument("--seed", type=int, default=0, help="seed of the measurement noise")
    sim.add_argument("--output", "-o", required=True, help="CSV file to write (truth: FILE.truth.yaml)")
    um = sim.add_argument_group("unmodelled errors of the true machine (not in the calibration model; "
                                "default none; see docs/data.md)")
    um.add_argument("--guide-bow", default="0um", metavar="LENGTH",
                    help="bow of each guide, half a sine over the travel (e.g. 8um)")
    um.add_argument("--guide-wave", default="0um", metavar="LENGTH",
                    help="waviness amplitude of each guide (e.g. 1.5um)")
    um.add_argument("--guide-wave-pitch", default="200mm", metavar="LENGTH",
                    help="waviness wavelength (default 200mm)")
    um.add_argument("--drive-error", default="0um", metavar="LENGTH",
                    help="periodic drive/encoder error amplitude (e.g. 1um)")
    um.add_argument("--drive-pitch", default="25mm", metavar="LENGTH",
                    help="period of the drive error along the travel (default 25mm)")
    um.add_argument("--joint-play", default="0um", metavar="LENGTH",
                    help="radius of a random per-pose spindle displacement (e.g. 0.5um)")
    sim.set_defaults(handler=_simulate)


def _simulate(args) -> int:
    import hashlib

    import numpy as np
    import yaml

    from .. import simulation as simmod
    from ..api import load_mechanism
    from ..io.atomic import atomic_files, writable_target
    from ..io.measurements import measurements_csv

    _check_counts(args)
    if not args.output.strip():
        raise UserError("empty: give a file name", "--output")
    mech = _mechanism(args, load_mechanism)
    L = mech.length_unit
    # Every level is checked, also one this machine has no channel for (--angle-noise without angles).
    noise = simmod.parse_level(args.noise, "length", L, "--noise")
    angle_noise = simmod.parse_level(args.angle_noise, "angle", mech.angle_unit, "--angle-noise")
    enc, enc_unit = _input_noise(mech, args.encoder_noise)
    unmeasured = _unmeasured(mech, args.unmeasured)
    unmodelled = simmod.unmodelled_errors(
        {name: getattr(args, name) for name in ("guide_bow", "guide_wave", "guide_wave_pitch", "drive_error",
                                                "drive_pitch", "joint_play")}, L, "--")
    plate = mech.design.extras.get("pin_plate") or {}
    xr = args.x or plate.get("x")
    yr = args.y or plate.get("y")
    labels = inputs = None
    sampler = mech.supports("random_poses")
    kind = args.targets or "pin_plate"
    if args.inputs is not None or kind not in TARGET_KINDS:
        targets, inputs, labels, spec, poses = _from_file(mech, args)
    elif kind == "pin_plate":
        if not plate:
            hint = ": use --targets random (its workspace)" if sampler else ""
            raise UserError(f"the design has no 'pin_plate' section{hint}", "--targets pin_plate")
        targets = simmod.pin_plate(mech)
        spec = {"kind": "pin_plate", **{k: plate[k] for k in ("nx", "ny", "x", "y")}}
    elif kind == "random" and sampler:
        targets, spec = _random_poses(mech, args)
    elif kind == "random" and len(_commanded(mech)) != 2:
        targets, inputs, spec = None, *_random_inputs(mech, args)
    else:
        if xr is None or yr is None:
            raise UserError("give --x and --y: the design has no pin plate to take the ranges from")
        if kind == "grid":
            if args.nx < 1 or args.ny < 1:
                raise UserError("--nx and --ny must be >= 1")
            targets = simmod.grid(mech, (args.nx, args.ny), xr, yr)
            spec = {"kind": "grid", "nx": args.nx, "ny": args.ny, "x": list(xr), "y": list(yr)}
        elif kind == "lines":
            if args.lines_h < 0 or args.lines_v < 0 or args.lines_h + args.lines_v < 1:
                raise UserError("--lines-h and --lines-v must be >= 0, and give at least one line")
            if args.line_points < 2:
                raise UserError("--line-points must be >= 2")
            targets, labels = simmod.lines(mech, args.lines_h, args.lines_v, args.line_points, xr, yr)
            spec = {"kind": "lines", "n_horizontal": args.lines_h, "n_vertical": args.lines_v,
                    "points_per_line": args.line_points, "x": list(xr), "y": list(yr)}
        else:
            if args.n < 1:
                raise UserError("--n must be >= 1")
            targets = simmod.random_targets(mech, args.n, xr, yr,
                                            np.random.default_rng([args.seed, 1]))
            spec = {"kind": "random", "n": args.n, "x": list(xr), "y": list(yr)}
    out = Path(args.output)
    truth_path = out.with_suffix(".truth.yaml")
    for path in (out, truth_path):          # before the work: no directory, device or input replaced
        writable_target(path, "--output")
    levels = [noise if k == "length" else angle_noise for k in mech.output_kinds]
    try:
        sim = simmod.simulate(mech, targets, noise=levels[0] if len(set(levels)) == 1 else levels,
                              encoder_noise=enc, machine_seed=args.machine_seed, seed=args.seed,
                              unmodelled=unmodelled, line=labels, unmeasured=unmeasured, inputs=inputs)
    except DomainError as exc:
        if spec.get("file") is None or not exc.poses:
            raise
        shown = describe_rows(np.asarray(poses)[list(exc.poses)])     # the file's own pose labels
        raise UserError(f"{exc.bare_message.split(' (rows')[0]} (poses {shown})", spec["file"]) from None
    if args.inputs is not None or kind not in TARGET_KINDS:
        sim = replace(sim, data=replace(sim.data, pose=poses))     # the file's pose labels
    truth = {**sim.truth, "targets": spec, "data_file": out.name,
             "design": str(args.design) if args.design else "built-in"}
    if args.options:
        truth["options"] = {k: mech.design.options[k] for k in parse_options(args.options)}
    kinds = {k for n, k in zip(mech.output_names, mech.output_kinds) if n not in unmeasured}
    out_noise = ", ".join([f"{noise:g} {L}"] * ("length" in kinds)
                          + [f"{angle_noise:g} {mech.angle_unit}"] * ("angle" in kinds))
    header = (f"mechcal simulated measurements: {mech.name}, machine seed {args.machine_seed}, "
              f"noise seed {args.seed}, output noise {out_noise or 'none (unmeasured)'}, "
              f"input noise {enc} {enc_unit}\n"
              f"truth: {truth_path.name}")
    if unmeasured:
        header += f"\nunmeasured (self-calibration): {', '.join(unmeasured)}"
    if unmodelled.active:
        pitch_of = {"guide_wave": "guide_wave_pitch", "drive_error": "drive_pitch"}
        header += "\nunmodelled errors: " + ", ".join(
            f"{a} {getattr(unmodelled, a)} {L}"
            + (f" at pitch {getattr(unmodelled, pitch_of[a])} {L}" if a in pitch_of else "")
            for a in unmodelled.active)
    # The data and its truth are written as a pair: both or neither (atomic_files: no signal ends the
    # process between the two renames), and the truth names its data by SHA-256, so that a pair torn
    # all the same (SIGKILL, a power cut) is seen as torn.
    text = measurements_csv(mech, sim.data, header, omit=unmeasured or ())
    truth["data_sha256"] = hashlib.sha256(text).hexdigest()
    atomic_files([(out, text), (truth_path, yaml.safe_dump(truth, sort_keys=False).encode())])
    print(f"Wrote {out} ({sim.data.n} poses) and {truth_path}")
    return 0


#: What ``--targets`` names besides a file.
TARGET_KINDS = ("pin_plate", "grid", "random", "lines")


def _mechanism(args, load_mechanism):
    """``-m``: a registered name, or a mechanism file (``.yaml``/``.yml``)."""
    if Path(args.mechanism).suffix.lower() in (".yaml", ".yml"):
        return build(load_mechanism, None, args.design, args.options, symbolic=args.mechanism)
    return build(load_mechanism, args.mechanism, args.design, args.options)


def _from_file(mech, args):
    """``--targets FILE`` or ``--inputs FILE``.

    Returns ``(targets, inputs, line labels, truth spec, pose labels)``; one of the first two is None.
    """
    import numpy as np

    from .. import simulation as simmod
    from ..io.targets import read_columns

    if args.inputs is not None and args.targets is not None:
        raise UserError("give --targets or --inputs, not both", "--inputs")
    flag, which = ("--inputs", "inputs") if args.inputs is not None else ("--targets", "outputs")
    path = Path(args.inputs if args.inputs is not None else args.targets)
    if not path.is_file():
        expected = ("a CSV file of inputs" if which == "inputs"
                    else f"{', '.join(TARGET_KINDS)} or a CSV file of targets")
        raise UserError(f"file not found: {path} (expected {expected})", flag)
    cols = read_columns(path, mech, which)
    if len(cols.values) > simmod.MAX_POSES:
        raise UserError(f"{len(cols.values)} poses; at most {simmod.MAX_POSES} in one simulation", str(path))
    poses = np.arange(len(cols.values)) if cols.pose is None else cols.pose
    spec = {"kind": f"{which} file", "file": str(path), "sha256": cols.sha256}
    if which == "inputs":
        return None, cols.values, cols.line, spec, poses
    return cols.values, None, cols.line, spec, poses


def _unmeasured(mech, text):
    """``--unmeasured``: ``'outputs'`` or comma-separated output names -> tuple of names (or ())."""
    if text is None:
        return ()
    names = [n.strip() for n in text.split(",") if n.strip()]
    if names == ["outputs"]:
        return tuple(mech.output_names)
    unknown = [n for n in names if n not in mech.output_names]
    if unknown or not names:
        raise UserError(f"expected 'outputs' or output names of {mech.name} "
                        f"({', '.join(mech.output_names)}), got {text!r}", "--unmeasured")
    return tuple(n for n in mech.output_names if n in names)


def _check_not_planar(mech, args, draws):
    """``--targets random`` that is not a planar rectangle: no --x/--y, and --n >= 1."""
    if args.x is not None or args.y is not None:
        raise UserError(f"{mech.name} draws {draws}; --x and --y are for planar ranges", "--targets random")
    if args.n < 1:
        raise UserError("--n must be >= 1")


def _random_poses(mech, args):
    """``--targets random`` from the mechanism's own sampler over its design's workspace."""
    import numpy as np

    _check_not_planar(mech, args, "random targets from its design's workspace")
    targets = np.asarray(mech.random_poses(args.n, np.random.default_rng([args.seed, 1])), float)
    spec = {"kind": "random", "n": args.n, "sampler": f"{type(mech).__name__}.random_poses"}
    ws = mech.workspace
    if ws is not None and np.shape(ws) == (len(mech.output_names), 2):
        spec["workspace"] = {n: [float(lo), float(hi)] for n, (lo, hi) in zip(mech.output_names, ws)}
    return targets, spec


#: ``--targets random`` for a mechanism without a sampler or two commanded outputs (an arm): each
#: input uniform in the design's ``input_ranges``, else in this range of its kind (mechanism units
#: converted from rad); a length input without a range has no default.
DEFAULT_ANGLE_RANGE = (-1.5707963267948966, 1.5707963267948966)


def _commanded(mech):
    return [n for n in mech.output_names if n not in set(mech.derived_outputs)]


def _random_inputs(mech, args):
    """``--targets random`` by inputs: each uniform in its travel (``input_ranges``) or the default."""
    import numpy as np

    from ..core import units as _units

    _check_not_planar(mech, args, "random poses from its inputs' ranges")
    limits, ranges, lacking = mech.input_ranges, {}, []
    to_angle = _units.factor("rad", mech.angle_unit)
    for name, kind in zip(mech.input_names, mech.input_kinds):
        if name in limits:
            ranges[name] = limits[name]
        elif kind == "angle":
            ranges[name] = tuple(v * to_angle for v in DEFAULT_ANGLE_RANGE)
        else:
            lacking.append(name)
    if lacking:
        raise UserError(f"{mech.name}: --targets random draws every input in its travel: give the design "
                        f"input_ranges for {', '.join(lacking)} (a length has no default range), or "
                        f"--inputs FILE", "--targets random")
    lo, hi = (np.array([ranges[n][k] for n in mech.input_names]) for k in (0, 1))
    S = lo + np.random.default_rng([args.seed, 1]).uniform(0.0, 1.0, (args.n, len(lo))) * (hi - lo)
    spec = {"kind": "random inputs", "n": args.n, "input_ranges": {
        n: [float(a), float(b)] for n, (a, b) in ranges.items()},
        "from": "the design's input_ranges" if limits else "the default, +-pi/2 rad per angle input"}
    if limits and len(limits) < len(ranges):
        spec["from"] = "the design's input_ranges, else +-pi/2 rad per angle input"
    return S, spec


def _check_counts(args) -> None:
    """Seeds are non-negative integers; pose counts positive and bounded; ranges finite."""
    from ..simulation import MAX_POSES

    for flag in ("machine_seed", "seed"):
        if getattr(args, flag) < 0:
            raise UserError(f"must be an integer >= 0, got {getattr(args, flag)}",
                            f"--{flag.replace('_', '-')}")
    counts = {"grid": args.nx * args.ny, "random": args.n,
              "lines": (args.lines_h + args.lines_v) * args.line_points}
    n = counts.get(args.targets, 0)
    if n > MAX_POSES:
        raise UserError(f"{n} poses asked for; at most {MAX_POSES}", f"--targets {args.targets}")
    for flag in ("x", "y"):
        rng = getattr(args, flag)
        if rng is not None and not all(abs(v) < 1e300 for v in rng):
            raise UserError(f"must be finite numbers, got {rng}", f"--{flag}")


def _input_noise(mech, text):
    """``--encoder-noise`` in the unit of the mechanism's inputs (all of one kind)."""
    from .. import simulation as simmod

    kinds = set(mech.input_kinds)
    if len(kinds) != 1:
        value = simmod.parse_level(text, "length", mech.length_unit, "--encoder-noise")
        if value:
            raise UserError(f"--encoder-noise: {mech.name} has inputs of kinds "
                            f"{', '.join(sorted(kinds))}; one noise level cannot serve both")
        return 0.0, mech.length_unit
    kind = kinds.pop()
    unit = mech.length_unit if kind == "length" else mech.angle_unit
    return simmod.parse_level(text, kind, unit, "--encoder-noise"), unit


