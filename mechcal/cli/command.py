"""``mechcal command RESULTS_DIR TARGETS.csv -o COMMANDS.csv``: the inputs for targets (docs/commands.md)."""

from __future__ import annotations

from pathlib import Path


def add(sub) -> None:
    p = sub.add_parser("command", help="the inputs that bring the calibrated machine to target outputs",
                       description="Read a results directory and a CSV of targets (the output columns, a "
                                   "'# units:' comment, optionally pose labels and start values of the "
                                   "inputs); write the commands (the inputs, in the same units), their "
                                   "predicted error and the targets outside the calibrated region.")
    p.add_argument("results", help="results directory of 'mechcal run'")
    p.add_argument("targets", help="CSV of target outputs")
    p.add_argument("--output", "-o", required=True, help="the commands CSV to write")
    p.add_argument("--no-compensation", dest="compensate", action="store_false",
                   help="command the calibrated model alone (ignore the results' compensation)")
    p.add_argument("--extrapolate", action="store_true",
                   help="let the compensation extrapolate beyond the region it was fitted on")
    travel = p.add_mutually_exclusive_group()
    travel.add_argument("--clip", dest="travel", action="store_const", const="clip",
                        help="commands beyond the design's travel limits (input_ranges): command the nearest "
                             "limit, flagged outside_travel (default: an error naming the lines)")
    travel.add_argument("--allow-outside", dest="travel", action="store_const", const="allow",
                        help="commands beyond the travel limits: command them as computed, flagged "
                             "outside_travel")
    p.set_defaults(travel="error")
    p.set_defaults(handler=_command)


def _command(args) -> int:
    from .._version import __version__
    from ..errors import DomainError, UserError, checkpoint
    from ..io.atomic import atomic_write, writable_target
    from ..io.commands import commands_csv, read_targets
    from ..results.commanding import OutsideCompensation, OutsideTravel
    from ..results.loaded import load_results

    out = Path(args.output)
    if not str(args.output).strip():                # checked before any work is done
        raise UserError("the output file is an empty name", key="--output")
    if out.is_dir():
        raise UserError("is a directory: refusing to replace it", str(out), key="--output")
    checkpoint("reading")
    results = load_results(args.results)
    mech = results.mechanism
    targets = read_targets(args.targets, mech)
    writable_target(out, "--output")             # not a directory, a device, or one of the inputs
    checkpoint("solving")
    try:
        commands = results.command(targets.values, targets.start, compensate=args.compensate,
                                   extrapolate=args.extrapolate, travel=args.travel)
    except DomainError as exc:
        rows = list(exc.poses)
        if not rows:
            raise exc.located(targets.source) from None
        lines = targets.lines(rows[:8])
        more = f" (and {len(rows) - 8} more)" if len(rows) > 8 else ""
        what = (exc.bare_message.split(": rows")[0] if isinstance(exc, (OutsideCompensation, OutsideTravel))
                else f"{len(rows)} target(s) outside the workspace of {mech.name} (no inverse kinematics)")
        if isinstance(exc, OutsideTravel):
            more += " (--clip: command the nearest limit; --allow-outside: as computed)"
        raise UserError(f"{what}: lines {', '.join(map(str, lines))}{more}",
                        f"{targets.source}: line {lines[0]}") from None
    except UserError as exc:
        raise exc.located(targets.source) from None
    header = (f"mechcal {__version__} command: {mech.name}, results {results.stored.path} (sha256 "
              f"{results.stored.sha256[:16]}), targets {targets.source} (sha256 {targets.sha256[:16]}); "
              f"compensation: {commands.compensation}")
    checkpoint("writing")
    atomic_write(out, commands_csv(mech, commands, targets, header))
    n_out = int(commands.outside_calibrated.sum())
    n_travel = int(commands.outside_travel.sum())
    print(f"Wrote {args.output} ({len(commands.inputs)} commands"
          + (f", {n_out} outside the calibrated region" if n_out else "")
          + (f", {n_travel} beyond the travel limits "
             f"({'clipped' if args.travel == 'clip' else 'as computed'})" if n_travel else "") + ")")
    return 0

