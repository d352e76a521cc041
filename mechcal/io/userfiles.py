"""The files a user names: read whole and bounded, and never overwritten by the command that reads them.

Two rules, each written once here and used by every reader and writer:

* :func:`read_bytes`: every file a user names (a pipeline, a data file,
  results.nc, a study record, ...) is read through it.  Only a regular file is
  read (a pipe, a socket or a device is refused before anything waits on it:
  the file is opened non-blocking and checked with ``fstat`` on the open
  descriptor, so no swap between a check and the open matters), and at most
  ``limit`` bytes (:data:`MAX_FILE_BYTES` unless the caller's kind of file has
  a tighter bound).  A name longer than the system takes, a missing file, a
  directory: one-line :class:`~mechcal.errors.UserError`\\ s naming the path.
* :func:`check_output`: within one command (:func:`command_files`, opened by
  the command line around every command and by :func:`mechcal.pipeline.run.run_pipeline`
  and :func:`mechcal.study.run_study`), every file read through
  :func:`read_bytes` (or declared with :func:`note_input`) is an input, and no
  output may be one: not the same path, not through a symbolic link, ``..``
  or another spelling, not a hard link of it (same device and inode), and no
  output directory that is replaced whole may hold one.  :mod:`mechcal.io.atomic`
  checks every target it writes, so every command gets the rule; commands also
  check their outputs as soon as their inputs are read, before any work.
"""

from __future__ import annotations

import contextlib
import contextvars
import errno
import os
import stat
from pathlib import Path

from ..errors import UserError

__all__ = ["read_bytes", "read_text", "note_input", "check_output", "command_files", "check_name",
           "MAX_FILE_BYTES", "MAX_NAME_BYTES"]

#: The largest file mechcal reads (data files, results.nc): a data set of 10⁶ poses with twenty
#: columns is a few hundred MiB.
MAX_FILE_BYTES = 2 * 2**30
#: The longest name of one path component (the usual file-system limit; mechcal's own hidden
#: temporaries and work folders beside a file need some of it, see :func:`check_name`).
MAX_NAME_BYTES = 255

#: Opened without waiting on a pipe, never becoming a terminal's controlling process.
_NONBLOCKING = getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0) | getattr(os, "O_CLOEXEC", 0)
#: The inputs of the running command: ``(st_dev, st_ino) -> (path as given, real path)``; None outside one.
_INPUTS: contextvars.ContextVar = contextvars.ContextVar("mechcal_command_inputs", default=None)


def _size(n: int) -> str:
    return f"{n / 2**30:g} GiB" if n >= 2**30 else f"{n / 2**20:g} MiB" if n >= 2**20 else f"{n} bytes"


def check_name(path, where=None, key=None, extra: int = 0) -> None:
    """Refuse a path one of whose names the file system cannot take.

    ``extra``: bytes that mechcal adds to the last name (a suffix such as
    ``.work`` for a folder beside the file).
    """
    parts = Path(path).parts
    for j, part in enumerate(parts):
        n = len(os.fsencode(part)) + (extra if j == len(parts) - 1 else 0)
        if n > MAX_NAME_BYTES:
            shown = part if len(part) <= 40 else part[:37] + "..."
            raise UserError(f"the name {shown!r} is {n} bytes{' with what mechcal adds' if extra else ''}: "
                            f"at most {MAX_NAME_BYTES} per file or folder name", where or str(path), key=key)


def _open_error(exc: OSError, what: str, where: str) -> UserError:
    if exc.errno == errno.ENOENT:
        return UserError(f"{what} not found", where)
    if exc.errno == errno.ENAMETOOLONG:
        return UserError(f"cannot read the {what}: a name in the path is longer than the system takes "
                         f"(at most {MAX_NAME_BYTES} bytes per name)", where)
    if exc.errno == errno.ENXIO:
        return UserError(f"cannot read the {what}: not a regular file (a socket or a device)", where)
    return UserError(f"cannot read the {what} ({exc.strerror or exc})", where)


def read_bytes(path, where: str | None = None, *, what: str = "file", limit: int = MAX_FILE_BYTES,
               note: bool = True) -> bytes:
    """The bytes of the regular file ``path``, at most ``limit`` of them; the file becomes an input.

    ``note=False``: not an input of the command (a file mechcal keeps for itself, such as a
    results directory's manifest).

    Raises
    ------
    UserError
        Missing, a directory, not a regular file (a FIFO, a socket, a device:
        refused without waiting on it), larger than ``limit``, unreadable, or
        a name the system cannot take; the message names ``where`` (default
        the path).
    """
    where = str(path) if where is None else where
    flags = os.O_RDONLY | _NONBLOCKING
    try:
        fd = os.open(path, flags)
    except OSError as exc:
        raise _open_error(exc, what, where) from None
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise UserError(f"cannot read the {what}: it is a directory", where)
        if not stat.S_ISREG(st.st_mode):
            raise UserError(f"cannot read the {what}: not a regular file (a pipe, a socket or a device)",
                            where)
        if st.st_size > limit:
            raise UserError(f"the {what} is {_size(st.st_size)}: larger than the {_size(limit)} mechcal "
                            f"reads", where)
        fh = open(fd, "rb", closefd=True)
    except BaseException:
        os.close(fd)
        raise
    with fh:
        try:
            raw = fh.read(limit + 1)
        except OSError as exc:
            raise UserError(f"cannot read the {what} ({exc.strerror or exc})", where) from None
    if len(raw) > limit:               # grew while read
        raise UserError(f"the {what} is larger than the {_size(limit)} mechcal reads", where)
    if note:
        _note(path, st)
    return raw


def read_text(path, where: str | None = None, *, what: str = "file", limit: int = MAX_FILE_BYTES,
              note: bool = True) -> str:
    """:func:`read_bytes` decoded as UTF-8 (a byte-order mark dropped)."""
    where = str(path) if where is None else where
    raw = read_bytes(path, where, what=what, limit=limit, note=note)
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise UserError(f"not UTF-8 text (byte {exc.start})", where) from None


# --------------------------------------------------------------------------- the inputs of a command
@contextlib.contextmanager
def command_files():
    """The scope of one command: what it reads are its inputs, which none of its writes may replace.

    Nested scopes share the outer one (``mechcal run`` calls ``run_pipeline``).
    """
    if _INPUTS.get() is not None:
        yield
        return
    token = _INPUTS.set({})
    try:
        yield
    finally:
        _INPUTS.reset(token)


def _note(path, st) -> None:
    inputs = _INPUTS.get()
    if inputs is not None:
        inputs[(st.st_dev, st.st_ino)] = (str(path), os.path.realpath(path))


def note_input(path) -> None:
    """Declare ``path`` an input of the running command (a file read by another library)."""
    try:
        st = os.stat(path)
    except OSError:
        return
    if stat.S_ISREG(st.st_mode):
        _note(path, st)


def _same(real: str, st, ident, recorded_real: str) -> bool:
    if recorded_real == real:
        return True
    if st is None or (st.st_dev, st.st_ino) != ident:
        return False
    try:                          # the input is still there (not a freed inode reused since)
        now = os.stat(recorded_real)
    except OSError:
        return False
    return (now.st_dev, now.st_ino) == ident


def check_output(path, key: str | None = None, *, directory: bool = False) -> None:
    """Refuse to write ``path`` if it is an input of the running command (or, ``directory``: holds one).

    Spellings do not matter: the real path (symbolic links and ``..`` resolved)
    and the file's device and inode (a hard link) are compared.
    """
    inputs = _INPUTS.get()
    if not inputs:
        return
    try:
        real = os.path.realpath(path)
        st = os.stat(real)
    except (OSError, ValueError):
        st = None
    else:
        if directory and not stat.S_ISDIR(st.st_mode):
            directory = False
    for ident, (shown, recorded_real) in inputs.items():
        if _same(real, st, ident, recorded_real):
            which = "" if shown == str(path) else f" ({shown})"
            raise UserError(f"is one of this command's inputs{which}: refusing to overwrite it; give "
                            f"another output", str(path), key=key)
        if directory and recorded_real.startswith(real.rstrip(os.sep) + os.sep):
            raise UserError(f"holds {shown}, one of this command's inputs: refusing to replace the "
                            f"directory; give another output", str(path), key=key)
