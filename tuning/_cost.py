"""The cost model: budgets are counted in simulations, with fixed, measured constants.

One simulation = one closed-loop run of one scenario (the unit CMA-ES and random search pay).
A gradient evaluation of J over n scenarios is charged ``GRADIENT_COST[mode][kind] * n``
simulations, where ``kind`` is "single" (n = 1) or "batch" (n > 1): the ratio
grad-time / primal-time measured once (with :func:`measure_cost`) on the development machine
(2 shared CPU cores, float64, PD^mu, 10 s, the six default tunables) and rounded up:

================  ==========================  ==========================
gradient mode     one scenario                batch of 16 scenarios
================  ==========================  ==========================
forward (jacfwd)  2.1x (N_h = 1000), 2.8x     8.8x (N_h = 1000), 9.1x
                  (full memory)  -> **3**     (full memory)     -> **9**
reverse (grad,    11.5x (N_h = 1000), 6.0x    58x (N_h = 1000)  -> **60**
remat per block)  (full memory)   -> **12**
================  ==========================  ==========================

(primal: 0.18 s per run at N_h = 1000, 0.35 s at full memory, one scenario; 0.023 s and 0.092 s
per scenario in a batch of 16 with shared gains.) On one scenario the primal is bound by the
per-step overhead of the scan, so the 6 tangents of forward mode ride almost free; in a batch the
arithmetic dominates and forward mode costs about 1 + 6 x 1.3 primals. Reverse mode pays for the
recomputation of every checkpointed block and for the transposed GL products.

Timings depend on the load of the shared machine: ``measure_cost`` at load average ~6 gave forward
3.9x / 6.3x and reverse 10.3x / 6.5x (one scenario, N_h = 1000 / full memory) and forward 5.5x
(8 scenarios); XLA's temporary memory is load-independent (forward 14 MB / 117 MB, reverse 23 MB /
72 MB, primal 2.4 MB / 17 MB). Forward mode was never slower than reverse mode.

The constants are fixed (not re-measured per run) so that budgets, and therefore the baselines'
results, are deterministic. A value of J (primal) costs n simulations; an L-BFGS line-search
step costs one gradient.
"""

from __future__ import annotations

import time

import jax
import numpy as np

GRADIENT_COST = {
    "forward": {"single": 3, "batch": 9},
    "reverse": {"single": 12, "batch": 60},
}


def gradient_sims(mode: str, n_scenarios: int) -> int:
    """Simulations charged for one gradient of J over ``n_scenarios`` scenarios."""
    if mode not in GRADIENT_COST:
        raise ValueError(f"gradient mode {mode!r}; allowed: {list(GRADIENT_COST)}")
    kind = "single" if n_scenarios == 1 else "batch"
    return GRADIENT_COST[mode][kind] * int(n_scenarios)


def value_sims(n_scenarios: int) -> int:
    """Simulations charged for one value of J over ``n_scenarios`` scenarios."""
    return int(n_scenarios)


def _time(fn, z, repeats):
    compiled = jax.jit(fn).lower(z).compile()
    memory = compiled.memory_analysis()
    jax.block_until_ready(compiled(z))  # warm
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(compiled(z))
        times.append(time.perf_counter() - start)
    temp = getattr(memory, "temp_size_in_bytes", None) if memory is not None else None
    return min(times), temp


def measure_cost(objective, z, modes=("forward", "reverse"), repeats: int = 3) -> list[dict]:
    """Time (best of ``repeats``) and XLA temporary memory of the primal J and of its gradient
    in each mode, at ``z``. Returns rows ``{mode, seconds, x_primal, temp_MB}``."""
    z = np.asarray(z, dtype=np.float64)
    t0, m0 = _time(lambda z: objective.value(z)[0], z, repeats)
    rows = [dict(mode="primal", seconds=t0, x_primal=1.0, temp_MB=(m0 or 0) / 1e6)]
    for mode in modes:
        obj = objective.replace(mode=mode)
        t, m = _time(lambda z, obj=obj: obj.value_and_grad(z)[1], z, repeats)
        rows.append(dict(mode=mode, seconds=t, x_primal=t / t0, temp_MB=(m or 0) / 1e6))
    return rows
