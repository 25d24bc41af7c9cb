"""Compiler options of the loop's executables, and the persistent compilation cache.

On a CPU with AVX-512, XLA's default vector width is 256 bits; asking for 512 makes every
elementwise kernel of the batched step body handle 8 float64 scenarios per instruction
instead of 4 (same operations, same results: measured 1.3-1.4x on the PD batch). Where the
CPU lacks AVX-512, the backend is not the CPU, or this jaxlib does not know the option, no
option is passed.
"""

from __future__ import annotations

import functools
import os
import sys
from pathlib import Path

import jax

from .._base.cache import cache_root, compilation_cache_wanted, replace_unreadable_entries
from .._base.machine import cpu_info

_WIDE = {"xla_cpu_prefer_vector_width": 512}


@functools.cache
def compiler_options() -> dict:
    """The options to compile the loop with (decided once, at the first compile: the
    backend is then fixed)."""
    if jax.default_backend() != "cpu" or "avx512f" not in cpu_info()[1]:
        return {}
    try:  # an older jaxlib refuses options it does not know
        jax.jit(lambda x: x + 1.0, compiler_options=_WIDE).lower(1.0).compile()
    except Exception:  # noqa: BLE001 - any refusal means: compile without it
        return {}
    return dict(_WIDE)


def use_compilation_cache(directory: str | os.PathLike | None = None) -> Path | None:
    """Keep compiled executables on disk (JAX's persistent compilation cache), so a later
    process that builds the same loop loads it instead of compiling it again (a second
    ``flexjax tune`` on one machine: 114 s -> 65 s, docs/performance.md). Tracing is not
    cached; results are the same bit for bit (the same executable).

    ``directory``: default ``cache_root() / "xla"``. Where a cache folder is already set
    (``JAX_COMPILATION_CACHE_DIR``), or ``FLEXJAX_COMPILATION_CACHE`` is off (``0``, ``off``,
    ``false``, ``no``), nothing changes; another value is a ``ValueError`` naming it.
    Returns the folder in use (None: none)."""
    current = jax.config.jax_compilation_cache_dir
    if current:
        return Path(current)
    if not compilation_cache_wanted():
        return None
    folder = Path(directory) if directory is not None else cache_root() / "xla"
    try:
        str(folder).encode("utf-8")  # XLA takes the path as UTF-8 text
    except UnicodeEncodeError:
        print(f"note: the compilation cache folder {str(folder)!r} is not UTF-8 text: "
              "compiling without the cache", file=sys.stderr)  # fmt: skip
        return None
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:  # an unwritable home: compile as before
        return None
    jax.config.update("jax_compilation_cache_dir", str(folder))
    replace_unreadable_entries(folder)
    return folder
