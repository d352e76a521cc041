"""``python -m mechcal.cli ARGS`` for the tests, without paying for a fresh interpreter each time.

Not a test module.  A server process, started once per test session, imports
mechcal and its heavy dependencies (numpy, scipy, xarray, pyarrow, ...; about
2 s of a command's start-up) and then forks for every command:

* the *supervisor* (a fork of the server) forks the *worker* and waits for
  it.  Its deadline counts the worker's own time: wall-clock time minus the
  time the worker sat runnable but waiting for a CPU (``run_delay`` of
  ``/proc/PID/schedstat``: the machine's load, not the command's doing), with
  a wall-clock backstop; past it the worker's process group is killed.  It
  reports the exit status and the worker's wall, CPU, run-delay and own seconds;
* the *worker* is the command: its own process group, the case's working
  directory, environment (``os.environ`` replaced; ``sys.path`` as ``python -m``
  builds it from the folder and ``PYTHONPATH``, import caches emptied), stdin,
  stdout and stderr redirected to files, and then
  ``runpy.run_module("mechcal.cli", run_name="__main__")``, as
  ``python -m mechcal.cli`` does.  It ends as an interpreter ends (:func:`_exit`):
  the exit status, an uncaught exception's traceback, a signal are the command's.

Nothing of mechcal has run in the server (its caches, the plugin registry, the
generated-code modules are empty in every worker), and no state goes from one
command to the next.  A command whose environment changes what an interpreter
reads at start-up (``PYTHON*`` but PYTHONPATH, locale, BLAS and Dask settings,
...) or that asks for ``fresh=True`` is run by ``execve`` of a new interpreter
instead, from the same supervisor (same deadline and measurements).
Tests of start-up itself (what a command imports, how long it takes) use
``subprocess`` directly.  Every command gets SIGINT as an interactive shell
gives it (Ctrl-C interrupts), whatever the test session inherited.  Forks share the server's string
hash seed: a test that two commands give the same bytes runs one of them with
``fresh=True`` (a set's order in one process must not make them agree).
"""

from __future__ import annotations

import json
import os
import re
import select
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

#: What a command of the CLI imports (``python -X importtime -m mechcal.cli run ...``), imported once by
#: the server; a name that does not import (renamed, an extra not installed) is skipped.
PRELOAD = """
    numpy scipy scipy.linalg scipy.optimize scipy.sparse scipy.sparse.linalg scipy.spatial scipy.special
    scipy.stats pandas xarray h5netcdf h5py pyarrow pyarrow.csv pydantic yaml pluggy threadpoolctl tqdm sympy
    matplotlib matplotlib.figure matplotlib.backends.backend_agg mpl_toolkits.mplot3d pymoo dask distributed
    mechcal mechcal.api mechcal.cli mechcal.plugin mechcal.plugins mechcal.plugins.registry mechcal.pipeline
    mechcal.pipeline.run mechcal.report mechcal.results mechcal.simulation mechcal.study mechcal.io
    mechcal.mechanisms mechcal.mechanisms.symbolic mechcal.objectives.builtin mechcal.optimizers.builtin
    mechcal.stages mechcal.cli.run mechcal.cli.plugins mechcal.cli.simulate mechcal.cli.design
    mechcal.cli.study mechcal.cli.command mechcal.cli.export
""".split()

#: A command's deadline in wall-clock seconds: ``WALL_FACTOR * timeout + WALL_EXTRA`` (``timeout`` is counted
#: in its own time, which a busy machine does not stretch; this only bounds what that cannot see).
WALL_FACTOR, WALL_EXTRA = 4.0, 60.0

#: Environment variables read when an interpreter (or a preloaded module) starts: a command whose value
#: differs from the server's is run in a fresh interpreter.
STARTUP = re.compile(r"^(PYTHON(?!PATH$).*|LANG|LANGUAGE|LC_.*|TZ|OPENBLAS_.*|OMP_.*|MKL_.*|GOTO.*|DASK_.*"
                     r"|MPL.*|MATPLOTLIB.*|NUMPY_.*|SCIPY_.*|ARROW_.*|HDF5_.*|XDG_CONFIG_HOME)$")


# =========================================================================== the server (its own process)
def _serve(path: str) -> None:
    import importlib

    for name in PRELOAD:
        try:
            importlib.import_module(name)
        except Exception:           # an optional extra not installed, a module renamed: just not preloaded
            pass
    own = os.environ.get("PYTHONPATH", "")
    own = [p for p in own.split(os.pathsep) if p]
    base_path = [p for p in sys.path[1:] if p not in own]      # [0]: this file's folder
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    listener.bind(path)
    listener.listen(64)
    listener.settimeout(1.0)
    sys.stdout.write("ready\n")
    sys.stdout.flush()
    sys.stderr.flush()
    parent = os.getppid()
    while os.getppid() == parent:           # the test session is gone: so is the server
        _reap()
        try:
            conn, _ = listener.accept()
        except TimeoutError:
            continue
        conn.settimeout(None)
        request = json.loads(_recv_line(conn))
        if os.fork() == 0:                  # the supervisor
            try:
                listener.close()
                _supervise(conn, request, base_path)
            finally:
                os._exit(0)
        conn.close()


def _reap():
    while True:
        try:
            pid, _ = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            return
        if pid == 0:
            return


def _recv_line(conn) -> str:
    data = b""
    while not data.endswith(b"\n"):
        chunk = conn.recv(1 << 16)
        if not chunk:
            break
        data += chunk
    return data.decode("utf-8")


def _supervise(conn, req, base_path):
    t0 = time.monotonic()
    pid = os.fork()
    if pid == 0:
        try:
            conn.close()
            _worker(req, base_path)         # ends with os._exit
        except BaseException:
            import traceback

            traceback.print_exc()           # (on the case's stderr if it got that far)
        finally:
            os._exit(255)
    try:
        os.setpgid(pid, pid)
    except OSError:                         # the worker did it first (or is gone)
        pass
    timeout = req["timeout"]
    backstop = t0 + WALL_FACTOR * timeout + WALL_EXTRA
    try:
        fd = os.pidfd_open(pid)
    except (AttributeError, OSError):
        fd = None
    timed_out = False
    while True:
        if fd is not None:
            done = bool(select.select([fd], [], [], 0.2)[0])
        else:
            done = os.waitid(os.P_PID, pid, os.WEXITED | os.WNOHANG | os.WNOWAIT) is not None
            if not done:
                time.sleep(0.05)
        if done:
            break
        now = time.monotonic()
        if now - t0 - (_run_delay(pid) or 0.0) > timeout or now > backstop:
            timed_out = True
            _kill_group(pid)
            break
    os.waitid(os.P_PID, pid, os.WEXITED | os.WNOWAIT)          # a zombie: its schedstat still readable
    run_delay = _run_delay(pid)
    _kill_group(pid)                        # what it left running (a cluster's workers)
    _, status, usage = os.wait4(pid, 0)
    wall = time.monotonic() - t0
    reply = {"status": status, "timed_out": timed_out, "wall": wall, "cpu": usage.ru_utime + usage.ru_stime,
             "own": wall - (run_delay or 0.0), "run_delay": run_delay}
    conn.sendall((json.dumps(reply) + "\n").encode("utf-8"))
    conn.close()


def _kill_group(pid):
    try:
        os.killpg(pid, signal.SIGKILL)
    except OSError:
        pass


def _run_delay(pid):
    """Seconds the process's main thread was runnable but not running (the load), or None."""
    try:
        with open(f"/proc/{pid}/schedstat") as fh:
            return int(fh.read().split()[1]) / 1e9
    except (OSError, IndexError, ValueError):
        return None


def _worker(req, base_path):
    os.setpgid(0, 0)
    for fd, (name, flags) in enumerate(((req["stdin"] or os.devnull, os.O_RDONLY),
                                        (req["stdout"], os.O_WRONLY), (req["stderr"], os.O_WRONLY))):
        new = os.open(name, flags)
        os.dup2(new, fd)
        os.close(new)
    os.chdir(req["cwd"])
    env = req["env"]
    # Ctrl-C as a terminal delivers it, whatever the test session inherited: a session started in the
    # background (nohup, `cmd &` in a script) ignores SIGINT, and so would every command it runs.
    signal.signal(signal.SIGINT, signal.SIG_DFL if req["exec"] else signal.default_int_handler)
    if req["exec"]:
        for sig in (signal.SIGPIPE, signal.SIGXFSZ):       # as subprocess does (restore_signals)
            signal.signal(sig, signal.SIG_DFL)
        os.closerange(3, 1 << 16)
        try:
            os.execve(req["argv"][0], req["argv"], env)
        finally:
            os._exit(127)
    os.environ.clear()
    os.environ.update(env)
    extra = [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
    sys.path[:] = [os.getcwd(), *extra, *base_path]
    sys.path_importer_cache.clear()
    import importlib
    import random

    importlib.invalidate_caches()           # (importlib.metadata's too: entry points of new folders)
    tempfile.tempdir = None                  # TMPDIR as this command has it
    random.seed()
    if "numpy" in sys.modules:               # a fresh interpreter's global generator is seeded afresh
        sys.modules["numpy"].random.seed()
    import runpy

    sys.argv = ["-m", *req["argv"]]
    try:
        runpy.run_module("mechcal.cli", run_name="__main__", alter_sys=True)   # sys.exit(main())
        code = 0
    except SystemExit as exc:
        code = _exit_code(exc.code)
    except BaseException as exc:            # as the interpreter does: the traceback, exit 1 (Ctrl-C: SIGINT)
        sys.excepthook(type(exc), exc, exc.__traceback__)
        code = -signal.SIGINT if isinstance(exc, KeyboardInterrupt) else 1
    _exit(code)


def _exit_code(code) -> int:
    if code is None:
        return 0
    if isinstance(code, int):
        return code
    print(code, file=sys.stderr)
    return 1


def _exit(code: int):
    """End the worker as an interpreter ends, but without its module teardown.

    Tearing down the server's 2,500 modules touches every page the fork shares
    with the server (copy-on-write): 1 CPU second per command.  What the command
    can see of an exit is kept: non-daemon threads are waited for, the atexit
    functions (weakref.finalize, a cluster's shutdown, ...) run, stdout and stderr
    are flushed (exit status 120 if that fails).  Not kept: finalizers of objects
    still alive at exit (a leaked file object's unflushed buffer is not written).
    """
    import atexit
    import threading

    threading._shutdown()
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except Exception:
            code = 120 if code == 0 else code
    if code == -signal.SIGINT:
        signal.signal(signal.SIGINT, signal.SIG_DFL)
        os.kill(os.getpid(), signal.SIGINT)
    os._exit(code & 0xFF)


# =========================================================================== the client (the test process)
class Expired(subprocess.TimeoutExpired):
    """A command stopped: no answer within its deadline."""

    def __init__(self, cmd, timeout, output, stderr, reply):
        super().__init__(cmd, timeout, output, stderr)
        self.wall, self.cpu, self.own = reply["wall"], reply["cpu"], reply["own"]

    def __str__(self):
        return (f"{' '.join(map(str, self.cmd[3:]))}: no answer within {self.timeout:.0f} s of its own time "
                f"(killed after {self.wall:.1f} s, {self.cpu:.1f} CPU s)")


class Runner:
    """Runs commands through the server; thread-safe (one connection per command)."""

    def __init__(self, env: dict, folder: Path):
        self.env = dict(env)
        self.folder = Path(folder)
        self.socket = str(self.folder / "s")
        self.lock = threading.Lock()
        self.count = 0
        self.server = subprocess.Popen([sys.executable, __file__, self.socket], env=self.env,
                                       stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, text=True,
                                       cwd=self.folder)
        line = self.server.stdout.readline()
        if line != "ready\n":
            raise RuntimeError(f"the CLI server did not start (exit {self.server.poll()})")

    def close(self):
        self.server.terminate()
        self.server.wait(30)

    def forks(self, env: dict) -> bool:
        """Whether a command with ``env`` can run in a fork of the server (not a fresh interpreter)."""
        names = {k for k in (*env, *self.env) if STARTUP.match(k)}
        return all(env.get(k) == self.env.get(k) for k in names)

    def run(self, args, *, cwd, env=None, timeout=300.0, input=None, fresh=False,
            errors="strict") -> subprocess.CompletedProcess:
        """``python -m mechcal.cli ARGS`` in ``cwd``; a CompletedProcess (text).

        ``timeout``: seconds of the command's own time (wall-clock time minus the time it waited for a
        CPU: not the machine's load), at most :data:`WALL_FACTOR` times that in wall-clock time (plus
        :data:`WALL_EXTRA`); then it is killed and :class:`Expired` (a ``subprocess.TimeoutExpired``)
        is raised.  The result has ``wall``, ``cpu`` (user + system), ``run_delay`` (waiting for a CPU;
        None where the system does not say) and ``own`` (``wall - run_delay``) seconds.
        """
        args = [str(a) for a in args]
        if not Path(cwd).is_dir():          # as subprocess.run says it
            raise FileNotFoundError(2, "No such file or directory", str(cwd))
        env = dict(self.env if env is None else env)
        fork = not fresh and self.forks(env)
        argv = args if fork else [sys.executable, "-m", "mechcal.cli", *args]
        with self.lock:
            self.count += 1
            tag = self.count
        files = [self.folder / f"{tag}.{s}" for s in ("in", "out", "err")]
        if input is not None:
            files[0].write_bytes(input.encode("utf-8") if isinstance(input, str) else input)
        for f in files[1:]:
            f.write_bytes(b"")
        req = {"exec": not fork, "argv": argv, "cwd": str(Path(cwd).resolve()), "env": env,
               "stdin": str(files[0]) if input is not None else None, "stdout": str(files[1]),
               "stderr": str(files[2]), "timeout": float(timeout)}
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as conn:
            conn.connect(self.socket)
            conn.sendall((json.dumps(req) + "\n").encode("utf-8"))
            reply = json.loads(_recv_line(conn))
        out, err = (f.read_bytes().decode("utf-8", errors) for f in files[1:])
        for f in files:
            f.unlink(missing_ok=True)
        shown = [sys.executable, "-m", "mechcal.cli", *args]
        if reply["timed_out"]:
            raise Expired(shown, timeout, out, err, reply)
        proc = subprocess.CompletedProcess(shown, os.waitstatus_to_exitcode(reply["status"]), out, err)
        for k in ("wall", "cpu", "run_delay", "own"):
            setattr(proc, k, reply[k])
        proc.forked = fork
        return proc


if __name__ == "__main__":
    _serve(sys.argv[1])
