"""An output folder held by one run at a time: ``folder/.flexjax.lock``, locked with
``flock`` for as long as the run holds the folder.

The kernel's lock is the truth, not the file's text: it is released when its process ends,
killed or not, so no lock can go stale, and taking a free lock is one atomic call, so two
runs can never both enter (a lock file that is empty, half written, names PID 0, PID 1, a
huge number or a reused PID is simply not locked). The file holds the holder's PID, its start
time and its command, to name it when another run is refused. A lock file whose path was
unlinked or replaced after it was opened (its holder ended and removed it) is opened again.
Nested ``hold_folder`` blocks on one folder in one process hold it once, until the outermost
ends.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import sys
import time
from collections.abc import Iterator
from pathlib import Path

LOCK_NAME = ".flexjax.lock"
_HELD: set[str] = set()  # resolved folders this process holds


def _after_open() -> None:
    """A hook between opening the lock file and locking it (the tests inject a delay)."""


def _describe(fd: int) -> str:
    try:
        text = os.pread(fd, 400, 0).decode("utf-8", "replace").strip()
    except OSError:
        return "unknown holder"
    return " ".join(text.split()) or "unknown holder"


def _missing_parents(folder: Path) -> list[Path]:
    """The folders ``mkdir(parents=True)`` of ``folder`` would create, deepest first."""
    out = []
    while not folder.exists() and folder != folder.parent:
        out.append(folder)
        folder = folder.parent
    return out


def _acquire(lock: Path, folder: Path, what: str) -> int:
    while True:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            _after_open()
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = _describe(fd)
                raise ValueError(
                    f"{what} {folder} is in use by another run ({holder}; {lock}); allowed: "
                    f"wait for it to finish or stop that process (its lock ends with it), or "
                    f"another {what}"
                ) from None
            try:
                same = os.fstat(fd).st_ino == os.stat(lock).st_ino
            except FileNotFoundError:
                same = False
            if not same:  # its holder ended and removed the file after we opened it
                os.close(fd)
                continue
            os.ftruncate(fd, 0)
            command = " ".join(sys.argv[:3])[:200]
            stamp = time.strftime("%Y-%m-%d %H:%M:%S")
            os.pwrite(fd, f"process {os.getpid()} since {stamp}: {command}\n".encode(), 0)
            return fd
        except BaseException:
            with contextlib.suppress(OSError):
                os.close(fd)
            raise


@contextlib.contextmanager
def hold_folder(folder: str | os.PathLike, *, what: str = "folder") -> Iterator[Path]:
    """Hold ``folder`` for this process while the block runs (module doc). A folder another
    process holds raises ``ValueError`` naming the folder, the holder (PID, start, command)
    and ``what`` (e.g. ``--out-dir``), before any work. Folders created here and left empty
    (``a/b/c`` and the ``a/``, ``a/b/`` made for it) are removed at the end."""
    folder = Path(folder)
    key = str(folder.resolve())
    if key in _HELD:  # nested in this process: held already, released by the outermost
        yield folder
        return
    created = _missing_parents(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        lock = folder / LOCK_NAME
        fd = _acquire(lock, folder, what)
    except BaseException:
        _remove_empty(created)
        raise
    _HELD.add(key)
    try:
        yield folder
    finally:
        _HELD.discard(key)
        with contextlib.suppress(FileNotFoundError):
            lock.unlink()  # while still locked: a waiter that opened it sees the unlink
        os.close(fd)
        _remove_empty(created)


def _remove_empty(created: list[Path]) -> None:
    """Remove the folders of ``created`` (deepest first) that are empty."""
    for path in created:
        try:
            path.rmdir()
        except OSError:
            return
