"""A wide population on every core: its rows split into equal parts, one thread each.

XLA:CPU runs one call of the batched loop on one core at the widths the searches use (48
members: ~1.3 cores busy over a whole ``flexjax tune``). The rows of a population do not
depend on each other, so parts of it are evaluated in threads (the executable releases the
GIL), each part by the same program at the part's width: measured on 2 cores, 48 members
around the tuned point in one call 110 ms, as two threads of 24 70-90 ms, the same values
bit for bit (``tests/test_tuning.py``).
"""

from __future__ import annotations

import threading

import jax
import numpy as np

import flexjax as fj

MIN_PART = 16  # members per thread at least (narrower parts lose more to the width)


def parts_of(size: int, cores: int | None = None) -> int:
    """Threads for a population of ``size`` members: as many as cores, each part at least
    ``MIN_PART`` members and all parts equal (else one call)."""
    cores = fj.available_cores() if cores is None else cores
    for parts in range(min(cores, size // MIN_PART), 1, -1):
        if size % parts == 0:
            return parts
    return 1


def population(objective, Z, parts: int | None = None):
    """``objective.jitted.population(Z)`` (J (P,), aux), its rows evaluated in ``parts``
    threads (default :func:`parts_of`; they must divide P); NumPy arrays."""
    Z = np.asarray(Z, dtype=np.float64)
    parts = parts_of(len(Z)) if parts is None else parts
    if parts == 1:
        return jax.device_get(objective.jitted.population(Z))
    out: list = [None] * parts
    errors: list = []
    size = len(Z) // parts

    def run(i):
        try:
            out[i] = jax.device_get(objective.jitted.population(Z[i * size : (i + 1) * size]))
        except BaseException as exc:  # noqa: BLE001 - raised in the caller's thread below
            errors.append(exc)

    threads = [threading.Thread(target=run, args=(i,)) for i in range(1, parts)]
    for thread in threads:
        thread.start()
    run(0)
    for thread in threads:
        thread.join()
    if errors:
        raise errors[0]
    return jax.tree.map(lambda *a: np.concatenate(a), *out)
