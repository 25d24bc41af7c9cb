"""An output folder held by one run at a time: a lock file with the holder's PID."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path

LOCK_NAME = ".flexjax.lock"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process: alive
        return True
    return True


def _holder(lock: Path) -> int | None:
    try:
        text = lock.read_text(encoding="utf-8").strip()
    except (OSError, UnicodeDecodeError):
        return None
    return int(text) if text.isdigit() else None


@contextlib.contextmanager
def hold_folder(folder: str | os.PathLike, *, what: str = "folder") -> Iterator[Path]:
    """Hold ``folder`` for this process while the block runs (``folder/.flexjax.lock`` holds
    its PID; created atomically, removed at the end). A folder held by a live process raises
    ``ValueError`` naming the folder, the holder's PID and ``what`` (e.g. ``--out-dir``); a
    lock left by a process that no longer runs (killed) is taken over. A folder created here
    and left empty is removed at the end."""
    folder = Path(folder)
    created = not folder.exists()
    folder.mkdir(parents=True, exist_ok=True)
    lock = folder / LOCK_NAME
    for _ in range(2):
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            pid = _holder(lock)
            if pid is not None and pid != os.getpid() and _alive(pid):
                raise ValueError(
                    f"{what} {folder} is in use by another run (process {pid}, {lock}); "
                    f"allowed: wait for it to finish, or another {what}"
                ) from None
            with contextlib.suppress(FileNotFoundError):
                lock.unlink()  # stale: its process is gone
            continue
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(f"{os.getpid()}\n")
        break
    else:  # pragma: no cover - another process took it between our two tries
        raise ValueError(f"{what} {folder} is in use by another run ({lock}); allowed: retry")
    try:
        yield folder
    finally:
        if _holder(lock) == os.getpid():
            with contextlib.suppress(FileNotFoundError):
                lock.unlink()
        if created:  # a run refused before it wrote anything leaves no empty folder
            with contextlib.suppress(OSError):
                folder.rmdir()
