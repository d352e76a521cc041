"""Helpers shared by the benchmark scripts (not a benchmark)."""

from __future__ import annotations

import os
import subprocess


def git_state(root):
    """``'<commit> (+ uncommitted changes in mechcal/)'``, or ``'?'`` outside git."""
    try:
        head = subprocess.run(["git", "-C", root, "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, timeout=10).stdout.strip() or "no commit"
        dirty = subprocess.run(["git", "-C", root, "status", "--porcelain", "--", "mechcal"],
                               capture_output=True, text=True, timeout=10).stdout.strip()
        return head + (" + uncommitted changes in mechcal/" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "?"


def blas_threads():
    """The thread settings of the environment (BLAS threads matter on a small, shared machine)."""
    keys = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
    return ", ".join(f"{k}={os.environ[k]}" for k in keys if k in os.environ) or "library default"
