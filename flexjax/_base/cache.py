"""flexjax's cache folder, the switch of its on-disk caches (compiled executables: JAX's
compilation cache, flexjax's stored programs), and the one wrapper of JAX's cache reader."""

from __future__ import annotations

import contextlib
import os
import threading
from pathlib import Path

# FLEXJAX_COMPILATION_CACHE: the values that turn the compilation cache on and off
CACHE_ON = ("1", "on", "true", "yes")
CACHE_OFF = ("0", "off", "false", "no")


def compilation_cache_wanted() -> bool:
    """``$FLEXJAX_COMPILATION_CACHE`` read (default on): ``ValueError`` naming the variable,
    its value and the accepted values for any other word (a typo must not leave it on)."""
    value = os.environ.get("FLEXJAX_COMPILATION_CACHE", "1")
    word = value.strip().lower()
    if word in CACHE_ON or word in CACHE_OFF:
        return word in CACHE_ON
    raise ValueError(
        f"FLEXJAX_COMPILATION_CACHE = {value!r}; allowed: {' / '.join(CACHE_ON)} (on, the "
        f"default) or {' / '.join(CACHE_OFF)} (off)"
    )


def cache_root() -> Path:
    """flexjax's cache folder: ``$FLEXJAX_CACHE_DIR``, else ``~/.cache/flexjax``."""
    return Path(os.environ.get("FLEXJAX_CACHE_DIR") or Path.home() / ".cache" / "flexjax")


_READS = threading.local()  # .skip: this thread's compiles do not read JAX's cache
_REPLACED: list[Path] = []  # the cache folder whose unreadable entries are deleted


def _wrap_reads() -> bool:
    """Wrap JAX's cache reader once (where this JAX has it; else nothing changes, False):
    a thread inside :func:`cache_unread` reads nothing; an entry that cannot be read is
    deleted from the folder given to :func:`replace_unreadable_entries`."""
    try:
        from jax._src import compilation_cache
    except ImportError:  # pragma: no cover - another JAX layout
        return False
    read = getattr(compilation_cache, "get_executable_and_time", None)
    if read is None:  # pragma: no cover - another JAX layout
        return False
    if getattr(read, "_flexjax_wrapped", False):
        return True

    def get_executable_and_time(cache_key, *args, **kwargs):
        if getattr(_READS, "skip", False):
            return None, None
        try:
            return read(cache_key, *args, **kwargs)
        except Exception:
            for folder in _REPLACED:
                with contextlib.suppress(OSError):
                    (folder / f"{cache_key}-cache").unlink()
            raise  # JAX warns once and compiles; the compile writes a fresh entry

    get_executable_and_time._flexjax_wrapped = True
    compilation_cache.get_executable_and_time = get_executable_and_time
    return True


def replace_unreadable_entries(folder: Path) -> None:
    """An entry of ``folder`` JAX cannot read (a file truncated by a killed process) is
    deleted when the read fails, so the compile that follows writes a good one: JAX never
    overwrites an existing entry, and would warn and recompile on every later run."""
    _REPLACED[:] = [Path(folder)]
    _wrap_reads()


@contextlib.contextmanager
def cache_unread():
    """Compiles in this block (this thread) do not read JAX's persistent compilation cache.

    XLA:CPU's executable loaded from that cache serialises without its kernels: stored
    again, it loads in a later process and fails at its first call ("NOT_FOUND: Function
    ... not found"). A stored program is therefore compiled by XLA itself."""
    _wrap_reads()
    _READS.skip = True
    try:
        yield
    finally:
        _READS.skip = False
