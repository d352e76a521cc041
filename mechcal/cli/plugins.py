"""``mechcal plugins [--check NAME]``."""

from __future__ import annotations

from ..errors import UserError
from .options import add_option_argument, option_error, parse_options


def add(sub) -> None:
    plug = sub.add_parser("plugins", help="list the registered mechanisms, objectives and optimizers")
    plug.add_argument("--check", metavar="NAME",
                      help="also check the plugin NAME: shapes, and the Jacobians of a mechanism "
                           "against central finite differences (exit status 2 if a check fails)")
    plug.add_argument("--design", metavar="FILE",
                      help="--check a mechanism built from this design file (default: its own)")
    add_option_argument(plug)
    plug.set_defaults(handler=_plugins)


def _plugins(args) -> int:
    """``mechcal plugins [--check NAME]``: the table of what the plugins register; with
    ``--check``, the report of :func:`mechcal.plugins.check_plugin` (status 2 if a check fails)."""
    from ..hookspecs import DISABLE_ENV
    from ..plugins import check_plugin, registry

    check = args.check
    if check is None and (args.design is not None or args.options):
        raise UserError("--design and --option are for --check NAME (a mechanism)", "--design")
    options = parse_options(args.options)
    reg = registry()
    # An unknown name, a bad design or option: nothing printed.
    try:
        reports = [] if check is None else list(check_plugin(check, design=args.design, options=options))
    except UserError as exc:
        raise option_error(exc) from None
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
    for report in reports:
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


