"""Measure the cost model of tuning/_cost.py: ``python -m experiments.tune.cost``.

For each number of tunables d (the scheduled PD^mu problem, K = d / 6 knots) and scenarios
n, times (best of ``--repeats``, compile excluded, ``block_until_ready``) through the calls
the tuners make: a batched population of 16 (``Objective.jitted.population``, per
simulation: the unit) and one gradient of J in forward and in reverse mode
(``Objective.jitted.value_and_grad``). Prints the table and the ``MEASURED`` dict to paste
into tuning/_cost.py; ``--json PATH`` writes it.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from ..common import enable_x64


def _best(fn, repeats: int) -> tuple[float, float]:
    import jax

    start = time.perf_counter()
    jax.block_until_ready(fn())
    compile_s = time.perf_counter() - start
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - start)
    return compile_s, min(times)


def measure(dims=(6, 24, 48, 96), batch_dims=(6, 48), repeats: int = 3, popsize: int = 16):
    import flexjax as fj
    import tuning as tu

    base = fj.preset("paper")
    config = fj.Config(fractional="soe")
    table = {"simulation": {}, "gradient": {m: {1: {}, 8: {}} for m in tu.GRADIENT_MODES}}
    rows = []
    for n in (1, 8):
        params = base if n == 1 else tu.training_batch(base, 8, seed=1).params
        for d in dims if n == 1 else batch_dims:
            space = tu.Space.create(knots=d // 6)
            z0 = space.from_params(base)
            objective = tu.Objective(space, config, params)
            Z = z0 + 0.1 * np.random.default_rng(0).standard_normal((popsize, d))
            c, t = _best(lambda o=objective, Z=Z: o.jitted.population(Z)[0], repeats)
            unit = t / (popsize * n)
            if n == 1:
                table["simulation"][d] = round(unit, 5)
            rows.append((n, d, "population (per simulation)", c, unit))
            for mode in tu.GRADIENT_MODES:
                obj = objective.replace(mode=mode)
                c, t = _best(lambda o=obj, z=z0: o.jitted.value_and_grad(z)[1], repeats)
                table["gradient"][mode][n][d] = round(t, 4)
                rows.append((n, d, f"{mode} gradient", c, t))
            print(f"n={n} d={d} done", flush=True)
    return table, rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m experiments.tune.cost", description=__doc__)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--json", default=None, help="write the measured table here")
    args = parser.parse_args(argv)
    enable_x64()
    import jax

    table, rows = measure(repeats=args.repeats)
    print(f"\ndevice {jax.devices()[0]}, {platform.processor() or platform.machine()}, float64")
    print(f"{'n':>2} {'d':>3}  {'what':28s} {'compile s':>9} {'run s':>9}")
    for n, d, what, c, t in rows:
        print(f"{n:>2} {d:>3}  {what:28s} {c:9.2f} {t:9.4f}")
    print("\nMEASURED =", table)
    if args.json:
        import flexjax as fj

        fj.write_json_atomic(args.json, fj.json_ready(table))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
