"""Writing files and result directories whole or not at all.

* :func:`atomic_write`: a temporary file in the same folder, flushed, then
  renamed over the target: readers see the old file or the new one, never
  half of one.  A symbolic link is followed (the link stays a link); a
  target that is not a regular file (a device, a directory, a pipe) is
  refused, never replaced.
* :func:`atomic_files`: several files as one unit (a data file and its truth
  file): all are written to temporaries first, then renamed.
* :func:`replace_directory`: a results directory built beside the target and
  swapped in (an atomic exchange where the system has one), so the files of
  one run are never mixed with another's.  A directory that holds anything
  but what mechcal writes there is refused, not replaced.

Every failure removes the temporaries and is a :class:`~mechcal.errors.UserError`
naming the path (the command line prints one line, status 2).  No target may be
one of the running command's inputs (:func:`mechcal.io.userfiles.check_output`).
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import os
import shutil
import signal
import stat
import sys
import tempfile
import threading
from pathlib import Path

from ..errors import UserError, checkpoint
from .userfiles import check_name, check_output, read_text

__all__ = ["atomic_write", "atomic_files", "atomic_with", "replace_directory", "writable_target"]


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


#: The most characters of the target's name in the name of a temporary beside it.
_SHOWN = 64


def writable_target(path, key: str | None = None, *, create: bool = False) -> Path:
    """The regular file a write to ``path`` replaces (symbolic links followed); checked.

    Refused: no name, a name the file system cannot take, a directory or
    another non-regular file, and an input of the running command.  The
    missing folders above it are made only with ``create`` (when writing):
    a check before the work writes nothing.
    """
    path = Path(path)
    if str(path) in ("", "."):
        raise UserError("no file name given", str(path) or "''", key=key)
    check_name(path, key=key)
    check_output(path, key)
    real = Path(os.path.realpath(path))
    try:
        st = os.stat(real)
    except FileNotFoundError:
        st = None
    except OSError as exc:
        raise UserError(f"cannot write here: {exc.strerror or exc}", str(path)) from None
    if st is not None and not stat.S_ISREG(st.st_mode):
        what = "a directory" if stat.S_ISDIR(st.st_mode) else "not a regular file"
        raise UserError(f"is {what}: refusing to replace it", str(path))
    parent = real.parent
    if not parent.is_dir():
        above = next((p for p in parent.parents if os.path.lexists(p)), None)
        if above is not None and not above.is_dir():
            raise UserError(f"cannot create the folder {parent}: {above} is not a directory", str(path),
                            key=key)
        if create:
            try:
                parent.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise UserError(f"cannot create the folder {parent}: {exc.strerror or exc}",
                                str(path)) from None
    return real


def _temporary(real: Path) -> str:
    try:
        fd, tmp = tempfile.mkstemp(dir=real.parent, prefix=f".{real.name[:_SHOWN]}.", suffix=".tmp")
    except OSError as exc:
        raise UserError(f"cannot write in {real.parent}: {exc.strerror or exc}", str(real)) from None
    os.close(fd)
    return tmp


def _fill(tmp: str, data: bytes) -> None:
    with open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    os.chmod(tmp, 0o666 & ~_umask())      # mkstemp makes 0600; give the usual permissions


def atomic_files(items) -> list[Path]:
    """Write ``[(path, bytes), ...]`` as one unit: every temporary first, then the renames."""
    targets = [(writable_target(p, create=True), data, p) for p, data in items]
    temps = []
    try:
        for real, data, shown in targets:
            tmp = _temporary(real)
            temps.append(tmp)
            try:
                _fill(tmp, data)
            except OSError as exc:
                raise UserError(f"cannot write: {exc.strerror or exc}", str(shown)) from None
        with _signals_deferred():      # the renames of a pair: not a kill between them
            for k, ((real, _, shown), tmp) in enumerate(zip(targets, temps)):
                try:
                    os.replace(tmp, real)
                except OSError as exc:
                    raise UserError(f"cannot write: {exc.strerror or exc}", str(shown)) from None
                if k == 0 and len(targets) > 1:
                    checkpoint("renaming", signal=True)     # Ctrl-C between two renames
    finally:
        for tmp in temps:
            Path(tmp).unlink(missing_ok=True)
    return [Path(p) for p, _ in items]


#: The signals that end a process and can be held back for the moment of a pair's renames.
_DEFERRED = tuple(getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP", "SIGQUIT")
                  if hasattr(signal, n))


@contextlib.contextmanager
def _signals_deferred():
    """Hold back Ctrl-C and termination signals until the block is done, then deliver them.

    Two renames cannot be one atomic step; what can be done is that no signal
    ends the process between them (only SIGKILL or a power cut can, and the
    truth file of a simulation names its data file's SHA-256 for that case).
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught = []
    previous = {}
    for sig in _DEFERRED:
        try:
            previous[sig] = signal.signal(sig, lambda number, frame: caught.append(number))
        except (ValueError, OSError):
            pass
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        for number in dict.fromkeys(caught):
            signal.raise_signal(number)


def atomic_write(path, data: bytes) -> None:
    """Write ``data`` to ``path`` so that readers see the old file or the new one, never half."""
    atomic_files([(path, data)])


def atomic_with(path, writer) -> None:
    """Call ``writer(tmp_path)`` and rename the result to ``path``."""
    real = writable_target(path, create=True)
    tmp = _temporary(real)
    try:
        writer(tmp)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, real)
    finally:
        Path(tmp).unlink(missing_ok=True)


# --------------------------------------------------------------------------- directories
_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths atomically (Linux ``renameat2``); False where the system cannot."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    return fn(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0


#: The list of the files mechcal wrote into a directory: what a later run may replace.
MANIFEST = ".mechcal-files"


def _foreign(target: Path, owned) -> list[str]:
    """Everything in ``target`` that mechcal did not write there (by its manifest).

    Without a manifest (results of an older version) only plain files named in
    ``owned`` count as mechcal's: a folder the user put there is never removed.
    """
    try:
        listed = set(read_text(target / MANIFEST, limit=2**20, note=False).split("\n")) - {""}
    except UserError:
        listed = {n for n in owned if (target / n).is_file()}
    found = []
    for path in sorted(target.rglob("*")):
        rel = path.relative_to(target).as_posix()
        if rel == MANIFEST or (path.is_dir() and not path.is_symlink()
                               and any(x.startswith(rel + "/") for x in listed)):
            continue
        if rel not in listed or path.is_symlink() or not path.is_file():
            found.append(rel)
    return found


def replace_directory(target, files: dict, owned=()) -> list[Path]:
    """Make ``target`` a directory holding exactly ``files`` (``{relative name: bytes}``).

    The files are written into a fresh directory beside ``target``, which then
    takes its place: an atomic exchange where the system has one (Linux), else
    two renames (the old directory stays whole under a hidden name until the
    new one is in place).  ``target`` may be missing, or a directory holding
    only names in ``owned`` (what earlier runs wrote); anything else is refused.
    """
    target = Path(target)
    check_name(target)
    check_output(target, directory=True)
    if target.is_symlink():
        target = Path(os.path.realpath(target))
    if target.exists():
        if not target.is_dir():
            raise UserError("output directory is a file: refusing to replace it", str(target))
        locked = _read_only(target)
        if locked is not None:
            raise UserError(f"{locked} is read-only: refusing to replace it (make it writable, or give "
                            f"another output directory)", str(target))
        foreign = _foreign(target, owned)
        if foreign:
            raise UserError(f"output directory holds files mechcal did not write ({', '.join(foreign[:3])}"
                            f"{', ...' if len(foreign) > 3 else ''}): give an empty or a results directory",
                            str(target))
    files = {**files, MANIFEST: ("\n".join(sorted(files)) + "\n").encode()}
    parent = target.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        fresh = Path(tempfile.mkdtemp(dir=parent, prefix=f".{target.name[:_SHOWN]}.new-"))
    except OSError as exc:
        raise UserError(f"cannot write in {parent}: {exc.strerror or exc}", str(target)) from None
    old = None
    try:
        for name, data in files.items():
            path = fresh / name
            path.parent.mkdir(parents=True, exist_ok=True)
            _fill(str(path), data)
            checkpoint("writing")
        os.chmod(fresh, 0o777 & ~_umask())
        if not target.exists():
            os.rename(fresh, target)
        elif _exchange(fresh, target):
            old = fresh                                   # now holds the previous results
        else:
            old = Path(tempfile.mkdtemp(dir=parent, prefix=f".{target.name[:_SHOWN]}.old-"))
            os.rename(target, old / "results")
            os.rename(fresh, target)
    except OSError as exc:
        if old is not None and not target.exists() and (old / "results").exists():
            os.rename(old / "results", target)            # put the previous results back
        raise UserError(f"cannot write the results: {exc.strerror or exc}", str(target)) from None
    finally:
        if fresh.exists() and fresh != old:
            _remove_tree(fresh)
        if old is not None:
            _remove_tree(old)
    return [target / name for name in files if name != MANIFEST]


def _read_only(target: Path) -> str | None:
    """The folder of ``target`` (itself or one below) this process may not change, or None."""
    for folder in (target, *(p for p in target.rglob("*") if p.is_dir() and not p.is_symlink())):
        if not os.access(folder, os.W_OK | os.X_OK):
            return "the output directory" if folder == target else f"its folder {folder.relative_to(target)}"
    return None


def _remove_tree(path: Path) -> None:
    """Remove a temporary tree whole, also where a folder in it was read-only (previous results)."""
    def writable_then_retry(fn, name, _exc):
        try:
            os.chmod(os.path.dirname(name), 0o700)
            fn(name)
        except OSError:
            pass

    shutil.rmtree(path, onexc=writable_then_retry) if sys.version_info >= (3, 12) else \
        shutil.rmtree(path, onerror=writable_then_retry)
