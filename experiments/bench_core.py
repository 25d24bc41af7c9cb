"""Benchmark of the core simulation (a script, not a test).

For each surface, dtype (float64, float32) and Grunwald-Letnikov history (full memory and
1000 samples; PD and PID keep no history), one 10 s simulation at batch size 1:

* trace: wall time of ``jax.jit(f).lower(params)`` (tracing + lowering to StableHLO);
* compile: wall time of ``.compile()`` of that lowering (XLA compilation), measured
  ahead of time, not as first call minus steady state;
* run: best of ``--repeats`` calls of the compiled executable, each ended by
  ``block_until_ready``;

beside the best time of the NumPy reference loop (``experiments/reference.py``, float64, same
surface and history) and the difference of RMSE between the two. Run::

    python -m experiments.bench_core [--json results/bench_core.json]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import jax
import numpy as np

import flexjax as fj

from .common import SURFACES, enable_x64, write_json

HISTORY_SURFACES = ("pd_mu", "pi_lambda_d_mu")  # surfaces with a GL history (D^mu, D^-lambda)
DTYPES = ("float64", "float32")
HISTORIES = (None, 1000)
BATCH = 1
METHOD = (
    "trace = jax.jit(f).lower(params) wall time; compile = .compile() wall time (ahead of "
    "time, XLA only); run = best of N calls of the compiled executable with "
    "block_until_ready; numpy = best of N' runs of experiments/reference.py (float64)"
)


def _best(fn: Callable[[], object], repeats: int) -> tuple[float, object]:
    best, out = float("inf"), None
    for _ in range(repeats):
        start = time.perf_counter()
        out = jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - start)
    return best, out


def _reference():
    """(simulate_reference, metrics_reference, params_to_dict) of the NumPy reference loop."""
    from .reference import metrics_reference, simulate_reference

    return simulate_reference, metrics_reference, fj.params_to_dict


def bench_jax(params: fj.Params, config: fj.Config, repeats: int) -> dict:
    """Trace, compile and best run time of one simulation with ``config``."""
    args = jax.tree.map(lambda x: np.asarray(x, config.dtype), params)
    fn = jax.jit(lambda p: fj.simulate(p, config, series=False))
    start = time.perf_counter()
    lowered = fn.lower(args)
    traced = time.perf_counter()
    compiled = lowered.compile()
    done = time.perf_counter()
    run_s, result = _best(lambda: compiled(args), repeats)
    return {
        "trace_s": traced - start,
        "compile_s": done - traced,
        "run_s": run_s,
        "rmse": float(result.metrics.rmse),
        "status": fj.status_name(result.metrics.status),
    }


def bench_reference(params: fj.Params, surface: str, history, repeats: int) -> dict | None:
    ref = _reference()
    if ref is None:
        return None
    simulate_reference, metrics_reference, params_to_dict = ref
    pdict = params_to_dict(params)
    run_s, series = _best(
        lambda: simulate_reference(pdict, surface, history_length=history), repeats
    )
    metrics = metrics_reference(series, F_d=pdict["impedance"]["F_d"])
    return {"numpy_s": run_s, "numpy_rmse": float(metrics["rmse"])}


def run_bench(
    *,
    surfaces: Sequence[str] = SURFACES,
    dtypes: Sequence[str] = DTYPES,
    histories: Sequence[int | None] = HISTORIES,
    repeats: int = 3,
    reference_repeats: int = 2,
    log: Callable[[str], None] | None = None,
) -> dict:
    """All rows of the benchmark and the machine they ran on."""
    enable_x64()
    load = [round(x, 2) for x in os.getloadavg()] if hasattr(os, "getloadavg") else None
    params = fj.preset("paper")
    reference: dict = {}
    rows = []
    for surface in surfaces:
        for history in histories if surface in HISTORY_SURFACES else histories[:1]:
            if reference_repeats > 0:
                reference[surface, history] = bench_reference(
                    params, surface, history, reference_repeats
                )
            for dtype in dtypes:
                config = fj.Config(surface=surface, history_length=history, dtype=dtype)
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
                if log is not None:
                    log(format_row(row))
    device = jax.devices()[0]
    return {
        "devices": [str(d) for d in jax.devices()],
        "platform": device.platform,
        "device_kind": getattr(device, "device_kind", ""),
        "jax": jax.__version__,
        "python": platform.python_version(),
        "cpu": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "load_average": load,
        "compilation_cache": jax.config.jax_compilation_cache_dir or "off",
        "batch": BATCH,
        "samples": fj.Config().n_samples,
        "config_defaults": {
            k: getattr(fj.Config(), k)
            for k in ("dt", "block_size", "remat")
            if hasattr(fj.Config(), k)
        },
        "repeats": repeats,
        "reference_repeats": reference_repeats,
        "method": METHOD,
        "rows": rows,
    }


COLUMNS = (
    ("surface", "surface", "<15", "{}"),
    ("dtype", "dtype", "<8", "{}"),
    ("history", "history", ">7", "{}"),
    ("batch", "batch", ">5", "{}"),
    ("trace_s", "trace [s]", ">9", "{:.2f}"),
    ("compile_s", "compile [s]", ">11", "{:.2f}"),
    ("run_s", "run [s]", ">8", "{:.3f}"),
    ("sims", "sims/s", ">7", "{:.1f}"),
    ("numpy_s", "NumPy [s]", ">9", "{:.3f}"),
    ("speedup", "x NumPy", ">7", "{:.1f}"),
    ("rmse_diff", "|dRMSE|", ">8", "{:.1e}"),
)


def format_row(row: dict) -> str:
    row = {**row, "sims": BATCH / row["run_s"]}
    cells = []
    for key, _, spec, fmt in COLUMNS:
        value = row.get(key)
        cells.append(format("-" if value is None else fmt.format(value), spec))
    return "  ".join(cells)


def format_header() -> str:
    head = "  ".join(format(label, spec) for _, label, spec, _ in COLUMNS)
    return head + "\n" + "-" * len(head)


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
        format_header(),
        *(format_row(r) for r in result["rows"]),
    ]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m experiments.bench_core", description=__doc__)
    parser.add_argument("--surfaces", nargs="+", default=list(SURFACES))
    parser.add_argument("--dtypes", nargs="+", default=list(DTYPES))
    parser.add_argument("--repeats", type=int, default=3, help="JAX runs per row (best)")
    parser.add_argument(
        "--reference-repeats", type=int, default=2, help="NumPy runs per row (best; 0: skip)"
    )
    parser.add_argument("--json", type=Path, metavar="PATH", help="also write the rows as JSON")
    args = parser.parse_args(argv)
    enable_x64()
    print(f"devices: {jax.devices()}", file=sys.stderr, flush=True)
    print(format_header(), file=sys.stderr, flush=True)
    try:
        result = run_bench(
            surfaces=args.surfaces,
            dtypes=args.dtypes,
            repeats=args.repeats,
            reference_repeats=args.reference_repeats,
            log=lambda line: print(line, file=sys.stderr, flush=True),
        )
    except ValueError as exc:
        print(f"bench_core: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    print(format_bench(result))
    if args.json is not None:
        write_json(args.json, result)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
