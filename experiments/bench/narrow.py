"""What one simulation costs at width 1, and what limits it:
``python -m experiments.bench.narrow [--repeats 9]``.

Each row is one 10 s run of the paper preset (float64, no series) as ``fj.simulate`` runs a
concrete call: the configuration without checkpoints (``Config.primal()``), the known zeros
pinned. Its program is lowered and compiled apart (the persistent cache off), then
timed as the best and median of ``--repeats`` calls (``block_until_ready``); its
kernels per sample are those of the innermost ``while`` body (``hlo.step_body_stats``). The rows
vary one thing each: the surface, the event ``lax.cond`` (the smoothed plant has none), the
paper integration, the block size. Last, ``simulate_vmap`` at widths 1 and 16.

``--compiles``: what a reverse-mode gradient program (d rmse / d S_p of one PD^mu SOE run)
costs to trace and lower, and to compile, by plant and checkpoint layout, beside the
primal's.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from ..common import enable_x64
from ..options import count
from .hlo import step_body_stats
from .machine import compile_ahead, load_average, machine

SMOOTH = {"friction_width": 0.5, "contact_width": 0.01}
ROWS = (
    ("PD, hybrid plant (default)", {"surface": "pd"}),
    ("PD, friction and wall smoothed (no event lax.cond)", {"surface": "pd", **SMOOTH}),
    ("PD, paper integration", {"surface": "pd", "integration": "paper"}),
    ("PD, hybrid, block_size 1000", {"surface": "pd", "block_size": 1000}),
    ("PD^mu SOE, hybrid plant", {"surface": "pd_mu", "fractional": "soe"}),
    ("PD^mu SOE, smoothed", {"surface": "pd_mu", "fractional": "soe", **SMOOTH}),
)


def timed(call, repeats: int) -> tuple[float, float]:
    """Best and median seconds of ``repeats`` calls after one."""
    import jax

    jax.block_until_ready(call())
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(call())
        times.append(time.perf_counter() - start)
    return min(times), float(np.median(times))


COMPILES = (
    ("hybrid plant (checkpoints in groups, the default)", {}),
    ("hybrid, checkpoints per block only", {"remat_groups": False}),
    ("hybrid, no checkpoints", {"remat": False}),
    ("paper integration", {"integration": "paper"}),
    ("smoothed (no event branch)", SMOOTH),
)


def compiles(params, zeros) -> None:
    """Trace + lower and compile seconds of the primal and the reverse-mode gradient."""
    import jax

    import flexjax as fj

    print("| program | trace + lower [s] | compile [s] |\n|---|---|---|")
    for name, fields in COMPILES:
        config = fj.Config(surface="pd_mu", fractional="soe", **fields)

        def rmse(S_p, c=config):
            p = params.replace(gains=params.gains.replace(S_p=S_p))
            return fj.simulate(fj.pin_zeros(p, zeros), c, series=False).metrics.rmse

        for kind, program in (("primal", rmse), ("reverse mode", jax.grad(rmse))):
            if kind == "primal" and {"remat", "remat_groups"} & set(fields):
                continue  # the primal has no checkpoints either way
            c = config.primal() if kind == "primal" else config
            _, traced, took = compile_ahead(jax.jit(program, static_argnums=1),
                                            params.gains.S_p, c)  # fmt: skip
            print(f"| {kind}, {name} | {traced:.2f} | {took:.2f} |", flush=True)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m experiments.bench.narrow")
    parser.add_argument("--repeats", type=count(1), default=9, help="timed calls of each")
    parser.add_argument("--compiles", action="store_true", help="the gradient programs' compile")
    args = parser.parse_args(argv)
    enable_x64()
    import jax

    import flexjax as fj

    jax.config.update("jax_enable_compilation_cache", False)  # compile is XLA's
    params = fj.preset("paper")
    zeros = fj.known_zeros(params)
    print(machine(), "load average", load_average())
    print("| configuration | compile [s] | kernels per sample | run best [ms] | run median [ms] |\n"
          "|---|---|---|---|---|")  # fmt: skip
    for name, fields in ROWS:
        config = fj.Config(**fields).primal()
        program = jax.jit(
            lambda p, c=config: fj.simulate(fj.pin_zeros(p, zeros), c, series=False).metrics
        )
        compiled, _, took = compile_ahead(program, params)
        kernels = step_body_stats(compiled.as_text()).get("kernels")
        best, median = timed(lambda c=compiled: c(params), args.repeats)
        print(f"| {name} | {took:.2f} | {kernels} | {best * 1e3:.2f} | {median * 1e3:.2f} |",
              flush=True)  # fmt: skip
    config = fj.Config(surface="pd_mu", fractional="soe")
    for width in (1, 16):
        batch = jax.tree.map(lambda x, n=width: np.repeat(np.asarray(x)[None], n, 0), params)
        best, median = timed(
            lambda b=batch: fj.simulate_vmap(b, config, series=False).metrics, args.repeats
        )
        print(f"| simulate_vmap PD^mu SOE, width {width} | | | {best * 1e3:.2f} | "
              f"{median * 1e3:.2f} |")  # fmt: skip
    if args.compiles:
        compiles(params, zeros)
    print(f"load average after {load_average()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
