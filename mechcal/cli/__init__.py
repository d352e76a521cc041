"""The ``mechcal`` command line.

Exit status: 0 success, 2 user error (one line on stderr, nothing written),
1 internal error, 130 interrupted (Ctrl-C).  This module imports nothing
heavy: the engine is loaded inside :func:`main`, where Ctrl-C at any moment
(also while it loads) is answered the same way.
"""

from __future__ import annotations

import argparse
import errno
import gc
import importlib
import sys
import warnings

from ..errors import UserError, checkpoint

#: command -> (module of mechcal.cli, its function ``add(subparsers)`` registers it)
COMMANDS = {"run": "run", "validate": "run", "plugins": "plugins", "simulate": "simulate", "design": "design",
            "study": "study", "command": "command", "export": "export"}


class _Parser(argparse.ArgumentParser):
    """argparse with its errors as the one line every mechcal error is."""

    def error(self, message):
        print(f"mechcal: error: {self.prog}: {message} (see {self.prog} --help)", file=sys.stderr)
        raise SystemExit(2)


def _parser() -> argparse.ArgumentParser:
    from .._version import __version__

    p = _Parser(prog="mechcal", description="Kinematic calibration of mechanisms.")
    p.add_argument("--version", action="version", version=f"mechcal {__version__}")
    p.add_argument("--debug", action="store_true", help="show tracebacks of internal errors")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=_Parser)
    for module in dict.fromkeys(COMMANDS.values()):
        importlib.import_module(f".{module}", __name__).add(sub)
    return p


#: The command line's threshold of full collections (Python's default: 10 young-generation collections).
OLD_GENERATION_THRESHOLD = 100


def console(argv=None) -> int:
    """The ``mechcal`` program (its console script and ``python -m mechcal.cli``): :func:`main` in a
    process that ends with the command.

    The garbage collector's full collections go through every object alive
    (scipy, xarray, matplotlib, the generated code: 0.1-0.2 s each on a small
    machine), and Python's default makes five to seven of them in one
    example run, a tenth to a third of its time.  Here they are ten times
    rarer (gen0 and gen1 as Python sets them: young garbage still goes at
    once), and the collections of the interpreter's shutdown are skipped
    (``gc.freeze``: the process frees what is left as it ends).  A caller of
    :func:`main` in its own process keeps its own collector.
    """
    young, middle, old = gc.get_threshold()
    gc.set_threshold(young, middle, max(old, OLD_GENERATION_THRESHOLD))
    try:
        return main(argv)
    finally:
        gc.freeze()


def main(argv=None) -> int:
    try:
        args = _parser().parse_args(argv)
    except KeyboardInterrupt:
        print("mechcal: interrupted", file=sys.stderr)
        return 130
    from ..io.userfiles import command_files

    with warnings.catch_warnings(record=True) as caught, command_files():
        warnings.simplefilter("always")
        try:
            checkpoint("start-up")
            from .._threads import limit_process

            limit_process()
            status = args.handler(args)
        except UserError as exc:
            print(f"mechcal: error: {_one_line(str(exc))}{_folded(caught)}", file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            print("mechcal: interrupted", file=sys.stderr)
            return 130
        except SystemExit as exc:       # the parser is done: this comes from a plugin's code
            print(f"mechcal: error: {_exit_caller(exc)} called sys.exit({exc.code!r}); stopped, nothing "
                  f"written{_folded(caught)}", file=sys.stderr)
            return 2
        except OSError as exc:
            if exc.filename is None or exc.errno not in _PATH_ERRORS:
                return _internal(exc, args, caught)
            # A path the system refuses (a name too long, a loop of links, no permission) reached
            # by a check that did not expect it: the user's path, said in one line.
            print(f"mechcal: error: {exc.filename}: {exc.strerror or exc}{_folded(caught)}", file=sys.stderr)
            return 2
        except MemoryError:
            print("mechcal: error: out of memory (the input asks for more than this machine has)",
                  file=sys.stderr)
            return 2
        except Exception as exc:
            return _internal(exc, args, caught)
    _print_warnings(caught)
    return status


#: Errors of a path itself (not of the machine): a user's path that the system refuses.
_PATH_ERRORS = {errno.ENAMETOOLONG, errno.ELOOP, errno.EACCES, errno.EPERM, errno.ENOTDIR, errno.EROFS}


def _internal(exc, args, caught) -> int:
    _print_warnings(caught)
    if args.debug:
        raise exc
    print(f"mechcal: internal error: {type(exc).__name__}: {_one_line(str(exc))} (run with "
          f"--debug for the traceback, and please report it)", file=sys.stderr)
    return 1


def _one_line(text: str) -> str:
    return " ".join(text.split())


def _folded(caught) -> str:
    """The warnings that came before an error, folded into its one line (a failed fit's aside)."""
    from ..errors import FitWarning

    texts = list(dict.fromkeys(_one_line(str(w.message)) for w in caught
                               if not issubclass(w.category, (FitWarning, DeprecationWarning,
                                                              FutureWarning))))
    return f" (after: {'; '.join(texts)})" if texts else ""


def _exit_caller(exc) -> str:
    """Where ``sys.exit`` was called: the module and line of the innermost frame outside mechcal."""
    tb, where = exc.__traceback__, None
    while tb is not None:
        name = tb.tb_frame.f_globals.get("__name__", "?")
        if not name.startswith("mechcal") and name not in ("sys", "builtins"):
            where = f"{name} (line {tb.tb_lineno})"
        tb = tb.tb_next
    return f"plugin code in {where}" if where else "a plugin or hook"


def _print_warnings(caught):
    seen = set()
    for w in caught:
        text = _one_line(str(w.message))
        if text not in seen and not issubclass(w.category, (DeprecationWarning, FutureWarning)):
            seen.add(text)
            print(f"mechcal: warning: {text}", file=sys.stderr)
