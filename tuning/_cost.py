"""The cost model: what a gradient costs, measured, and which mode is cheapest.

The unit is one **simulation**: one scenario of a batched population (what CMA-ES and random
search pay: ``Objective.population`` runs P x n scenarios in one call). Every other
evaluation is charged its measured wall clock in that unit, so an equal simulation budget is
an equal wall-clock budget:

    sims(gradient) = ceil(t_gradient(mode, n, d) / t_simulation(d, n)),

with the times of :data:`MEASURED` (``python -m experiments.tune.cost`` measured them through
the tuners' own compiled calls; :func:`measure_cost` times closures with the scenarios compiled
in, whose populations run ~1.6x faster, so it is for comparisons, not for the model; 2 CPU
cores, float64, PD^mu, 10 s, ``fractional="soe"`` full memory, best of 2 after compile; a
population is 16 members x n scenarios in one call). d is the number of
tunables (the scheduled problem: 6 K), n the scenarios of J:

=====  ======================  ===========  ===========  ==========  ==========
d      simulation, n = 1 / 8   forward n=1  reverse n=1  forward 8   reverse 8
=====  ======================  ===========  ===========  ==========  ==========
6      0.0114 s / 0.0030 s     0.146 s      0.304 s      0.402 s     0.403 s
24     0.0115 s                0.263 s      0.336 s
48     0.0157 s / 0.0090 s     0.420 s      0.341 s      2.034 s     0.608 s
96     0.0159 s                1.906 s      0.352 s
=====  ======================  ===========  ===========  ==========  ==========

(``python -m experiments.tune.cost`` measures and prints this table.)

Forward mode (``jax.jacfwd``) carries d tangents: on one scenario the scan is bound by its
per-step overhead and the tangents ride almost free up to d ~ 24, then the work grows
(faster than linearly at d = 96). Reverse mode (``jax.grad``, one checkpointed block of 100
samples at a time) costs the same for every d. So :func:`choose_mode` picks forward mode
for d <= ~45 and reverse mode above (on 8 scenarios: equal at d = 6, reverse above).
Times between the measured d are interpolated linearly, and linearly in n between 1 and 8
(extrapolated beyond). A primal value of J on n scenarios in one call costs
max(n, 10) simulations (a lone run: ~0.07-0.1 s = 6-10 simulations at d = 6).

The constants are fixed (not re-measured per run) so that budgets, and therefore results,
are deterministic; ``wall_s`` is recorded beside every simulation count.
"""

from __future__ import annotations

import math
import time

import jax
import numpy as np

GRADIENT_MODES = MODES = ("forward", "reverse")

# measured times (s): "simulation": {d: s}; "gradient": {mode: {n: {d: s}}}
MEASURED = {
    "simulation": {
        1: {6: 0.01135, 24: 0.01146, 48: 0.01567, 96: 0.01588},
        8: {6: 0.0030, 48: 0.0090},
    },
    "gradient": {
        "forward": {
            1: {6: 0.1462, 24: 0.2629, 48: 0.4200, 96: 1.9064},
            8: {6: 0.4019, 48: 2.0337},
        },
        "reverse": {
            1: {6: 0.3035, 24: 0.3361, 48: 0.3410, 96: 0.3519},
            8: {6: 0.4034, 48: 0.6082},
        },
    },
}
LONE_RUN_SIMS = 10  # a primal call on fewer scenarios than this still costs this much
GRADIENT_COST = MEASURED  # the name under which tuning exports the model


def _in_n(table: dict, n_scenarios: int, dim: int) -> float:
    """Linear in n between the measurements on 1 and 8 scenarios (beyond 8: extrapolated)."""
    one, eight = _interp(table[1], dim), _interp(table[8], dim)
    return one + (eight - one) * (int(n_scenarios) - 1) / 7.0


def _interp(table: dict, d: int) -> float:
    xs = sorted(table)
    if d >= xs[-1] and len(xs) > 1:  # extrapolate linearly past the last point
        x0, x1 = xs[-2], xs[-1]
        return table[x1] + (table[x1] - table[x0]) * (d - x1) / (x1 - x0)
    return float(np.interp(d, xs, [table[x] for x in xs]))


def gradient_seconds(mode: str, n_scenarios: int, dim: int) -> float:
    """Estimated seconds of one gradient of J over ``n_scenarios`` with ``dim`` tunables."""
    if mode not in MODES:
        raise ValueError(f"gradient mode {mode!r}; allowed: {list(MODES)}")
    return max(_in_n(MEASURED["gradient"][mode], n_scenarios, dim), 0.0)


def simulation_seconds(dim: int, n_scenarios: int = 1) -> float:
    """Seconds of one simulation in a batched population of 16 x ``n_scenarios`` (the unit);
    beyond 8 scenarios, the per-simulation time of 8."""
    table = MEASURED["simulation"]
    return _in_n(table, min(int(n_scenarios), 8), dim)


def gradient_sims(mode: str, n_scenarios: int, dim: int = 6) -> int:
    """Simulations charged for one gradient of J over ``n_scenarios`` (``dim`` tunables)."""
    seconds = gradient_seconds(mode, n_scenarios, dim)
    return math.ceil(seconds / simulation_seconds(dim, n_scenarios))


def value_sims(n_scenarios: int) -> int:
    """Simulations charged for one value of J over ``n_scenarios`` scenarios in one call."""
    return max(int(n_scenarios), LONE_RUN_SIMS)


def choose_mode(n_scenarios: int, dim: int) -> str:
    """The cheaper gradient mode for this problem size (by the measured model)."""
    return min(MODES, key=lambda mode: gradient_seconds(mode, n_scenarios, dim))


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


def measure_cost(objective, z, modes=MODES, repeats: int = 3, popsize: int = 16) -> list[dict]:
    """Time (best of ``repeats``, compile excluded) and XLA temporary memory of a batched
    population of ``popsize`` (per simulation), of the primal J and of its gradient in each
    mode, at ``z``. Rows ``{mode, seconds, x_simulation, temp_MB}``."""
    z = np.asarray(z, dtype=np.float64)
    Z = np.repeat(z[None], popsize, axis=0)
    tp, mp = _time(lambda Z: objective.population(Z)[0], Z, repeats)
    unit = tp / (popsize * objective.n_scenarios)
    rows = [dict(mode="simulation", seconds=unit, x_simulation=1.0, temp_MB=(mp or 0) / 1e6)]
    t0, m0 = _time(lambda z: objective.value(z)[0], z, repeats)
    rows.append(dict(mode="primal", seconds=t0, x_simulation=t0 / unit, temp_MB=(m0 or 0) / 1e6))
    for mode in modes:
        obj = objective.replace(mode=mode)
        t, m = _time(lambda z, obj=obj: obj.value_and_grad(z)[1], z, repeats)
        rows.append(dict(mode=mode, seconds=t, x_simulation=t / unit, temp_MB=(m or 0) / 1e6))
    return rows
