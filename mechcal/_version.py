"""The installed version of mechcal (one leaf module: nothing else imports package metadata)."""

from __future__ import annotations

from importlib import metadata

try:
    __version__ = metadata.version("mechcal")
except metadata.PackageNotFoundError:  # pragma: no cover - a source tree that was never installed
    __version__ = "0+unknown"

#: Version of the files mechcal writes (results directories); bumped when their layout changes.
RESULTS_FORMAT = 2
