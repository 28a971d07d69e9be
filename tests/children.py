"""``python -m quadlog ARGS`` in a child process of its own, without paying the interpreter's
start and the CLI's imports once per child.

A test that needs a command in a process of its own (its exit code, what it wrote to the real
stdout and stderr file descriptors, its peak resident memory ``ru_maxrss``, an address-space
limit) used to start ``python -m quadlog`` afresh: about 1.2 s of CPU each, most of it importing
the CLI and loading compiled kernels, a fifth of the default run's CPU in ``test_bombs`` alone.
Here one server process imports ``quadlog.cli`` once (what ``python -m quadlog`` imports before
it parses anything) and forks a child per command; the child runs ``quadlog`` as ``-m`` does
(``runpy``, ``__main__``, ``sys.argv``), with its own stdout, stderr, environment and working
directory, and ends with its exit code. The server reports the code and the child's own peak
(``wait4``). A fork does not map the server's file-backed pages until it touches them, so the
child's own peak undercounts a fresh process's (by 40-60 MB for ``info``); the figure is
therefore the server's own peak (its imports, which a fresh process also reaches) plus what the
child grew by beyond what it held when forked. Pages the child touches that the server already
held count twice: the figure errs high, not low (measured: ``--version`` 143 MB fresh, 143 MB
here; ``info`` on a ULog 245 and 271 MB; ``identify`` on it 233 and 238 MB; a refused ``info``
196 and 198 MB).

It also measures the command, not pytest: Linux keeps the resident high-water mark of the
process that forks (and execs) in the child's ``ru_maxrss``, so ``python -m quadlog`` started
from pytest itself reported pytest's own size once that was larger (``python -c pass`` from a
parent holding 800 MB: 810 MB), and the memory tests' bound depended on what had run before
them. The server is small (143 MB) and does nothing between commands.

Variables read when a command runs (``QUADLOG_MAX_EXPANSION``, ``QUADLOG_CACHE_DIR``, ``HOME``)
may differ per command; those read on import (``NUMBA_*``) cannot and are refused. A test whose
point is a fresh interpreter (import-time decisions, the ``quadlog`` script, ``-m`` itself)
starts one with ``subprocess`` as before.
"""

from __future__ import annotations

import json
import os
import resource
import select
import signal
import subprocess
import sys
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from tests.paths import REPO

AS_LIMIT = 12 * 10**9
"""The address-space limit of every child (well above the 1 GB the memory tests bound, so a
regression fails the test by a MemoryError, not by taking the machine's memory)."""

_SERVER = r"""
import atexit, json, os, resource, runpy, sys, traceback

import quadlog.cli  # what `python -m quadlog` imports before it parses its arguments

proto_in, proto_out = os.dup(0), os.dup(1)
null = os.open(os.devnull, os.O_RDWR)
os.dup2(null, 0)
os.dup2(null, 1)
buf = b""


def reply(obj):
    os.write(proto_out, (json.dumps(obj) + "\n").encode())


def resident():
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except OSError:
        return 0


def child(req):
    start = resident()
    os.close(proto_in)
    os.close(proto_out)
    os.chdir(req["cwd"])
    os.environ.clear()
    os.environ.update(req["env"])
    for fd, path in ((1, req["stdout"]), (2, req["stderr"])):
        out = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        os.dup2(out, fd)
        os.close(out)
    with open(req["rss"], "w") as fh:
        fh.write(str(start))
    sys.argv = ["-m", *req["args"]]
    code = 0
    try:
        runpy.run_module("quadlog", run_name="__main__", alter_sys=True)
    except SystemExit as exc:  # as the interpreter maps it to an exit status
        if exc.code is None:
            code = 0
        elif isinstance(exc.code, int):
            code = exc.code
        else:
            print(exc.code, file=sys.stderr)
            code = 1
    except BaseException:
        traceback.print_exc()
        code = 1
    try:
        atexit._run_exitfuncs()
        sys.stdout.flush()
        sys.stderr.flush()
    finally:
        os._exit(code)


reply({"ready": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss})
while True:
    while b"\n" not in buf:
        more = os.read(proto_in, 65536)
        if not more:
            os._exit(0)
        buf += more
    line, _, buf = buf.partition(b"\n")
    req = json.loads(line)
    pid = os.fork()
    if pid == 0:
        child(req)
    reply({"pid": pid})
    _, status, usage = os.wait4(pid, 0)
    reply({"code": os.waitstatus_to_exitcode(status), "maxrss": usage.ru_maxrss})
"""


@dataclass(frozen=True)
class Finished:
    """What a child command did: exit code, its stdout and stderr, its peak resident bytes."""

    code: int
    stdout: str
    stderr: str
    peak: int


class QuadlogServer:
    """A process that has imported the CLI and forks one child per :meth:`run`."""

    def __init__(self) -> None:
        self._env = {**os.environ, "PYTHONPATH": str(REPO)}
        self._dir = tempfile.TemporaryDirectory(prefix="quadlog-children-")

        def limit() -> None:
            resource.setrlimit(resource.RLIMIT_AS, (AS_LIMIT, AS_LIMIT))

        self._proc = subprocess.Popen(
            [sys.executable, "-c", _SERVER],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            env=self._env,
            preexec_fn=limit,
        )
        self._floor = self._read(timeout=600.0)["ready"] * 1024
        self._n = 0

    def _read(self, timeout: float) -> dict[str, int]:
        out = self._proc.stdout
        assert out is not None
        ready, _, _ = select.select([out], [], [], timeout)
        if not ready:
            raise TimeoutError(f"the quadlog child server did not answer in {timeout:g} s")
        line = out.readline()
        if not line:
            raise RuntimeError(f"the quadlog child server ended (exit {self._proc.wait()})")
        reply: dict[str, int] = json.loads(line)
        return reply

    def run(
        self,
        *args: str,
        env: Mapping[str, str] | None = None,
        cwd: Path | None = None,
        timeout: float = 300.0,
    ) -> Finished:
        """``python -m quadlog ARGS`` in a child: this process's environment now (with
        ``PYTHONPATH`` at the repository) updated by ``env``, in ``cwd`` (else this one's)."""
        full = {**os.environ, "PYTHONPATH": str(REPO), **(env or {})}
        imported = {k: v for k, v in full.items() if k.startswith("NUMBA_")}
        if imported != {k: v for k, v in self._env.items() if k.startswith("NUMBA_")}:
            raise ValueError("NUMBA_* variables are read on import: start a fresh process")
        self._n += 1
        base = Path(self._dir.name) / str(self._n)
        req = {
            "args": list(args),
            "env": full,
            "cwd": str(cwd or Path.cwd()),
            "stdout": f"{base}.out",
            "stderr": f"{base}.err",
            "rss": f"{base}.rss",
        }
        stdin = self._proc.stdin
        assert stdin is not None
        stdin.write((json.dumps(req) + "\n").encode())
        stdin.flush()
        pid = self._read(timeout=60.0)["pid"]
        try:
            done = self._read(timeout=timeout)
        except TimeoutError:
            os.kill(pid, signal.SIGKILL)
            self._read(timeout=60.0)
            raise
        texts = [Path(f"{base}.{s}").read_text(errors="replace") for s in ("out", "err", "rss")]
        for s in ("out", "err", "rss"):
            Path(f"{base}.{s}").unlink(missing_ok=True)
        start = int(texts[2] or 0)  # what the child held resident when it was forked
        peak = self._floor + max(0, done["maxrss"] * 1024 - start)
        return Finished(done["code"], texts[0], texts[1], peak)

    def close(self) -> None:
        if self._proc.stdin is not None:
            self._proc.stdin.close()
        try:
            self._proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait()
        if self._proc.stdout is not None:
            self._proc.stdout.close()
        self._dir.cleanup()
