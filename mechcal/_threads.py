"""BLAS threads during mechcal's own work: one by default.

mechcal's linear algebra is many small matrices (a triangular factor of a few
dozen columns per iteration, a batch of them per Monte Carlo chunk).  Threads
do not pay there, and on a machine whose cores are busy OpenBLAS's spinning
threads make a 37×37 SVD fifty times slower (measured: 108 ms instead of
1.9 ms).  So mechcal's entry points run with ``MECHCAL_BLAS_THREADS`` BLAS
threads (default 1) and restore the caller's setting afterwards; the command
line sets it for its whole process.
"""

from __future__ import annotations

import contextlib
import functools
import os

from .errors import warn

#: Environment variable: BLAS threads during mechcal's calls (default 1).
ENV = "MECHCAL_BLAS_THREADS"


@functools.cache
def _controller():
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()


def blas_threads() -> int:
    """The BLAS threads mechcal's work runs with (``MECHCAL_BLAS_THREADS``, default 1)."""
    text = os.environ.get(ENV, "1")
    try:
        return max(1, int(text))
    except ValueError:
        warn(f"{ENV}={text!r} is not a whole number: BLAS runs with 1 thread", UserWarning)
        return 1


@functools.cache
def _blas():
    return _controller().select(user_api="blas")


def limited():
    """A context in which BLAS uses :func:`blas_threads` threads (nothing to do where it does already:
    asking every library costs less than a limit's set-and-restore, which each calibration pays)."""
    n = blas_threads()
    if all(lib.num_threads == n for lib in _blas().lib_controllers):
        return contextlib.nullcontext()
    return _controller().limit(limits=n, user_api="blas")


def limit_process() -> None:
    """For the whole process (the command line)."""
    _controller().limit(limits=blas_threads(), user_api="blas")


def with_blas_limit(fn):
    """Decorate an entry point: its work runs under :func:`limited`."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with limited():
            return fn(*args, **kwargs)
    return wrapper
