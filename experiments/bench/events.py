"""The event work of a batch: a population of gain sets around the tuned point against as
many copies of Table II's gains, on ``flexjax tune``'s objective (nominal PD^mu):
``python -m experiments.bench.events [--width 48] [--repeats 5] [--sigma 0.05]``.

The tuned point is the default ``flexjax tune`` winner (S_p 322.6, S_d 0.212, mu 0.998,
k_s 1.969, k_st 0.01661, L 12.79); the population is that point plus ``sigma`` times a
seeded standard normal in the tuner's coordinates z. The population program (the
tuner's, zeros pinned) is compiled first, then each population timed as the minimum of
``--repeats`` calls in turn (``block_until_ready``). Printed: the machine, both times and
their ratio.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from ..common import enable_x64
from ..options import count
from .machine import load_average, machine

TUNED = {"S_p": 322.6, "S_d": 0.212, "mu": 0.998, "k_s": 1.969, "k_st": 0.01661, "L": 12.79}


def populations(width: int, sigma: float, seed: int = 0):
    """(objective, Z around the tuned point, Z of Table II copies)."""
    import flexjax as fj
    import tuning as tu

    from ..tune.setup import configs

    base = fj.preset("paper")
    _, config = configs("pd_mu", None, False)
    space = tu.Space.create(dt=config.dt)
    objective = tu.Objective(space, config, base, gradient_price=21)
    z0 = space.from_params(base)
    tuned = space.from_values(TUNED, base)
    rng = np.random.default_rng(seed)
    around = tuned + sigma * rng.standard_normal((width, len(z0)))
    copies = np.tile(np.asarray(z0, dtype=float), (width, 1))
    return objective, around, copies


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m experiments.bench.events")
    parser.add_argument("--width", type=count(1), default=48, help="gain sets per population")
    parser.add_argument("--repeats", type=count(1), default=5, help="timed calls of each")
    parser.add_argument("--sigma", type=float, default=0.05, help="spread around the point, in z")
    args = parser.parse_args(argv)
    enable_x64()
    objective, around, copies = populations(args.width, args.sigma)
    import jax

    import flexjax as fj

    params = objective.params
    zeros = fj.known_zeros(params)  # pinned as the tuner's programs pin them
    program = jax.jit(lambda Z, p: objective.population(Z, fj.pin_zeros(p, zeros)))
    for Z in (copies, around):  # compiled apart
        jax.block_until_ready(program(Z, params))
    print(machine(), "load average", load_average())
    best = {}
    for _ in range(args.repeats):  # the two populations in turn
        for name, Z in (("copies", copies), ("around", around)):
            start = time.perf_counter()
            jax.block_until_ready(program(Z, params))
            took = time.perf_counter() - start
            best[name] = min(best.get(name, took), took)
    a, b = best["around"], best["copies"]
    print(f"width {args.width}: {args.width} copies of Table II {b * 1e3:.1f} ms, around the "
          f"tuned point {a * 1e3:.1f} ms, ratio {a / b:.2f} (goal <= 1.3)")  # fmt: skip
    print(f"load average after {load_average()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
