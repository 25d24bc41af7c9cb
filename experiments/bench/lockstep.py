"""``flexjax tune``'s three searches one after the other and side by side, in one process:
``python -m experiments.bench.lockstep [--budget 1024] [--repeats 2]``.

The quasi-Newton search, CMA-ES and random search (popsize 16, seed 0, the nominal PD^mu
objective of ``flexjax tune``, a gradient charged 21 simulations) are first run once at a
small budget (every executable compiled), then ``--repeats`` times each way, alternating:
``tuning.search`` for each in turn, and ``tuning.search_lockstep`` of the three. Prints the
wall clock of both, each run's charged seconds, and whether each run's J is the same.
"""

from __future__ import annotations

import argparse
import time

from ..common import enable_x64
from ..options import count
from .machine import load_average, machine


def _methods():
    import tuning as tu

    return [
        tu.GuidedSearch(popsize=16, n_line=8, seed=0, memory=tu.QUASI_NEWTON_MEMORY),
        tu.CMAES(popsize=16, seed=0),
        tu.RandomSearch(popsize=16, seed=0),
    ]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m experiments.bench.lockstep")
    parser.add_argument("--budget", type=count(16), default=1024, help="simulations per search")
    parser.add_argument("--repeats", type=count(1), default=2, help="alternating rounds")
    args = parser.parse_args(argv)
    enable_x64()
    import flexjax as fj
    import tuning as tu

    from ..tune.setup import configs

    base = fj.preset("paper")
    _, config = configs("pd_mu", None, False)
    space = tu.Space.create(dt=config.dt)
    objective = tu.Objective(space, config, base, gradient_price=21)
    z0 = space.from_params(base)
    print(machine(), "load average", load_average())
    for method in _methods():  # compile every executable first
        tu.search(objective, z0, 64, method, progress=False)
    tu.search_lockstep(objective, z0, 64, _methods(), progress=False)
    for _ in range(args.repeats):
        start = time.perf_counter()
        alone = [tu.search(objective, z0, args.budget, m, progress=False) for m in _methods()]
        apart_s = time.perf_counter() - start
        start = time.perf_counter()
        together = tu.search_lockstep(objective, z0, args.budget, _methods(), progress=False)
        lockstep_s = time.perf_counter() - start
        same = [a.J == b.J for a, b in zip(alone, together)]
        print(
            f"one after the other {apart_s:.1f} s (each {[round(r.wall_s, 1) for r in alone]}), "
            f"side by side {lockstep_s:.1f} s (charged "
            f"{[round(r.wall_s, 1) for r in together]}); the same J: {same}",
            flush=True,
        )
    print("load average after", load_average())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
