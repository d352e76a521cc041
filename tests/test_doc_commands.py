"""The commands of README.md and docs/: what benchmarks/run_doc_commands.py takes from them, and that
each is a command mechcal's parser accepts as written (no placeholder).  The script itself runs them
all (.ci/run)."""

from __future__ import annotations

import importlib.util
import shlex
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _script():
    path = REPO / "benchmarks" / "run_doc_commands.py"
    spec = importlib.util.spec_from_file_location("run_doc_commands", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("run_doc_commands", module)    # (dataclasses look their module up)
    spec.loader.exec_module(module)
    return module


def test_extraction(tmp_path):
    rdc = _script()
    doc = tmp_path / "probe.md"
    doc.write_text("intro\n\n```\nmechcal simulate -m x \\\n    --seed 1 -o a.csv   # a comment\n"
                   "pip install . && mechcal run p.yaml\nnot a command\n```\n\n```text\n"
                   "$ mechcal design select p.yaml --count 500 -o c.csv\n"
                   "mechcal: error: --count: 500 poses ... candidates\n$ mechcal plugins\n```\n\n"
                   "<!-- fragment: a method -->\n```python\n    def f(self):\n        ...\n```\n"
                   "```python\nx = 1\n```\n```yaml\nmechcal: not a command\n```\n", encoding="utf-8")
    steps = rdc.steps_of(doc, tmp_path)
    assert [(s.kind, s.text) for s in steps[:5]] == [
        ("mechcal", "mechcal simulate -m x --seed 1 -o a.csv"), ("pip", "pip install ."),
        ("mechcal", "mechcal run p.yaml"), ("mechcal", "mechcal design select p.yaml --count 500 -o c.csv"),
        ("mechcal", "mechcal plugins")]
    assert steps[3].expect_error == "--count: 500 poses ... candidates" and steps[4].expect_error is None
    assert steps[0].line == 4
    py = steps[5]
    assert py.kind == "python-file" and [b.fragment for b in py.blocks] == ["a method", None]


def _commands():
    rdc = _script()
    return [s for f in rdc.doc_files() for s in rdc.steps_of(f) if s.kind == "mechcal"]


@pytest.mark.parametrize("step", _commands(), ids=lambda s: f"{s.doc}:{s.line}")
def test_every_documented_command_parses_as_written(step):
    """A placeholder (RESULTS_DIR, design|table|urdf, [--candidates FILE]) fails here already."""
    from mechcal.cli import _parser

    argv = shlex.split(step.text)[1:]
    try:
        _parser().parse_args(argv)
    except SystemExit as exc:
        pytest.fail(f"{step.doc}:{step.line}: {step.text!r} does not parse (exit {exc.code})")
    for word in argv:
        assert not (word.isupper() and len(word) > 3 and "_" in word), f"{step.text!r}: placeholder {word}"
