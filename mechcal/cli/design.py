"""``mechcal design``: judge and choose the poses of a calibration before measuring them.

* ``mechcal design observability PIPELINE.yaml [--candidates FILE] [--task FILE]``
  prints the observability indices (C, O1 ... O5, own units and scaled) of the
  pipeline's calibration poses, or of a candidate file, at the nominal design,
  and the positioning uncertainty they predict over task poses.
* ``mechcal design select PIPELINE.yaml --criterion d_optimal --count 30
  [--candidates FILE | --random N --seed S] -o CHOSEN.csv`` chooses poses and
  writes them (pose labels, inputs, the nominal outputs: the commanded targets).
* ``mechcal design show NAME`` prints a mechanism's packaged design and its path
  (:mod:`mechcal.cli.design_show`).

The mechanism, the weights (``weights.sigma``) and the free parameters come
from the pipeline (``gauge.hold`` parameters count as fixed).  A candidate or
task file is a measurement file (inputs and outputs) or a file of targets
(outputs only: the inputs come from the inverse kinematics at the nominal
design); either way it declares its units (``# units:``) or the pipeline does.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import UserError

#: At most this many random candidates (the selection's bound is the same).
MAX_RANDOM = 200_000


def add(sub) -> None:
    design = sub.add_parser("design", help="observability of poses, and choosing them (before measuring)")
    inner = design.add_subparsers(dest="design_command", required=True, metavar="SUBCOMMAND",
                                  parser_class=type(design))
    obs = inner.add_parser("observability", help="observability indices of poses at the nominal design")
    obs.add_argument("pipeline", help="pipeline YAML file (mechanism, weights, free parameters, data)")
    obs.add_argument("--candidates", metavar="FILE",
                     help="poses to judge: a measurement or target CSV (default: the calibration data)")
    obs.add_argument("--task", metavar="FILE",
                     help="task poses for the positioning uncertainty (default: the validation data, "
                          "else the poses judged)")
    obs.set_defaults(handler=_observability)

    sel = inner.add_parser("select", help="choose poses that maximise an observability criterion")
    sel.add_argument("pipeline", help="pipeline YAML file (mechanism, weights, free parameters, data)")
    sel.add_argument("--criterion", default="d_optimal",
                     help="d_optimal (default), o3, o4, condition or task")
    sel.add_argument("--count", type=int, required=True, help="how many poses to choose")
    src = sel.add_mutually_exclusive_group()
    src.add_argument("--candidates", metavar="FILE",
                     help="candidate poses: a measurement or target CSV (default: the calibration data)")
    src.add_argument("--random", type=int, metavar="N",
                     help="N random candidate targets over the design's workspace (or pin plate)")
    sel.add_argument("--seed", type=int, default=0, help="seed of --random")
    sel.add_argument("--task", metavar="FILE",
                     help="task poses (criterion task; default: the validation data)")
    sel.add_argument("--output", "-o", required=True, help="CSV file to write the chosen poses to")
    sel.set_defaults(handler=_select)

    from .design_show import add as add_show

    add_show(inner)


# ----------------------------------------------------------------------------- reading poses
def _read_poses(mech, path, flag, units, unmeasured, like):
    """A measurement file, or a target file (outputs only), as candidate poses at the nominal design.

    ``unmeasured``: the outputs the calibration leaves unmeasured (self-calibration), applied
    to the poses as to the calibration data; ``like``: the calibration data, whose units the
    poses report in (so that ``weights.sigma`` means the same).
    """
    from dataclasses import replace

    import numpy as np

    from ..core.data import channel_factors
    from ..core.observability import candidates_from_targets
    from ..core.selection import MAX_CANDIDATES
    from ..io import csvfile
    from ..io.measurements import (
        column_matrix,
        read_file_bytes,
        read_measurements,
        resolve_units,
        units_from_comments,
    )
    from ..io.orientation import orientation_step

    path = Path(path)
    where = str(path)
    if not path.exists():
        raise UserError(f"file not found: {path}", flag)
    known = mech.input_names + mech.output_names + ("pose",)
    step = None

    def kinds_of(header, header_line):
        nonlocal step
        step = orientation_step(header, mech, f"{where}: line {header_line}")   # roll pitch yaw, ...
        for h in step.channels(header):
            if h not in known:
                raise UserError(f"unknown column {csvfile.show(h)}; expected {', '.join(known)}",
                                f"{where}: line {header_line}")
        return {h: csvfile.LABEL if h == "pose" else csvfile.FLOAT for h in header}

    raw, sha = read_file_bytes(path, where)
    table = csvfile.read_table(raw, where, kinds_of)
    if table.n == 0:
        raise UserError("no data rows after the header", where)
    if table.n > MAX_CANDIDATES:
        raise UserError(f"{table.n} poses; at most {MAX_CANDIDATES}", where)
    present = set(table.columns) | set(table.chunks) | (set(step.targets) if step.form else set())
    inputs = [n for n in mech.input_names if n in present]
    if inputs and len(inputs) < len(mech.input_names):
        missing = [n for n in mech.input_names if n not in present]
        raise UserError(f"has inputs {', '.join(inputs)} but not {', '.join(missing)}: give every input "
                        f"(measured poses) or none (targets)", where)
    if inputs:
        absent = [n for n in mech.output_names if n not in present]
        data = read_measurements(path, mech, units, unmeasured=absent or None)
    else:
        derived = tuple(mech.derived_outputs)
        missing = [n for n in mech.output_names if n not in present and n not in derived]
        if missing:
            raise UserError(f"a target file needs the outputs {', '.join(missing)}", where)
        kinds = {mech.output_kinds[j] for j, n in enumerate(mech.output_names)
                 if n in present and n not in step.unit_free}
        length, angle = resolve_units(units_from_comments(table.comments, where), units, where, mech,
                                       kinds)
        table.columns.update(step.rotation_vectors(
            lambda c: column_matrix(table, [c], [1.0])[:, 0], angle,
            lambda i: f"{where}: line {csvfile.row_line(raw, table.header_line, i)}"))
        T = column_matrix(table, mech.output_names, channel_factors(mech.output_kinds, mech, length, angle))
        data = candidates_from_targets(mech, T, pose=table.columns.get("pose"), source=where)
        data = replace(data, sha256=sha)
    if unmeasured:
        V = data.V.copy()
        V[:, [mech.output_names.index(n) for n in unmeasured]] = np.nan
        data = replace(data, V=V, unmeasured=tuple(unmeasured))
    return replace(data, length_unit=like.length_unit, angle_unit=like.angle_unit)


def _settings(prep):
    """``(free, fixed, sigma, unmeasured)`` of the pipeline (gauge-held parameters count as fixed)."""
    pipe = prep.pipeline
    free = pipe.parameters.free
    fixed = list(pipe.parameters.fixed) + (list(pipe.gauge.hold) if pipe.gauge is not None else [])
    sigma = dict(pipe.weights.sigma) if pipe.weights is not None and pipe.weights.sigma else None
    note = ""
    if free == "identifiable":
        free, note = None, "parameters: identifiable is judged with every parameter free (less fixed)"
    return free, fixed or None, sigma, prep.calibration.unmeasured, note


def _units(prep):
    units = prep.pipeline.data.units
    return None if units is None else {k: v for k, v in units.model_dump().items() if v}


def _load(args):
    from ..pipeline.run import prepare

    prep = prepare(args.pipeline)
    free, fixed, sigma, unmeasured, note = _settings(prep)
    return prep, prep.mechanism, free, fixed, sigma, unmeasured, note


def _task(args, prep, mech, unmeasured, fallback):
    """The task poses: --task FILE, else the validation data, else ``fallback`` (and what they are)."""
    if args.task:
        task = _read_poses(mech, args.task, "--task", _units(prep), (), prep.calibration)
        return task, f"{task.n} task poses ({args.task})"
    if prep.validation is not None:
        return prep.validation, f"the {prep.validation.n} validation poses ({prep.validation.source})"
    if fallback is None:
        return None, ""
    return fallback, f"the {fallback.n} poses themselves"


# ----------------------------------------------------------------------------- printing
_ROWS = (("C", "C  = cond(JᵀJ)"), ("O1", "O1 = (Π σ_k)^(1/p)"), ("O2", "O2 = σ_min / σ_max"),
         ("O3", "O3 = σ_min"), ("O4", "O4 = σ_min² / σ_max"), ("O5", "O5 = 1 / Σ 1/σ_k"))


def _table(columns) -> str:
    """The indices side by side: ``columns`` is a list of ``(heading, Indices)``."""
    width = 22
    lines = [f"{'index':<{width}}" + "".join(f"{h:>18}" for h, _ in columns)]
    for key, label in _ROWS:
        lines.append(f"{label:<{width}}" + "".join(f"{ix.as_dict()[key]:>18.6g}" for _, ix in columns))
    lines.append(f"{'rank':<{width}}" + "".join(
        f"{f'{ix.rank} of {ix.singular_values.size}':>18}" for _, ix in columns))
    return "\n".join(lines)


def _weights_line(sigma, data) -> str:
    if not sigma:
        return "weights: none (unit weights: absolute indices and uncertainties for sigma = 1 mechanism unit)"
    return "weights (1 sigma, data units " + f"{data.length_unit}, {data.angle_unit}): " + ", ".join(
        f"{k} {v:g}" for k, v in sigma.items())


def _uncertainty_line(obs, what) -> str:
    from ..core.units import small_length

    t = obs.task
    if t is None:
        return ""
    if t.rms == float("inf"):
        return f"predicted positioning uncertainty over {what}: unbounded (the poses do not determine " \
               f"the parameters)"
    return (f"predicted positioning uncertainty (1 sigma, length outputs) over {what}: RMS "
            f"{small_length(t.rms, t.unit)}, max {small_length(t.max, t.unit)}")


# ----------------------------------------------------------------------------- handlers
def _observability(args) -> int:
    from ..core.observability import observability

    prep, mech, free, fixed, sigma, unmeasured, note = _load(args)
    poses = prep.calibration if args.candidates is None else _read_poses(
        mech, args.candidates, "--candidates", _units(prep), unmeasured, prep.calibration)
    task, what = _task(args, prep, mech, unmeasured, poses)
    obs = observability(mech, poses, free=free, fixed=fixed, sigma=sigma, task=task)
    print(f"Observability of {poses.n} poses ({poses.source}; {obs.n_equations} equations) for "
          f"{len(obs.parameter_names)} free parameters of {mech.name}, at the nominal design")
    print(_weights_line(sigma, poses))
    if note:
        print(note)
    print(_table([("own units", obs.own), ("scaled", obs.scaled)]))
    print("own units: the parameters' (" + ", ".join(sorted(set(obs.parameter_units))) + "); scaled: "
          "unit-norm columns of J for these poses")
    if obs.task is not None:
        print(_uncertainty_line(obs, what))
    return 0


def _candidates(args, prep, mech, unmeasured):
    import numpy as np

    from ..core.observability import candidates_from_targets
    from ..simulation import random_targets

    if args.candidates is not None:
        return _read_poses(mech, args.candidates, "--candidates", _units(prep), unmeasured,
                           prep.calibration)
    if args.random is None:
        return prep.calibration
    rng = np.random.default_rng(args.seed)
    plate = mech.design.extras.get("pin_plate")
    if mech.supports("random_poses"):
        targets, how = mech.random_poses(args.random, rng), "the design's workspace"
    elif isinstance(plate, dict) and len(mech.output_names) - len(mech.derived_outputs) == 2:
        targets = random_targets(mech, args.random, plate["x"], plate["y"], rng)
        how = f"the pin plate's rectangle x {plate['x']}, y {plate['y']}"
    else:
        raise UserError(f"{mech.name}'s design has neither a workspace nor a pin plate to draw random "
                        f"targets from: give --candidates FILE", "--random")
    from dataclasses import replace

    source = f"<{args.random} random targets over {how}, seed {args.seed}>"
    data = candidates_from_targets(mech, targets, unmeasured=unmeasured, source=source)
    return replace(data, length_unit=prep.calibration.length_unit, angle_unit=prep.calibration.angle_unit)


def _value_text(criterion, value, mech) -> str:
    """A criterion's value as the index it is (scaled), the task's in µm or mm."""
    from ..core.units import small_length

    if criterion == "task":
        return f"RMS uncertainty {small_length(value, mech.length_unit)}"
    return f"{ {'d_optimal': 'O1', 'o3': 'O3', 'o4': 'O4', 'condition': 'C'}[criterion]} = {value:.6g}"


def _commanded(mech, poses):
    """The nominal machine's outputs at the inputs: the targets a controller with the nominal model
    commands (for candidates made from targets, the targets themselves to rounding)."""
    from ..core.observability import full_outputs

    try:
        return mech.forward(mech.nominal, poses.S, full_outputs(mech, mech.nominal, poses))
    except NotImplementedError:
        return full_outputs(mech, mech.nominal, poses)


def _check_arguments(args) -> None:
    from ..core.selection import check_criterion

    try:
        check_criterion(args.criterion)
    except UserError as exc:
        raise UserError(exc.bare_message, "--criterion") from None
    if args.count < 1:
        raise UserError(f"must be at least 1, got {args.count}", "--count")
    if args.random is not None and not 1 <= args.random <= MAX_RANDOM:
        raise UserError(f"must be from 1 to {MAX_RANDOM}, got {args.random}", "--random")
    if args.seed < 0:
        raise UserError(f"must be an integer >= 0, got {args.seed}", "--seed")


def _select(args) -> int:
    from dataclasses import replace

    from .._version import __version__
    from ..core.observability import observability
    from ..core.selection import select
    from ..io.atomic import atomic_write, writable_target
    from ..io.measurements import measurements_csv

    _check_arguments(args)
    out = Path(args.output)
    writable_target(out, "--output")        # refuse a directory or a device before any work
    prep, mech, free, fixed, sigma, unmeasured, note = _load(args)
    cands = _candidates(args, prep, mech, unmeasured)
    task, what = None, ""
    if args.criterion == "task":
        task, what = _task(args, prep, mech, unmeasured, None)
        if task is None:
            raise UserError("needs task poses: give --task FILE (or data.validation in the pipeline)",
                            "--criterion task")
    writable_target(out, "--output")        # and not one of the files just read
    try:
        sel = select(mech, cands, args.count, args.criterion, sigma=sigma, free=free, fixed=fixed, task=task)
    except UserError as exc:
        if exc.where is None and exc.key in ("count", "criterion"):
            raise UserError(exc.bare_message, f"--{exc.key}") from None
        raise
    everything = observability(mech, cands, free=free, fixed=fixed, sigma=sigma, task=task)
    chosen = observability(mech, sel.chosen, free=free, fixed=fixed, sigma=sigma, scale=everything.scale,
                           task=task)
    planned = replace(sel.chosen, V=_commanded(mech, sel.chosen), unmeasured=(), blocks=())
    value, greedy = (_value_text(sel.criterion, v, mech) for v in (sel.value, sel.greedy_value))
    header = (f"mechcal {__version__} design select: {len(sel.indices)} of {cands.n} candidate poses "
              f"({cands.source}) by {sel.criterion}: {value}\n"
              f"pipeline: {prep.source} (sha256 {prep.run.provenance.get('pipeline_sha256', '')})\n"
              f"candidates sha256: {cands.sha256}\n"
              f"poses to measure: inputs and the outputs of the nominal design there (the commanded "
              f"targets), not measurements")
    text = measurements_csv(mech, planned, header)
    print(f"Chose {len(sel.indices)} of {cands.n} candidates ({cands.source}) by {sel.criterion}: "
          f"{value} (greedy {greedy}; "
          f"{sel.swaps} exchange(s) in {sel.passes} pass(es); {sel.rank} of {sel.n_parameters} parameter "
          f"combinations determined by the candidates)")
    print(_weights_line(sigma, cands))
    if note:
        print(note)
    print(_table([("chosen (own)", chosen.own), ("chosen (scaled)", chosen.scaled),
                  ("all (scaled)", everything.scaled)]))
    print("scaled: unit-norm columns of J over all candidates (the same yardstick for both)")
    if task is not None:
        print(_uncertainty_line(chosen, f"{what}, chosen poses"))
        print(_uncertainty_line(everything, f"{what}, all candidates"))
    if chosen.scaled.rank < everything.scaled.rank:
        print(f"the chosen poses determine {chosen.scaled.rank} parameter combinations, the candidates "
              f"{everything.scaled.rank}: choose more poses")
    atomic_write(out, text)
    print(f"Wrote {out} ({len(sel.indices)} poses)")
    return 0
