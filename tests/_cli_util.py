"""Helpers for the command-line tests (test_bad_input.py, test_cli.py).

Not a test module (no ``test_`` prefix): the fixtures here are imported by
name into the modules that use them.
"""

from __future__ import annotations

import os
import re
import shutil
import tempfile
from pathlib import Path

import pytest
from _forkcli import Runner

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "examples" / "trijoint_900h"
EXAMPLE_FILES = ("pipeline.yaml", "calibration.csv", "validation.csv")


@pytest.fixture(scope="session")
def cli_env(tmp_path_factory):
    """Environment of the CLI subprocesses: generated code in a private cache, never ~/.cache.

    Uses the cache directory that conftest.py may already have set (so the
    Trijoint's code is generated once per test run); otherwise a fresh one.
    """
    env = dict(os.environ)
    if not env.get("MECHCAL_CACHE_DIR"):
        env["MECHCAL_CACHE_DIR"] = str(tmp_path_factory.mktemp("mechcal_cli_cache"))
    env.pop("XDG_CACHE_HOME", None)
    env["PYTHONIOENCODING"] = "utf-8"
    env.pop("PYTHONWARNINGS", None)
    return env


@pytest.fixture(scope="session")
def cli_runner(cli_env, tmp_path_factory):
    """The session's :class:`_forkcli.Runner`: ``python -m mechcal.cli`` in a fork of a server that has
    imported mechcal's dependencies once (a fresh interpreter where the environment asks for one)."""
    folder = tmp_path_factory.mktemp("cli_server")
    if len(str(folder)) > 80:               # a Unix socket's path is short
        folder = Path(tempfile.mkdtemp(prefix="mechcal-cli-"))
    runner = Runner(cli_env, folder)
    yield runner
    runner.close()


@pytest.fixture(scope="session")
def cli(cli_runner):
    """``cli(*args, cwd=DIR, env=None)``: ``python -m mechcal.cli ARGS`` in DIR; a CompletedProcess.

    ``env``: the whole environment (default: :func:`cli_env`).  ``fresh=True``: in a new interpreter.
    """

    def run(*args, cwd, timeout=300, env=None, fresh=False):
        return cli_runner.run(args, cwd=cwd, env=env, timeout=timeout, fresh=fresh)

    return run


def copy_example(dst: Path) -> Path:
    """Copy the example's pipeline and data files into ``dst``; return ``dst``."""
    dst.mkdir(parents=True, exist_ok=True)
    for name in EXAMPLE_FILES:
        shutil.copyfile(EXAMPLE / name, dst / name)
    return dst


def replace_text(path: Path, old: str, new: str, count: int = 1) -> None:
    """Replace ``old`` by ``new`` in a text file, insisting that ``old`` occurs ``count`` times."""
    text = path.read_text(encoding="utf-8")
    assert text.count(old) == count, f"{path.name}: {old!r} occurs {text.count(old)} times"
    path.write_text(text.replace(old, new), encoding="utf-8", newline="")


def csv_layout(path: Path):
    """``(lines, header_index, header)`` of a measurement CSV (lines without line ends)."""
    lines = path.read_text(encoding="utf-8").splitlines()
    h = next(i for i, line in enumerate(lines) if line.strip() and not line.lstrip().startswith("#"))
    return lines, h, [c.strip() for c in lines[h].split(",")]


def set_cell(path: Path, pose: int, column: str, value: str) -> int:
    """Set ``column`` of the row of pose label ``pose`` to ``value``; return its 1-based line number."""
    lines, h, header = csv_layout(path)
    k, kp = header.index(column), header.index("pose")
    for i in range(h + 1, len(lines)):
        cells = lines[i].split(",")
        if cells[kp].strip() == str(pose):
            cells[k] = value
            lines[i] = ",".join(cells)
            path.write_text("\n".join(lines) + "\n", encoding="utf-8")
            return i + 1
    raise AssertionError(f"{path.name}: no row with pose {pose}")


def keep_rows(path: Path, n: int) -> None:
    """Keep the comments, the header and the first ``n`` data rows."""
    lines, h, _ = csv_layout(path)
    path.write_text("\n".join(lines[: h + 1 + n]) + "\n", encoding="utf-8")


def drop_column(path: Path, column: str) -> None:
    lines, h, header = csv_layout(path)
    k = header.index(column)
    out = lines[:h]
    for line in lines[h:]:
        cells = line.split(",")
        del cells[k]
        out.append(",".join(cells))
    path.write_text("\n".join(out) + "\n", encoding="utf-8")


def drop_units_comment(path: Path) -> None:
    lines = path.read_text(encoding="utf-8").splitlines()
    kept = [line for line in lines if not re.match(r"^\s*#\s*units\s*:", line, re.I)]
    assert len(kept) == len(lines) - 1
    path.write_text("\n".join(kept) + "\n", encoding="utf-8")


def snapshot(folder: Path) -> dict:
    """Every file and folder below ``folder`` with its size and modification time."""
    out = {}
    for p in sorted(folder.rglob("*")):
        st = p.stat()
        out[str(p.relative_to(folder))] = (p.is_dir(), st.st_size, st.st_mtime_ns)
    return out


#: The first words of every user-error line on stderr.
PREFIX = "mechcal: error: "


def _needle_ok(needle, msg):
    if isinstance(needle, re.Pattern):
        return needle.search(msg) is not None
    return needle in msg


def assert_user_error(proc, folder, before, needles, outdir=None):
    """Exit 2; one stderr line naming what it should; no report, no traceback, nothing written."""
    everything = proc.stdout + proc.stderr
    assert "Traceback" not in everything, everything
    assert proc.returncode == 2, (
        f"exit status {proc.returncode}\nstdout: {proc.stdout}\nstderr: {proc.stderr}")
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, f"expected one line on stderr, got {len(lines)}:\n{proc.stderr}"
    msg = lines[0]
    assert msg.startswith(PREFIX), msg
    assert proc.stdout == "", f"stdout should be empty, got:\n{proc.stdout}"
    missing = [n.pattern if isinstance(n, re.Pattern) else n for n in needles if not _needle_ok(n, msg)]
    assert not missing, f"message lacks {missing}: {msg}"
    if outdir is not None:
        assert not outdir.exists(), f"{outdir} was created"
    assert not (folder / "results").exists(), "the pipeline's output.directory was created"
    assert snapshot(folder) == before, "files were written or changed"
    return msg
