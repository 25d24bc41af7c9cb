"""Compiler options of the loop's executables.

On a CPU with AVX-512, XLA's default vector width is 256 bits; asking for 512 makes every
elementwise kernel of the batched step body handle 8 float64 scenarios per instruction
instead of 4 (same operations, same results: measured 1.3-1.4x on the PD batch). Where the
CPU lacks AVX-512, the backend is not the CPU, or this jaxlib does not know the option, no
option is passed.
"""

from __future__ import annotations

import functools

import jax

_WIDE = {"xla_cpu_prefer_vector_width": 512}


def _cpu_has_avx512() -> bool:
    try:
        with open("/proc/cpuinfo") as f:
            return any(line.startswith("flags") and " avx512f" in line for line in f)
    except OSError:
        return False


@functools.cache
def compiler_options() -> dict:
    """The options to compile the loop with (decided once, at the first compile: the
    backend is then fixed)."""
    if jax.default_backend() != "cpu" or not _cpu_has_avx512():
        return {}
    try:  # an older jaxlib refuses options it does not know
        jax.jit(lambda x: x + 1.0, compiler_options=_WIDE).lower(1.0).compile()
    except Exception:  # noqa: BLE001 - any refusal means: compile without it
        return {}
    return dict(_WIDE)
