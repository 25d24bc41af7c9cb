"""The CPU this process runs on, as ``/proc/cpuinfo`` names it (compile options, price and
program keys, and the benchmarks' machine records read it here)."""

from __future__ import annotations

import functools
import platform
from pathlib import Path


@functools.cache
def cpu_info() -> tuple[str, frozenset[str]]:
    """The CPU's model name and instruction-set flags (``avx512f``, ``avx2``, ...): the first
    processor's in ``/proc/cpuinfo``; where there is none, ``platform.processor()`` (or the
    machine type) and no flags."""
    model, flags = "", frozenset()
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        lines = []
    for line in lines:
        if line.startswith("model name") and not model:
            model = line.split(":", 1)[1].strip()
        elif line.startswith("flags") and not flags:
            flags = frozenset(line.split(":", 1)[1].split())
    return model or platform.processor() or platform.machine(), flags
