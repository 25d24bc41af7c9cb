"""Benchmark of the core simulation (``python -m experiments.bench core``).

For each surface, dtype (float64, float32) and Grunwald-Letnikov history (full memory and
1000 samples; PD and PID keep no history), one 10 s simulation at batch size 1:

* trace: wall time of ``jax.jit(f).lower(params)`` (tracing + lowering to StableHLO);
* compile: wall time of ``.compile()`` of that lowering (XLA compilation), measured
  ahead of time, not as first call minus steady state;
* run: best of ``--repeats`` calls of the compiled executable, each ended by
  ``block_until_ready``;

beside the best time of the NumPy reference loop (``experiments/reference/``, float64, same
surface and history) and the difference of RMSE between the two. Run::

    python -m experiments.bench core [--json results/bench_core.json]
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
from pathlib import Path

import jax
import numpy as np

import flexjax as fj

from ..common import enable_x64
from ..options import add_surfaces, count, make_config
from ..reference import metrics_reference, simulate_reference
from .machine import best_of, compile_ahead, load_average, log, machine, quiet
from .settings import FRACTIONAL_SURFACES
from .tables import Table, columns, report

DTYPES = ("float64", "float32")
HISTORIES = (None, 1000)
BATCH = 1
METHOD = (
    "trace = jax.jit(f).lower(params) wall time; compile = .compile() wall time (ahead of "
    "time, XLA only); run = best of N calls of the compiled executable with "
    "block_until_ready; numpy = best of N' runs of experiments/reference/ (float64)"
)


def bench_jax(params: fj.Params, config: fj.Config, repeats: int) -> dict:
    """Trace, compile and best run time of one simulation with ``config``."""
    args = jax.tree.map(lambda x: np.asarray(x, config.dtype), params)
    fn = jax.jit(lambda p: fj.simulate(p, config, series=False))
    compiled, trace_s, compile_s = compile_ahead(fn, args)
    run_s, _, result = best_of(lambda: compiled(args), repeats)
    return {
        "trace_s": trace_s,
        "compile_s": compile_s,
        "run_s": run_s,
        "rmse": float(result.metrics.rmse),
        "status": fj.status_name(result.metrics.status),
    }


def bench_reference(params: fj.Params, surface: str, history, repeats: int) -> dict:
    """Best run time and RMSE of the NumPy reference loop (float64)."""
    pdict = fj.params_to_dict(params)
    run_s, _, series = best_of(
        lambda: simulate_reference(pdict, surface, history_length=history), repeats
    )
    metrics = metrics_reference(series, F_d=pdict["impedance"]["F_d"])
    return {"numpy_s": run_s, "numpy_rmse": float(metrics["rmse"])}


def run_bench(
    *,
    surfaces: Sequence[str] = fj.SURFACES,
    dtypes: Sequence[str] = DTYPES,
    histories: Sequence[int | None] = HISTORIES,
    repeats: int = 3,
    reference_repeats: int = 2,
    log: Callable[[str], None] = quiet,
) -> dict:
    """All rows of the benchmark and the machine they ran on."""
    enable_x64()
    params = fj.preset("paper")
    load = load_average()
    log(TABLE.header())
    reference: dict = {}
    rows = []
    for surface in surfaces:
        for history in histories if surface in FRACTIONAL_SURFACES else histories[:1]:
            if reference_repeats > 0:
                reference[surface, history] = bench_reference(
                    params, surface, history, reference_repeats
                )
            for dtype in dtypes:
                config = make_config(surface, history_length=history, dtype=dtype)
                row = {
                    "surface": surface,
                    "dtype": dtype,
                    "history": "full" if history is None else history,
                    "batch": BATCH,
                    **bench_jax(params, config, repeats),
                }
                ref = reference.get((surface, history))
                if ref is not None:
                    row.update(ref)
                    row["speedup"] = ref["numpy_s"] / row["run_s"]
                    row["rmse_diff"] = abs(row["rmse"] - ref["numpy_rmse"])
                rows.append(row)
                log(TABLE.line(row))
    defaults = fj.Config()
    return {
        **machine(),
        "load_average": load,
        "compilation_cache": jax.config.jax_compilation_cache_dir or "off",
        "batch": BATCH,
        "samples": defaults.n_samples,
        "config_defaults": {
            k: getattr(defaults, k) for k in ("dt", "block_size", "remat") if hasattr(defaults, k)
        },
        "repeats": repeats,
        "reference_repeats": reference_repeats,
        "method": METHOD,
        "rows": rows,
    }


def _view(row: dict) -> dict:
    return {**row, "sims": BATCH / row["run_s"]}


TABLE = Table(
    columns(
        "surface dtype* history batch trace_s* compile_s* run_s* sims numpy_s* speedup* rmse_diff"
    ),
    _view,
)


def format_bench(result: dict) -> str:
    lines = [
        f"devices: {', '.join(result['devices'])} ({result['device_kind']}); "
        f"{result['cpu_count']} CPU cores; jax {result['jax']}; persistent compilation cache "
        f"{result['compilation_cache']}; batch {result['batch']}; {result['samples']} samples "
        f"(10 s at T = 1 ms); Config defaults {result['config_defaults']}; "
        f"load average before the run {result['load_average']}",
        result["method"],
        f"|dRMSE|: |RMSE(jax) - RMSE(NumPy float64 reference)|; run best of "
        f"{result['repeats']}, NumPy best of {result['reference_repeats']}",
        *TABLE.lines(result["rows"]),
    ]
    return "\n".join(lines)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_surfaces(parser)
    parser.add_argument("--dtypes", nargs="+", default=list(DTYPES))
    parser.add_argument("--repeats", type=count(1), default=3, help="JAX runs per row (best)")
    parser.add_argument(
        "--reference-repeats", type=count(0), default=2, help="NumPy runs per row (best; 0: skip)"
    )
    parser.add_argument("--json", type=Path, metavar="PATH", help="also write the rows as JSON")


def run(args: argparse.Namespace) -> int:
    enable_x64()
    log(f"devices: {jax.devices()}")
    options = {k: getattr(args, k) for k in ("surfaces", "dtypes", "repeats", "reference_repeats")}
    result = run_bench(**options, log=log)
    report(format_bench(result), result, args.json)
    return 0
