"""Run every command and Python snippet of README.md and docs/*.md, as shown, from the repository root.

    python benchmarks/run_doc_commands.py [--keep] [--only FILE.md ...] [--list]

What it takes from the fenced blocks (README.md first, then docs/*.md in
alphabetical order, each file's blocks in order):

* every line that starts with ``mechcal`` (or ``$ mechcal``), joined with
  its ``\\`` continuation lines; the shell's comment after `` #`` is dropped.
  It runs as the installed mechcal (``python -P -m mechcal.cli``, no shell).
  A transcript, a ``$ mechcal ...`` line followed in its block by a line
  ``mechcal: error: MESSAGE``, shows an error: it must exit 2 and print that
  message (``...`` in it stands for any text);
* ``pip install PATH`` of a package inside the repository (the example
  plugin): installed with ``--no-deps --target`` into a folder of the run,
  on ``PYTHONPATH`` for the commands after it, so the environment that runs
  this script is not changed (``pip install .`` of mechcal itself is skipped:
  mechcal is the installed one);
* every ```` ```python ```` block, run by one Python process per Markdown
  file (the blocks of a file share their names, as a reader's session
  would), each block's status printed.  A block that is a fragment of a
  class, not meant to run alone, is preceded by the line
  ``<!-- fragment: WHY -->``: its syntax is checked (an indented method
  inside a class) and it is listed as skipped, with the reason.

Everything runs in a fresh temporary copy of the repository (no output
litters the checkout), in that order: a later command may use the files an
earlier one wrote (``mechcal run examples/trijoint_900h/pipeline.yaml``
writes the results ``mechcal command`` reads).  Each is printed with its exit
status (and, on failure, the last lines of its output); the script exits 1
if any failed, 0 otherwise.  There is no substitution list: a placeholder
in a command is a failure (write a runnable example instead).
"""

from __future__ import annotations

import argparse
import os
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: What is not copied into the temporary checkout.
IGNORE = shutil.ignore_patterns(".git", "__pycache__", "*.egg-info", "build", "dist", ".pytest_cache",
                                "results", "*-results", "benchmarks/out")
FENCE = re.compile(r"^(?P<indent> {0,3})```(?P<lang>[\w+-]*)[^\n]*\n(?P<body>.*?)^(?P=indent)```[ \t]*$",
                   re.S | re.M)
FRAGMENT = re.compile(r"<!--\s*fragment:\s*(?P<why>.*?)\s*-->\s*$")
#: Seconds one command may take.
TIMEOUT = 1200


@dataclass
class Step:
    """One thing to run: a command line (``kind`` 'mechcal' or 'pip') or a Python block."""

    doc: str
    line: int
    kind: str
    text: str
    expect_error: str | None = None
    fragment: str | None = None
    blocks: list = field(default_factory=list)


def doc_files(only=None) -> list[Path]:
    files = [ROOT / "README.md"] + sorted((ROOT / "docs").glob("*.md"))
    if only:
        files = [f for f in files if f.name in only or str(f.relative_to(ROOT)) in only]
    return files


def steps_of(path: Path, root: Path = ROOT) -> list[Step]:
    """The commands and Python blocks of one Markdown file, in order (named relative to ``root``)."""
    text = path.read_text(encoding="utf-8")
    doc = str(path.relative_to(root))
    out, python = [], []
    for m in FENCE.finditer(text):
        lang, body = m.group("lang").lower(), m.group("body")
        first = text.count("\n", 0, m.start("body")) + 1
        if lang == "python":
            before = text[:m.start()].rstrip("\n").rsplit("\n", 1)[-1]
            why = FRAGMENT.search(before)
            python.append(Step(doc, first, "python", body, fragment=why.group("why") if why else None))
            continue
        if lang in ("yaml", "toml", "json", "xml"):
            continue
        out.extend(_commands(doc, first, body))
    if python:
        out.append(Step(doc, python[0].line, "python-file", "", blocks=python))
    return out


def _commands(doc, first, body) -> list[Step]:
    lines = body.split("\n")
    steps, i = [], 0
    while i < len(lines):
        start, line = i, lines[i].strip()
        while line.endswith("\\") and i + 1 < len(lines):
            i += 1
            line = line[:-1] + " " + lines[i].strip()
        i += 1
        for part in line.split(" && "):          # `pip install . && mechcal run ...`: each command
            steps.extend(_command(doc, first + start, part.strip(), lines[i:]))
    return steps


def _command(doc, line_number, line, after) -> list[Step]:
    """The step of one command line (none for a line that is no command of ours)."""
    prompt = line.startswith("$ ")
    line = line[2:] if prompt else line
    if re.match(r"^pip install\b", line):
        return [Step(doc, line_number, "pip", _uncomment(line))]
    if not line.startswith("mechcal ") or line.startswith("mechcal: "):
        return []
    expect = None
    if prompt:                  # a transcript: its output runs to the next prompt
        for later in after:
            if later.startswith("$ "):
                break
            if later.startswith("mechcal: error: "):
                expect = later[len("mechcal: error: "):].strip()
                break
    return [Step(doc, line_number, "mechcal", _uncomment(line), expect)]


def _uncomment(line: str) -> str:
    """The command without the shell comment that follows it (`` # ...``)."""
    return " ".join(shlex.split(line, comments=True))


def run_mechcal(step, cwd, env) -> tuple[int, str]:
    argv = shlex.split(step.text)[1:]
    proc = subprocess.run([sys.executable, "-P", "-m", "mechcal.cli", *argv], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=TIMEOUT, stdin=subprocess.DEVNULL)
    output = proc.stdout + proc.stderr
    if step.expect_error is None:
        return (0 if proc.returncode == 0 else proc.returncode), output
    pattern = ".*?".join(re.escape(p.strip()) for p in step.expect_error.split("..."))
    ok = proc.returncode == 2 and re.search(pattern, proc.stderr) is not None
    note = "" if ok else f"\nexpected exit 2 and 'mechcal: error: {step.expect_error}'"
    return (0 if ok else 1), output + note


def run_pip(step, cwd, env, site) -> tuple[int, str]:
    args = shlex.split(step.text)[2:]
    targets = [a for a in args if not a.startswith("-")]
    if targets in ([], ["."]) or any(t.startswith((".[", '".[')) for t in targets):
        return -1, "mechcal itself: the installed one is used"
    cmd = [sys.executable, "-m", "pip", "install", "--quiet", "--disable-pip-version-check", "--no-deps",
           "--target", str(site), *[a for a in args if a not in ("-e", "--editable")]]
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=TIMEOUT)
    return proc.returncode, proc.stdout + proc.stderr


RUNNER = r'''
import sys, traceback, warnings
blocks = {blocks!r}
ns = {{"__name__": "__main__"}}
status = 0
for line, fragment, code in blocks:
    if fragment:             # not run alone; its syntax is checked (a method: inside a class)
        import textwrap
        body = code if not code[:1].isspace() else "class _Fragment:\n" + textwrap.indent(
            textwrap.dedent(code), "    ")
        try:
            compile(body, f"{doc}:{{line}}", "exec")
            print(f"@@ {{line}} fragment", flush=True)
        except SyntaxError as exc:
            status = 1
            print(f"@@ {{line}} failed fragment with a syntax error: {{exc}}", flush=True)
        continue
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            exec(compile(code, f"{doc}:{{line}}", "exec"), ns)
        print(f"@@ {{line}} ok", flush=True)
    except BaseException as exc:
        status = 1
        text = "".join(traceback.format_exception_only(type(exc), exc)).strip().replace("\n", " | ")
        print(f"@@ {{line}} failed {{text}}", flush=True)
sys.exit(status)
'''


def run_python(step, cwd, env, work) -> list[tuple[int, str, int]]:
    """Each block's ``(status, message, line)``: one process for the file's blocks, in order."""
    blocks = [(b.line, b.fragment, b.text) for b in step.blocks]
    runner = work / f"snippets_{step.doc.replace('/', '_')}.py"
    runner.write_text(RUNNER.format(blocks=blocks, doc=step.doc), encoding="utf-8")
    proc = subprocess.run([sys.executable, "-P", str(runner)], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=TIMEOUT, stdin=subprocess.DEVNULL)
    seen = {}
    for text in proc.stdout.splitlines():
        if text.startswith("@@ "):
            _, line, what, *rest = text.split(" ", 3)
            seen[int(line)] = (what, rest[0] if rest else "")
    out = []
    for b in step.blocks:
        what, msg = seen.get(b.line, ("failed", (proc.stderr.strip().splitlines() or ["did not run"])[-1]))
        status = {"ok": 0, "fragment": -1}.get(what, 1)
        out.append((status, f"fragment: {b.fragment}" if status == -1 else msg, b.line))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", nargs="+", metavar="FILE.md", help="these Markdown files only")
    ap.add_argument("--list", action="store_true", help="list what would run, run nothing")
    ap.add_argument("--keep", action="store_true", help="keep the temporary copy (its path is printed)")
    args = ap.parse_args(argv)
    steps = [s for f in doc_files(args.only) for s in steps_of(f)]
    if args.list:
        for s in steps:
            what = s.text if s.kind != "python-file" else f"{len(s.blocks)} python block(s)"
            print(f"{s.doc}:{s.line}: {what}")
        return 0
    work = Path(tempfile.mkdtemp(prefix="mechcal-docs-"))
    copy, site = work / "repo", work / "site"
    shutil.copytree(ROOT, copy, ignore=IGNORE)
    env = dict(os.environ)
    env.setdefault("MECHCAL_CACHE_DIR", str(work / "cache"))
    env["PYTHONPATH"] = os.pathsep.join([str(site)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    failed, counts = [], {"ok": 0, "failed": 0, "skipped": 0}
    print(f"running the commands of README.md and docs/*.md in a copy of {ROOT}: {copy}")
    t0 = time.monotonic()
    try:
        for s in steps:
            if s.kind == "python-file":
                results = run_python(s, copy, env, work)
            elif s.kind == "pip":
                results = [(*run_pip(s, copy, env, site), s.line)]
            else:
                results = [(*run_mechcal(s, copy, env), s.line)]
            for status, output, line in results:
                label = {0: "ok", -1: "skipped"}.get(status, "FAILED")
                counts["ok" if status == 0 else "skipped" if status == -1 else "failed"] += 1
                what = s.text if s.kind != "python-file" else f"```python block at line {line}"
                shown = f"  (expects: mechcal: error: {s.expect_error})" if s.expect_error else ""
                print(f"[{label:>7} {'' if status == -1 else status:>2}] {s.doc}:{line}: {what}{shown}",
                      flush=True)
                if status == -1:
                    print(f"          {output}")
                elif status != 0:
                    failed.append(f"{s.doc}:{line}")
                    for text in output.strip().splitlines()[-4:]:
                        print(f"          | {text}")
    finally:
        if args.keep:
            print(f"kept: {work}")
        else:
            shutil.rmtree(work, ignore_errors=True)
    print(f"{counts['ok']} passed, {counts['failed']} failed, {counts['skipped']} skipped "
          f"({time.monotonic() - t0:.0f} s)")
    if failed:
        print("failed: " + ", ".join(failed))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
