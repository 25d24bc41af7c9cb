"""The machine a benchmark runs on (devices, CPU, load, memory), fresh processes with XLA
host devices, and the timing helpers every table uses."""

from __future__ import annotations

import json
import math
import os
import platform
import resource
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import jax

import flexjax as fj

ROOT = Path(__file__).resolve().parents[2]


def log(line: str) -> None:
    """A progress line on stderr (the tables go to stdout)."""
    print(line, file=sys.stderr, flush=True)


def quiet(line: str) -> None:
    """No progress lines."""


def load_average() -> list[float] | None:
    """The 1-, 5- and 15-minute load averages (None where the OS has none)."""
    return [round(x, 2) for x in os.getloadavg()] if hasattr(os, "getloadavg") else None


def machine() -> dict:
    """The devices of this process, JAX, Python and the CPU (model, AVX-512 or not)."""
    device = jax.devices()[0]
    model, flags = fj.cpu_info()
    return {
        "devices": [str(d) for d in jax.devices()],
        "platform": device.platform,
        "device_kind": getattr(device, "device_kind", ""),
        "jax": jax.__version__,
        "python": platform.python_version(),
        "cpu": platform.processor() or platform.machine(),
        "cpu_model": model,
        "avx512": "avx512f" in flags,
        "cpu_count": os.cpu_count(),
    }


def maxrss_mib() -> float:
    """This process's peak resident set size (``ru_maxrss``) in MiB."""
    kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux
    return kib / 1024.0 if sys.platform != "darwin" else kib / 2**20


def device_peak_mib() -> float | None:
    """The first device's ``peak_bytes_in_use`` in MiB, None where it reports none."""
    try:
        stats = jax.devices()[0].memory_stats()
    except Exception:  # pragma: no cover - backends without stats
        return None
    if not stats or "peak_bytes_in_use" not in stats:
        return None
    return stats["peak_bytes_in_use"] / 2**20


def host_devices_env(devices: int) -> dict:
    """The environment of a child process with ``devices`` XLA host devices."""
    flags = [
        f for f in os.environ.get("XLA_FLAGS", "").split()
        if not f.startswith("--xla_force_host_platform_device_count")
    ]  # fmt: skip
    if devices > 1:
        flags.append(f"--xla_force_host_platform_device_count={devices}")
    return {**os.environ, "XLA_FLAGS": " ".join(flags), "XLA_PYTHON_CLIENT_PREALLOCATE": "false"}


def run_child(args: Sequence[str], devices: int, what: str) -> dict:
    """``python -m experiments.bench ARGS`` in a fresh process (a clean peak RSS) with
    ``devices`` XLA host devices: the JSON of its last output line."""
    cmd = [sys.executable, "-m", "experiments.bench", *args]
    proc = subprocess.run(
        cmd, capture_output=True, text=True, cwd=ROOT, env=host_devices_env(devices)
    )
    if proc.returncode != 0:
        raise RuntimeError(f"{what} failed (rc {proc.returncode}):\n{proc.stderr[-2000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def compile_ahead(fn: Callable, *args) -> tuple[object, float, float]:
    """(compiled executable, trace s, compile s) of ``jax.jit`` function ``fn`` on ``args``:
    ``fn.lower(*args)`` and ``.compile()`` timed apart, ahead of any run."""
    start = time.perf_counter()
    lowered = fn.lower(*args)
    traced = time.perf_counter()
    compiled = lowered.compile()
    return compiled, traced - start, time.perf_counter() - traced


def best_of(
    call: Callable[[], object], repeats: int, max_s: float = math.inf
) -> tuple[float, int, object]:
    """(best time, runs, last output) of up to ``repeats`` calls, each ended by
    ``block_until_ready``; no further call once the runs have taken ``max_s``."""
    best, runs, spent, out = math.inf, 0, 0.0, None
    while runs < repeats and (runs == 0 or spent < max_s):
        start = time.perf_counter()
        out = jax.block_until_ready(call())
        elapsed = time.perf_counter() - start
        best, runs, spent = min(best, elapsed), runs + 1, spent + elapsed
    return best, runs, out
