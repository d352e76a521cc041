"""Connecting to a running Dask scheduler (``mechcal study --scheduler ADDRESS``), or saying why not.

Whatever is at the address, the answer is a Dask client or one line within
the documented wait (:data:`CONNECT_TIMEOUT`, 3 s; the client's own
connection gets as long again): a ``tcp://`` address only (Dask's other
transports need settings the command line does not take), then a plain
socket that must receive a Dask handshake (a length-prefixed message of at
most :data:`MAX_HANDSHAKE` bytes, decoded without unpickling anything) before
the deadline: a listener that never speaks, a server of another protocol or
one that sends a huge length are refused without waiting on them, without
allocating what they claim, and without a traceback from Dask's loggers.
"""

from __future__ import annotations

import contextlib
import logging
import socket
import struct
import threading
import time

from ..errors import UserError

#: Seconds to wait for a Dask scheduler to answer.
CONNECT_TIMEOUT = 3
#: The largest handshake taken from a scheduler (Dask's is a few hundred bytes).
MAX_HANDSHAKE = 1 << 20
_EXAMPLE = "e.g. tcp://127.0.0.1:8786"


def _fail(address, why) -> UserError:
    return UserError(f"the Dask scheduler {address!r} does not answer ({why}; waited at most "
                     f"{CONNECT_TIMEOUT} s)", key="--scheduler")


def check_address(address: str) -> tuple[str, int]:
    """``(host, port)`` of a ``tcp://host:port`` (or ``host:port``) address; else a one-line error."""
    from distributed.comm.addressing import parse_address, parse_host_port

    try:
        protocol, location = parse_address(address)
    except (ValueError, TypeError):
        raise UserError(f"not a scheduler address: {address!r} ({_EXAMPLE})", key="--scheduler") from None
    if protocol != "tcp":
        raise UserError(f"{protocol}:// is not a transport mechcal connects over: give the tcp:// address of "
                        f"a Dask scheduler ({_EXAMPLE})", key="--scheduler")
    try:
        host, port = parse_host_port(location, 8786)
        if not host or any(c.isspace() for c in host) or not 0 < int(port) < 65536:
            raise ValueError(address)
    except (ValueError, TypeError):
        raise UserError(f"not a scheduler address: {address!r} ({_EXAMPLE})", key="--scheduler") from None
    return host, int(port)


def _receive(sock, n: int, deadline: float) -> bytes:
    out = bytearray()
    while len(out) < n:
        left = deadline - time.monotonic()
        if left <= 0:
            raise TimeoutError
        sock.settimeout(left)
        block = sock.recv(min(n - len(out), 1 << 16))
        if not block:
            raise ConnectionResetError("closed the connection")
        out += block
    return bytes(out)


def probe(address: str) -> None:
    """A Dask scheduler answers at ``address`` within :data:`CONNECT_TIMEOUT`; else a one-line error."""
    from distributed.protocol.core import loads
    from distributed.protocol.utils import unpack_frames

    host, port = check_address(address)
    deadline = time.monotonic() + CONNECT_TIMEOUT
    try:
        with socket.create_connection((host, port), timeout=CONNECT_TIMEOUT) as sock:
            (n,) = struct.unpack("<Q", _receive(sock, 8, deadline))
            if not 8 <= n <= MAX_HANDSHAKE:
                raise ValueError(f"it announced a first message of {n} bytes")
            frames, rest = unpack_frames(_receive(sock, n, deadline), partial=True)
            if rest:
                raise ValueError("its first message is not a Dask handshake")
            message = loads(frames, deserialize=False)
            if not isinstance(message, dict):
                raise ValueError("its first message is not a Dask handshake")
    except (TimeoutError, socket.timeout):
        raise _fail(address, "nothing came back in time") from None
    except ValueError as exc:
        raise UserError(f"{address!r} does not speak Dask's protocol ({exc}): give the address of a Dask "
                        f"scheduler", key="--scheduler") from None
    except OSError as exc:
        raise _fail(address, exc.strerror or type(exc).__name__) from None
    except Exception as exc:             # a message Dask's decoder refuses
        raise UserError(f"{address!r} does not speak Dask's protocol ({type(exc).__name__}): give the "
                        f"address of a Dask scheduler", key="--scheduler") from None


@contextlib.contextmanager
def _quiet():
    """Dask's, tornado's and asyncio's loggers silent: a failed connection is said in one line."""
    loggers = [logging.getLogger(n) for n in ("distributed", "tornado", "asyncio")]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.CRITICAL + 1)
    try:
        yield
    finally:
        for lg, level in zip(loggers, levels):
            lg.setLevel(level)


def connect(address: str):
    """A ``distributed.Client`` of the scheduler at ``address`` (see the module docstring)."""
    from distributed import Client

    probe(address)
    box = {}

    def run():
        try:
            box["client"] = Client(address, timeout=CONNECT_TIMEOUT, set_as_default=False)
        except BaseException as exc:     # (reported below, in one line)
            box["error"] = exc

    with _quiet():
        thread = threading.Thread(target=run, name="mechcal-dask-connect", daemon=True)
        thread.start()
        thread.join(2 * CONNECT_TIMEOUT)
    if thread.is_alive():
        raise _fail(address, "the handshake came, then nothing")
    if "error" in box:
        exc = box["error"]
        raise _fail(address, f"{type(exc).__name__}: {' '.join(str(exc).split())[:200]}")
    return box["client"]
