"""Start the processes of one ``jax.distributed`` run on this machine, and watch them.

:func:`run_local_processes` runs N command lines at once (typically one program with
``--process-id 0 ... N-1`` and a coordinator from :func:`local_coordinator`), passes
process 0's output through, and when one process fails stops the others and raises
``ChildProcessError`` naming it and its error, so that no process is left behind waiting
for a peer that will never come.
"""

from __future__ import annotations

import collections
import contextlib
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Sequence

JOIN_S = 5.0  # how long to wait for the rest of a stopped process's output
QUIET = ("[Gloo]",)  # lines of the collectives library, not passed through


def available_cores() -> int:
    """The cores this process may run on (its CPU affinity where the system has one)."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def local_coordinator() -> str:
    """``127.0.0.1:PORT`` with a port that is free now (loopback only)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return f"127.0.0.1:{sock.getsockname()[1]}"


def _terminated(signum, frame):
    raise SystemExit(128 + signum)  # unwinds run_local_processes: its processes are killed


@contextlib.contextmanager
def _killed_on_sigterm():
    """SIGTERM to this process (main thread only) kills the processes it started too."""
    try:
        previous = signal.signal(signal.SIGTERM, _terminated)
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


class _Relay:
    """Process 0's output, passed through in order, its last line on stderr held back until
    more output comes: when the process fails, that line is the error that
    :func:`run_local_processes` reports, and is not printed twice."""

    def __init__(self):
        self.lock = threading.Lock()
        self.held = None  # (sink, line)

    def write(self, sink, line: str, *, hold: bool) -> None:
        with self.lock:
            self.release()
            if hold:
                self.held = (sink, line)
            else:
                sink.write(line)
                sink.flush()

    def release(self) -> None:
        if self.held is not None:
            sink, line = self.held
            sink.write(line)
            sink.flush()
            self.held = None


def _pump(stream, tail: collections.deque | None, relay: _Relay | None, sink) -> None:
    """Read ``stream`` to its end: every line to ``relay`` (if any; held back when
    ``tail`` is given), the last non-empty one kept in ``tail``; the [Gloo] lines dropped."""
    for line in iter(stream.readline, ""):
        if line.startswith(QUIET):
            continue
        if tail is not None and line.strip():
            tail.append(line.strip())
        if relay is not None:
            relay.write(sink, line, hold=tail is not None)
    stream.close()


def _outcome(code: int) -> str:
    if code < 0:
        with contextlib.suppress(ValueError):
            return f"was killed by {signal.Signals(-code).name}"
        return f"was killed by signal {-code}"
    return f"exited with code {code}"


def _stop(procs: Sequence[subprocess.Popen]) -> None:
    """SIGKILL to every process still running (JAX handles SIGTERM itself, and a killed
    process leaves only complete files: every checkpoint is written atomically)."""
    for proc in procs:
        if proc.poll() is None:
            proc.kill()
    for proc in procs:
        proc.wait()


GRACE_S = 1.0  # after a failure, how long the others may take to exit on their own


def run_local_processes(commands: Sequence[Sequence[str]], *, env=None, poll_s=0.05) -> None:
    """Run ``commands`` (one per process, process ``i`` is ``commands[i]``) at once.

    Process 0's standard output and error are passed through (less the collectives'
    ``[Gloo]`` lines); the others' output is kept only to name their error. ``env``: their
    environment (default: this one's), with ``PYTHONUNBUFFERED=1``. Returns when every
    process has exited with 0. As soon as one fails, the others are killed (SIGKILL) and
    ``ChildProcessError`` says ``process i of n exited with code c: <its last line>`` (or
    ``was killed by SIGKILL``); an interrupt or a SIGTERM of this process kills them too.
    When several fail at about the same time (within ``GRACE_S``), the lowest-numbered one is
    named (process 0's error is usually the cause of the others').
    """
    n = len(commands)
    if n == 0:
        raise ValueError("commands = []; allowed: one command line per process, at least one")
    procs: list[subprocess.Popen] = []
    errors = [collections.deque(maxlen=1) for _ in range(n)]  # the last line on stderr
    relay, pumps, failed = _Relay(), [], None
    env = {**(os.environ if env is None else env), "PYTHONUNBUFFERED": "1"}  # output in order
    with _killed_on_sigterm():
        try:
            for command in commands:
                proc = subprocess.Popen(
                    list(command), stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                    stderr=subprocess.PIPE, text=True, env=env,
                )  # fmt: skip
                procs.append(proc)
            for i, proc in enumerate(procs):
                for stream, tail, sink in ((proc.stdout, None, sys.stdout),
                                           (proc.stderr, errors[i], sys.stderr)):  # fmt: skip
                    relayed = relay if i == 0 else None
                    pump = threading.Thread(
                        target=_pump, args=(stream, tail, relayed, sink), daemon=True
                    )
                    pump.start()
                    pumps.append(pump)
            while failed is None and any(proc.poll() is None for proc in procs):
                failed = next((i for i, p in enumerate(procs) if p.poll() not in (None, 0)), None)
                time.sleep(poll_s)
            if failed is not None:  # the others' own exits, for a moment: report the first
                deadline = time.monotonic() + GRACE_S
                while time.monotonic() < deadline and any(p.poll() is None for p in procs):
                    time.sleep(poll_s)
                failed = next(i for i, p in enumerate(procs) if p.poll() not in (None, 0))
        finally:
            _stop(procs)
            for pump in pumps:
                pump.join(timeout=JOIN_S)
    if failed is None:
        failed = next((i for i, p in enumerate(procs) if p.returncode != 0), None)
    if procs[0].returncode == 0:
        relay.release()
    if failed is not None:
        code = procs[failed].returncode
        line = f": {errors[failed][-1]}" if errors[failed] and code > 0 else ""
        raise ChildProcessError(f"process {failed} of {n} {_outcome(code)}{line}")
