"""The generated-code cache: verified on every load, never trusted.

A generated module is written with a first line that holds the SHA-256 of
the rest::

    # mechcal-sha256: 3f5a...

On load the file is read, the hash is checked and only then is the text
compiled and run, from the bytes that were checked.  An emptied, truncated or
edited file (also one that tries ``raise SystemExit``) does not match: the
code is generated again and the file replaced.  A cache directory that cannot
be written keeps the code in memory, with one warning per process.

The cache lives in ``$MECHCAL_CACHE_DIR``, else ``$XDG_CACHE_HOME/mechcal``,
else ``~/.cache/mechcal``.
"""

from __future__ import annotations

import hashlib
import os
import types
from pathlib import Path

from ...errors import CacheWarning, UserError, warn
from ...io.atomic import atomic_write
from ...io.userfiles import read_text

#: The largest cached module read back (generated code of a large mechanism is a few MiB).
_MAX_CODE_BYTES = 256 * 2**20

#: Bump when the generated code changes shape, to invalidate old caches.
GENERATOR_VERSION = "11"
_TAG = "# mechcal-sha256: "

_loaded: dict[str, types.ModuleType] = {}
_warned: set[str] = set()


def cache_dir() -> Path:
    """Directory of the generated-code cache."""
    if os.environ.get("MECHCAL_CACHE_DIR"):
        return Path(os.environ["MECHCAL_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "mechcal"


def cache_key(mech) -> str:
    """Hash of everything that decides the generated code of ``mech``."""
    h = hashlib.sha256()
    for part in (GENERATOR_VERSION, type(mech).__qualname__, mech.source_text(), mech.cache_token(),
                 repr((mech.parameter_names, mech.input_names, mech.output_names))):
        h.update(part.encode())
        h.update(b"\0")
    return h.hexdigest()[:32]


def signed(source: str) -> str:
    """``source`` with its hash line in front (what the cache stores)."""
    return f"{_TAG}{hashlib.sha256(source.encode()).hexdigest()}\n{source}"


def verified(text: str) -> str | None:
    """The source in a cache file's ``text`` if its hash matches, else None."""
    first, sep, rest = text.partition("\n")
    if not sep or not first.startswith(_TAG):
        return None
    if hashlib.sha256(rest.encode()).hexdigest() != first[len(_TAG):].strip():
        return None
    return rest


def compiled_module(mech, generate) -> types.ModuleType:
    """The generated module of ``mech``: from memory, the verified disk cache, or generated anew.

    ``generate(mech) -> source`` writes the code on a miss (the generic
    helper's or a mechanism's own generator).
    """
    key = cache_key(mech)
    if key in _loaded:
        return _loaded[key]
    path = cache_dir() / f"{mech.name or 'mechanism'}_{key}.py"
    source = _read_verified(path)
    if source is None:
        source = generate(mech)
        _store(path, source)
    module = types.ModuleType(f"mechcal_generated_{key}")
    module.__file__ = str(path)
    exec(compile(source, str(path), "exec"), module.__dict__)  # noqa: S102 - our own, verified code
    _loaded[key] = module
    return module


def _read_verified(path: Path) -> str | None:
    try:            # (a regular file, bounded: a pipe put in the cache is no hang)
        text = read_text(path, what="cached code", limit=_MAX_CODE_BYTES, note=False)
    except UserError:
        return None
    return verified(text)


def _store(path: Path, source: str) -> None:
    try:
        atomic_write(path, signed(source).encode())
    except (OSError, UserError) as exc:      # atomic_write reports as a UserError what the OS refused
        folder = str(path.parent)
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else (
            exc.bare_message if isinstance(exc, UserError) else exc)
        if folder not in _warned:
            _warned.add(folder)
            warn(f"the code cache {folder} cannot be written ({reason}); "
                 f"generated code is kept in memory for this process only", CacheWarning)
