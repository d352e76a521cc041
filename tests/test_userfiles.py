"""The one reader of user files and the one rule that no output is an input (mechcal.io.userfiles).

In process, at the level of the functions; tests/test_hostile.py runs the same
rules through every command (categories 10 and 13).
"""

from __future__ import annotations

import os
import signal
import threading

import pytest

from mechcal.errors import UserError
from mechcal.io import atomic
from mechcal.io.userfiles import MAX_NAME_BYTES, check_name, check_output, command_files, read_bytes


def test_reads_a_regular_file_and_notes_it_only_within_a_command(tmp_path):
    f = tmp_path / "a.csv"
    f.write_bytes(b"x,y\n1,2\n")
    assert read_bytes(f) == b"x,y\n1,2\n"
    check_output(f)                                # outside a command: no inputs, no refusal
    with command_files():
        read_bytes(f)
        with pytest.raises(UserError, match="one of this command's inputs"):
            check_output(f)
        check_output(tmp_path / "b.csv")           # another file is fine


def test_a_fifo_is_refused_without_waiting(tmp_path):
    fifo = tmp_path / "p.csv"
    os.mkfifo(fifo)
    box = {}
    t = threading.Thread(target=lambda: box.update(err=_error(read_bytes, fifo)), daemon=True)
    t.start()
    t.join(5)
    assert not t.is_alive(), "read_bytes waited on a FIFO"
    assert "not a regular file" in box["err"]


def test_a_link_to_a_device_and_a_directory_are_refused(tmp_path):
    (tmp_path / "zero").symlink_to("/dev/zero")
    assert "not a regular file" in _error(read_bytes, tmp_path / "zero")
    assert "it is a directory" in _error(read_bytes, tmp_path)
    assert "not found" in _error(read_bytes, tmp_path / "none")


def test_the_size_bound_is_in_the_message(tmp_path):
    f = tmp_path / "big.csv"
    f.write_bytes(b"0" * 2048)
    assert "2048 bytes: larger than the 1024 bytes" in _error(read_bytes, f, limit=1024)


def test_a_name_too_long_is_one_line(tmp_path):
    name = "n" * (MAX_NAME_BYTES + 1)
    assert "at most 255" in _error(check_name, tmp_path / name)
    assert "longer than the system takes" in _error(read_bytes, tmp_path / name)
    assert "with what mechcal adds" in _error(check_name, tmp_path / ("n" * 250), extra=8)


def test_every_spelling_of_an_input_is_refused(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "res").mkdir()
    f = tmp_path / "res" / "results.nc"
    f.write_bytes(b"data")
    os.link(f, tmp_path / "hard.nc")
    (tmp_path / "soft.nc").symlink_to(f)
    (tmp_path / "alias").symlink_to("res", target_is_directory=True)
    with command_files():
        read_bytes("res/results.nc")
        for spelling in (f, "res/../res/results.nc", "./res/results.nc", "hard.nc", "soft.nc",
                         "alias/results.nc"):
            assert "one of this command's inputs" in _error(check_output, spelling), spelling
        for folder in ("res", "alias", "."):        # a directory replaced whole may not hold one
            assert "holds res/results.nc" in _error(check_output, folder, directory=True), folder
        check_output("res/other.nc")
    assert f.read_bytes() == b"data"


def test_a_file_read_for_mechcal_itself_is_no_input(tmp_path):
    f = tmp_path / ".mechcal-files"
    f.write_text("results.nc\n")
    with command_files():
        read_bytes(f, note=False)
        check_output(f)


def test_atomic_writes_apply_the_rule(tmp_path):
    f = tmp_path / "t.csv"
    f.write_bytes(b"targets")
    with command_files():
        read_bytes(f)
        with pytest.raises(UserError, match="inputs"):
            atomic.atomic_write(f, b"commands")
        with pytest.raises(UserError, match="holds"):
            atomic.replace_directory(tmp_path, {"results.nc": b"x"})
    assert f.read_bytes() == b"targets"


def test_a_signal_during_the_renames_of_a_pair_comes_after_both(tmp_path):
    seen = []
    previous = signal.signal(signal.SIGUSR1, lambda n, f: None)
    old_deferred = atomic._DEFERRED
    real_replace = os.replace

    def replace(a, b):
        real_replace(a, b)
        seen.append(os.path.basename(b))
        if len(seen) == 1:
            signal.raise_signal(signal.SIGUSR1)     # arrives between the two renames

    try:
        signal.signal(signal.SIGUSR1, lambda n, f: seen.append("signal"))
        atomic._DEFERRED = (signal.SIGUSR1,)
        os.replace = replace
        atomic.atomic_files([(tmp_path / "x.csv", b"data"), (tmp_path / "x.truth.yaml", b"truth")])
    finally:
        os.replace = real_replace
        atomic._DEFERRED = old_deferred
        signal.signal(signal.SIGUSR1, previous)
    assert seen == ["x.csv", "x.truth.yaml", "signal"]


def _error(fn, *args, **kw) -> str:
    with pytest.raises(UserError) as info:
        fn(*args, **kw)
    return str(info.value)
