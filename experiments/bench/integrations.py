"""The converged plant against the paper integration, interleaved in one process:
``python -m experiments.bench.integrations``.

The suite's rows run one after the other in fresh processes, minutes apart, so on a shared
machine a ratio of two rows carries the load's drift. Here both executables of a pair are
compiled first (``flexjax.compile_batch``, the same robustness scenarios) and then timed
alternately, ``--repeats`` rounds, best of each (``block_until_ready``): the drift falls on
both. Prints the table (run time, ratio, kernels per sample) and ``--json`` writes it.
"""

from __future__ import annotations

import argparse
import time

import jax

from ..common import enable_x64
from ..options import count
from ..robustness import default_ranges
from .hlo import step_body_stats
from .machine import load_average, machine

PAIRS = (("pd", 16, "gl"), ("pd", 256, "gl"), ("pd", 1024, "gl"), ("pd_mu", 16, "soe"),
         ("pd_mu", 256, "soe"), ("pd_mu", 1024, "soe"))  # fmt: skip


def measure(surface: str, size: int, fractional: str, repeats: int) -> dict:
    import flexjax as fj

    params = fj.preset("paper")
    batch = fj.sample(params, default_ranges(params), size, seed=0).params
    programs, args = {}, {}
    for integration in ("paper", "hybrid"):
        config = fj.Config(surface=surface, fractional=fractional, integration=integration)
        programs[integration] = fj.compile_batch(batch, config, chunk_size=size)
        args[integration] = programs[integration].place(batch)
        jax.block_until_ready(programs[integration](args[integration]))
    best = {k: float("inf") for k in programs}
    for _ in range(repeats):
        for name, program in programs.items():
            start = time.perf_counter()
            jax.block_until_ready(program(args[name]))
            best[name] = min(best[name], time.perf_counter() - start)
    kernels = {k: step_body_stats(p.compiled.as_text()).get("kernels") for k, p in programs.items()}
    return {
        "surface": surface,
        "batch": size,
        "fractional": fractional,
        "paper_s": best["paper"],
        "hybrid_s": best["hybrid"],
        "ratio": best["hybrid"] / best["paper"],
        "kernels": kernels,
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m experiments.bench.integrations")
    parser.add_argument("--repeats", type=count(1), default=5, help="alternating rounds")
    parser.add_argument("--json", metavar="PATH", help="also write the rows as JSON")
    args = parser.parse_args(argv)
    enable_x64()
    import flexjax as fj

    load = load_average()
    rows = []
    print("surface  batch  paper[s]  converged[s]  converged/paper  kernels paper/converged")
    for surface, size, fractional in PAIRS:
        row = measure(surface, size, fractional, args.repeats)
        rows.append(row)
        print(
            f"{surface:7} {size:6} {row['paper_s']:9.3f} {row['hybrid_s']:13.3f} "
            f"{row['ratio']:16.2f}  {row['kernels']['paper']}/{row['kernels']['hybrid']}",
            flush=True,
        )
    record = {**machine(), "load_average_before": load, "load_average_after": load_average()}
    record.update(repeats=args.repeats, dtype="float64", rows=rows)
    print(
        f"load average before {record['load_average_before']}, after {record['load_average_after']}"
    )
    if args.json:
        fj.write_json_atomic(args.json, record)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
