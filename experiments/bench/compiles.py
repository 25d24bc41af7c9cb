"""How many compiles batches of several sizes cost through ``flexjax.simulate_batch``.

Every batch runs in chunks of one padded shape, so after the first batch of a configuration
no further batch size should compile the loop again. Counted with JAX's own compile events
(``/jax/core/compile/backend_compile_duration``), on a short horizon: the count does not
depend on the run's length.
"""

from __future__ import annotations

import time

import jax
import jax.monitoring

import flexjax as fj

from ..robustness import default_ranges
from .settings import bench_config

COMPILE_EVENT = "/jax/core/compile/backend_compile_duration"
SIZES = (100, 256, 1000)

_events: list[float] = []
_listening = False


def _listen() -> None:
    global _listening
    if not _listening:

        def record(event: str, duration: float, **_) -> None:
            if event == COMPILE_EVENT:
                _events.append(duration)

        jax.monitoring.register_event_duration_secs_listener(record)
        _listening = True


def compile_counts(surface: str, sizes=SIZES, horizon: float = 0.1) -> dict:
    """For each size in order: the backend compiles and the seconds of one
    ``simulate_batch`` call (the first batch compiles the loop; the others should not)."""
    _listen()
    params = fj.preset("paper")
    config = bench_config(surface, horizon=horizon, fractional="soe" if surface != "pd" else "gl")
    rows = []
    for size in sizes:
        batch = fj.sample(params, default_ranges(params), size, seed=size)
        before = len(_events)
        start = time.perf_counter()
        fj.simulate_batch(batch, config)
        wall = time.perf_counter() - start
        compiles = _events[before:]
        rows.append(
            {"size": size, "compiles": len(compiles), "compile_s": sum(compiles), "wall_s": wall}
        )
    return {"surface": surface, "horizon": horizon, "chunk": fj.DEFAULT_CHUNK, "rows": rows}
