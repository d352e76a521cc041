"""``mechcal simulate``: a synthetic dataset and its truth file, written as a pair."""

from __future__ import annotations

from pathlib import Path

from ..errors import UserError


def add(sub) -> None:
    sim = sub.add_parser("simulate", help="write a synthetic dataset and its truth file")
    sim.add_argument("--mechanism", "-m", required=True)
    sim.add_argument("--design", help="design YAML (default: the mechanism's own)")
    sim.add_argument("--targets", choices=("pin_plate", "grid", "random", "lines"), default="pin_plate")
    sim.add_argument("--nx", type=int, default=50, help="grid points along the first output")
    sim.add_argument("--ny", type=int, default=50, help="grid points along the second output")
    sim.add_argument("--n", type=int, default=100, help="number of random targets")
    sim.add_argument("--lines-h", type=int, default=3, metavar="N",
                     help="--targets lines: number of horizontal lines (along the first output)")
    sim.add_argument("--lines-v", type=int, default=3, metavar="N",
                     help="--targets lines: number of vertical lines (along the second output)")
    sim.add_argument("--line-points", type=int, default=50, metavar="N",
                     help="--targets lines: points per line")
    sim.add_argument("--x", type=float, nargs=2, metavar=("LOW", "HIGH"),
                     help="range of the first output (mechanism units; default: the pin plate's)")
    sim.add_argument("--y", type=float, nargs=2, metavar=("LOW", "HIGH"),
                     help="range of the second output (default: the pin plate's)")
    sim.add_argument("--noise", default="2um", help="output noise, 1 sigma, with unit (e.g. 2um)")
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
    import numpy as np
    import yaml

    from .. import simulation as simmod
    from ..api import load_mechanism
    from ..io.atomic import atomic_files
    from ..io.measurements import measurements_csv

    _check_counts(args)
    mech = load_mechanism(args.mechanism, args.design)
    L = mech.length_unit
    noise = simmod.parse_quantity(args.noise, "length", L, "--noise")
    enc, enc_unit = _input_noise(mech, args.encoder_noise)
    unmodelled = {}
    for name in ("guide_bow", "guide_wave", "guide_wave_pitch", "drive_error", "drive_pitch", "joint_play"):
        flag = "--" + name.replace("_", "-")
        value = simmod.parse_quantity(getattr(args, name), "length", L, flag)
        pitch = name.endswith("_pitch")
        if not np.isfinite(value) or (value <= 0 if pitch else value < 0):
            raise UserError(f"must be {'> 0' if pitch else '>= 0'}, got {getattr(args, name)!r}", flag)
        unmodelled[name] = value
    unmodelled = simmod.UnmodelledErrors(**unmodelled)
    plate = mech.design.extras.get("pin_plate") or {}
    xr = args.x or plate.get("x")
    yr = args.y or plate.get("y")
    labels = None
    if args.targets == "pin_plate":
        targets = simmod.pin_plate(mech)
        spec = {"kind": "pin_plate", **{k: plate[k] for k in ("nx", "ny", "x", "y")}}
    else:
        if xr is None or yr is None:
            raise UserError("give --x and --y: the design has no pin plate to take the ranges from")
        if args.targets == "grid":
            if args.nx < 1 or args.ny < 1:
                raise UserError("--nx and --ny must be >= 1")
            targets = simmod.grid(mech, (args.nx, args.ny), xr, yr)
            spec = {"kind": "grid", "nx": args.nx, "ny": args.ny, "x": list(xr), "y": list(yr)}
        elif args.targets == "lines":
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
    sim = simmod.simulate(mech, targets, noise=noise, encoder_noise=enc,
                          machine_seed=args.machine_seed, seed=args.seed,
                          unmodelled=unmodelled, line=labels)
    out = Path(args.output)
    truth_path = out.with_suffix(".truth.yaml")
    truth = {**sim.truth, "targets": spec, "data_file": out.name,
             "design": str(args.design) if args.design else "built-in"}
    header = (f"mechcal simulated measurements: {mech.name}, machine seed {args.machine_seed}, "
              f"noise seed {args.seed}, output noise {noise} {L}, input noise {enc} {enc_unit}\n"
              f"truth: {truth_path.name}")
    if unmodelled.active:
        pitch_of = {"guide_wave": "guide_wave_pitch", "drive_error": "drive_pitch"}
        header += "\nunmodelled errors: " + ", ".join(
            f"{a} {getattr(unmodelled, a)} {L}"
            + (f" at pitch {getattr(unmodelled, pitch_of[a])} {L}" if a in pitch_of else "")
            for a in unmodelled.active)
    # The data and its truth are written as a pair: both or neither.
    atomic_files([(out, measurements_csv(mech, sim.data, header)),
                  (truth_path, yaml.safe_dump(truth, sort_keys=False).encode())])
    print(f"Wrote {out} ({len(targets)} poses) and {truth_path}")
    return 0


#: The most poses one simulation may make (a bound on what the command line can be asked to compute).
MAX_POSES = 10_000_000


def _check_counts(args) -> None:
    """Seeds are non-negative integers; pose counts positive and bounded; ranges finite."""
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
        value = simmod.parse_quantity(text, "length", mech.length_unit, "--encoder-noise")
        if value:
            raise UserError(f"--encoder-noise: {mech.name} has inputs of kinds "
                            f"{', '.join(sorted(kinds))}; one noise level cannot serve both")
        return 0.0, mech.length_unit
    kind = kinds.pop()
    unit = mech.length_unit if kind == "length" else mech.angle_unit
    return simmod.parse_quantity(text, kind, unit, "--encoder-noise"), unit


