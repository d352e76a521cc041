"""The ``mechcal`` command line.

Exit status: 0 success, 2 user error (one line on stderr, nothing written),
1 internal error.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from importlib import resources
from pathlib import Path

from .errors import UserError

EXAMPLES = ("trijoint_900h",)


def _parser() -> argparse.ArgumentParser:
    from ._version import __version__

    p = argparse.ArgumentParser(prog="mechcal", description="Kinematic calibration of mechanisms.")
    p.add_argument("--version", action="version", version=f"mechcal {__version__}")
    p.add_argument("--debug", action="store_true", help="show tracebacks of internal errors")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    run = sub.add_parser("run", help="run a calibration pipeline")
    src = run.add_mutually_exclusive_group(required=True)
    src.add_argument("pipeline", nargs="?", help="pipeline YAML file")
    src.add_argument("--example", choices=EXAMPLES, help="run a bundled example")
    run.add_argument("--output", "-o", help="output directory (overrides output.directory)")
    run.add_argument("--quiet", "-q", action="store_true", help="print no report")
    run.add_argument("--keep-failed", action="store_true",
                     help="write the results of a calibration that fails its verdict (marked failed; "
                          "the exit status is still 2)")

    val = sub.add_parser("validate", help="check a pipeline, its mechanism and data, without running")
    val.add_argument("pipeline")

    plug = sub.add_parser("plugins", help="list the registered mechanisms, objectives and optimizers")
    plug.add_argument("--check", metavar="NAME",
                      help="also check the plugin NAME: shapes, and the Jacobians of a mechanism "
                           "against central finite differences (exit status 2 if a check fails)")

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
    return p


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            status = _dispatch(args)
        except UserError as exc:
            _print_warnings(caught)
            print(f"mechcal: error: {exc}", file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            print("mechcal: interrupted", file=sys.stderr)
            return 130
        except Exception as exc:
            _print_warnings(caught)
            if args.debug:
                raise
            print(f"mechcal: internal error: {type(exc).__name__}: {exc} (run with --debug for the "
                  f"traceback, and please report it)", file=sys.stderr)
            return 1
    _print_warnings(caught)
    return status


def _print_warnings(caught):
    seen = set()
    for w in caught:
        text = str(w.message)
        if text not in seen and not issubclass(w.category, (DeprecationWarning, FutureWarning)):
            seen.add(text)
            print(f"mechcal: warning: {text}", file=sys.stderr)


def _dispatch(args) -> int:
    if args.command == "run":
        return _run(args)
    if args.command == "validate":
        return _validate(args)
    if args.command == "plugins":
        return _plugins(args)
    if args.command == "simulate":
        return _simulate(args)
    raise AssertionError(args.command)  # argparse allows no other


def _run(args) -> int:
    from .pipeline.run import run_pipeline

    if args.example:
        ref = resources.files("mechcal") / "examples" / args.example / "pipeline.yaml"
        with resources.as_file(ref) as path:
            # The package folder may be read-only: results go below the current folder.
            output = args.output or Path.cwd() / f"{args.example}-results"
            run_pipeline(path, output=output, quiet=args.quiet, keep_failed=args.keep_failed)
        return 0
    run_pipeline(args.pipeline, output=args.output, quiet=args.quiet, keep_failed=args.keep_failed)
    return 0


def _validate(args) -> int:
    from .pipeline.run import output_directory, prepare

    prep = prepare(args.pipeline)
    mech, cal, val = prep.mechanism, prep.calibration, prep.validation
    print(f"{prep.source}: OK: {mech.name} with {len(mech.parameter_names)} parameters; "
          f"calibration {cal.source} ({cal.n} poses)"
          + (f"; validation {val.source} ({val.n} poses)" if val is not None else "")
          + f"; results would go to {output_directory(prep)}")
    return 0


def _plugins(args) -> int:
    """``mechcal plugins [--check NAME]``: the table of what the plugins register; with
    ``--check``, the report of :func:`mechcal.plugins.check_plugin` (status 2 if a check fails)."""
    from .hookspecs import DISABLE_ENV
    from .plugins import check_plugin, registry

    check = args.check
    reg = registry()
    rows = [("name", "kind", "distribution", "version", "description")]
    for kind, table in reg.by_kind.items():
        for info in sorted(table.values(), key=lambda i: i.name):
            rows.append((info.name, kind, info.distribution, info.version,
                         " ".join(str(getattr(info.cls, "description", "")).split())))
    widths = [max(len(r[k]) for r in rows) for k in range(4)]
    rows.insert(1, tuple("-" * max(w, 1) for w in widths) + ("-" * len(rows[0][4]),))
    for r in rows:
        print("  ".join(c.ljust(w) for c, w in zip(r[:4], widths)) + "  " + r[4])
    if not reg.autoload:
        print(f"(third-party plugins not loaded: {DISABLE_ENV} is set)")
    if check is None:
        return 0
    failed = []
    for report in check_plugin(check):
        print(f"\ncheck of {report.kind} {report.name!r}: {report.where}")
        width = max(len(what) for what, _, _ in report.rows)
        for what, result, ok in report.rows:
            mark = {True: "OK", False: "FAILED", None: ""}[ok]
            print(f"  {what.ljust(width)}  {mark:<6}  {result}")
        print(f"{report.name}: {'OK' if report.ok else 'FAILED'}")
        if not report.ok:
            failed.append(f"{report.kind} {report.name!r} ({', '.join(report.failed)})")
    if failed:
        raise UserError(f"plugin check failed: {'; '.join(failed)}")
    return 0


def _simulate(args) -> int:
    import numpy as np
    import yaml

    from . import simulation as simmod
    from .api import load_mechanism
    from .io.atomic import atomic_files
    from .io.measurements import measurements_csv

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


def _input_noise(mech, text):
    """``--encoder-noise`` in the unit of the mechanism's inputs (all of one kind)."""
    from . import simulation as simmod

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


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
