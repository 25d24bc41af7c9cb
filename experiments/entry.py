"""The ``flexjax`` console entry (and ``python -m experiments``): Ctrl-C at any moment, while
the command line is still importing flexjax and JAX included, exits 130 with one line."""

from __future__ import annotations

import os
import signal
import sys

INTERRUPTED = 130


def _leave(code: int) -> None:
    """Exit with ``code``; after Ctrl-C without the interpreter's shutdown, which can crash
    while XLA still compiles in its own threads (a segmentation fault instead of 130)."""
    if code != INTERRUPTED:
        raise SystemExit(code)
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except Exception:  # noqa: BLE001 - a closed pipe: nothing left to say
            pass
    os._exit(INTERRUPTED)


def _before_the_command(signum, frame) -> None:
    """SIGINT while importing and parsing: nothing is written yet, so leave at once (a
    KeyboardInterrupt raised inside an extension's import becomes an ImportError there)."""
    os.write(2, b"flexjax: interrupted (Ctrl-C) before the command started\n")
    os._exit(INTERRUPTED)


def _after_the_command(signum, frame) -> None:
    """SIGINT once the command has returned (flushing, JAX's exit handlers): its files are
    complete; leave at once, as a KeyboardInterrupt raised inside an exit handler is
    printed as ignored and the process would exit 0."""
    try:
        sys.stdout.flush()
    except Exception:  # noqa: BLE001 - a closed pipe: nothing left to say
        pass
    os.write(2, b"flexjax: interrupted (Ctrl-C) while exiting; the files it wrote are complete\n")
    os._exit(INTERRUPTED)


def main() -> None:
    signal.signal(signal.SIGINT, _before_the_command)  # the command restores Python's own
    try:
        from .cli import main as run

        code = run()
    except KeyboardInterrupt:  # before the command started (importing, parsing)
        print("flexjax: interrupted (Ctrl-C) before the command started", file=sys.stderr)
        code = INTERRUPTED
    signal.signal(signal.SIGINT, _after_the_command)
    _leave(code)
