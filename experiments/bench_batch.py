"""Benchmark of batch throughput (a script, not a test).

For each surface (PD^mu, PI^lambda D^mu by default) and batch size (1, 16, 64, 256, 1024),
one ``flexjax.simulate_vmap`` of that many 10 s scenarios (float64, full Grunwald-Letnikov
memory, metrics only: the history is the GL history, not a stored series), the scenarios
drawn as in ``flexjax robustness`` (k_e, v_e, m, v, Gamma_c):

* trace: wall time of ``jax.jit(f).lower(params)``; compile: wall time of ``.compile()``
  (ahead of time, as ``experiments/bench_core.py``), so neither is in the run time;
* run: best of up to ``--repeats`` calls of the compiled executable, each ended by
  ``block_until_ready`` (fewer repeats once a row has spent ``--max-repeat-s``);
* sims/s = batch / run, steps/s = batch x 10,000 / run;
* memory: each row runs in a fresh process; peak RSS is that process's ``ru_maxrss``
  (JAX import, compile and run), RSS delta is the peak minus the high-water mark just
  before lowering; on an accelerator also the device's ``peak_bytes_in_use``;
* NumPy: ONE run of the float64 reference loop (``tests/reference.py``, same surface)
  timed once and multiplied by the batch size (the reference has no batch axis).

Run::

    python -m experiments.bench_batch [--sizes 1 16 64] [--json results/bench_batch.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import jax
import numpy as np

import flexjax as fj

from .bench_core import _reference
from .common import SURFACE_TEXT, enable_x64, write_json

SIZES = (1, 16, 64, 256, 1024)
SURFACES = ("pd_mu", "pi_lambda_d_mu")
DTYPE = "float64"
METHOD = (
    "trace = jax.jit(simulate_vmap).lower(batch) wall time; compile = .compile() wall time "
    "(ahead of time); run = best of up to N calls of the compiled executable with "
    "block_until_ready; memory: peak RSS (ru_maxrss) of a fresh process per row and its "
    "growth from just before lowering; device peak_bytes_in_use where the device reports "
    "it; NumPy = one run of tests/reference.py (float64) x batch size"
)


def _maxrss_mib() -> float:
    kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux
    return kib / 1024.0 if sys.platform != "darwin" else kib / 2**20


def _device_peak_mib() -> float | None:
    try:
        stats = jax.devices()[0].memory_stats()
    except Exception:  # pragma: no cover - backends without stats
        return None
    if not stats or "peak_bytes_in_use" not in stats:
        return None
    return stats["peak_bytes_in_use"] / 2**20


def bench_row(surface: str, size: int, repeats: int, max_repeat_s: float) -> dict:
    """Trace, compile and run one batch of ``size`` scenarios (in this process)."""
    from .robustness import default_ranges

    enable_x64()
    params = fj.preset("paper")
    batch = fj.sample(params, default_ranges(params), size, seed=0)
    args = jax.device_put(jax.tree.map(lambda x: np.asarray(x, DTYPE), batch.params))
    config = fj.Config(surface=surface, dtype=DTYPE, history_length=None)
    fn = jax.jit(lambda p: fj.simulate_vmap(p, config))
    rss_before = _maxrss_mib()
    start = time.perf_counter()
    lowered = fn.lower(args)
    traced = time.perf_counter()
    compiled = lowered.compile()
    done = time.perf_counter()
    best, runs, spent, out = float("inf"), 0, 0.0, None
    while runs < repeats and (runs == 0 or spent < max_repeat_s):
        t0 = time.perf_counter()
        out = jax.block_until_ready(compiled(args))
        elapsed = time.perf_counter() - t0
        best, runs, spent = min(best, elapsed), runs + 1, spent + elapsed
    status = np.asarray(out.metrics.status)
    peak = _maxrss_mib()
    return {
        "surface": surface,
        "batch": size,
        "dtype": DTYPE,
        "history": "full",
        "trace_s": traced - start,
        "compile_s": done - traced,
        "run_s": best,
        "runs": runs,
        "sims_per_s": size / best,
        "steps_per_s": size * config.n_steps / best,
        "peak_rss_MiB": peak,
        "rss_delta_MiB": peak - rss_before,
        "device_peak_MiB": _device_peak_mib(),
        "n_diverged": int(np.sum(status == fj.DIVERGED)),
    }


def _child(surface: str, size: int, repeats: int, max_repeat_s: float) -> dict:
    """``bench_row`` in a fresh Python process (a clean peak RSS)."""
    cmd = [
        sys.executable, "-m", "experiments.bench_batch", "--child", surface, str(size),
        "--repeats", str(repeats), "--max-repeat-s", str(max_repeat_s),
    ]  # fmt: skip
    root = Path(__file__).resolve().parents[1]
    env = {**os.environ, "XLA_PYTHON_CLIENT_PREALLOCATE": "false"}
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=root, env=env)
    if proc.returncode != 0:
        raise RuntimeError(f"bench row {surface} x {size} failed:\n{proc.stderr[-2000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def reference_time(surface: str) -> float | None:
    """Wall time of one run of the NumPy reference (float64, full memory), or None."""
    ref = _reference()
    if ref is None:
        return None
    simulate_reference, _, params_to_dict = ref
    pdict = params_to_dict(fj.preset("paper"))
    start = time.perf_counter()
    simulate_reference(pdict, surface)
    return time.perf_counter() - start


def run_bench(
    *,
    sizes: Sequence[int] = SIZES,
    surfaces: Sequence[str] = SURFACES,
    repeats: int = 3,
    max_repeat_s: float = 30.0,
    isolate: bool = True,
    reference: bool = True,
    log: Callable[[str], None] | None = None,
) -> dict:
    """All rows and the machine they ran on."""
    enable_x64()
    load = [round(x, 2) for x in os.getloadavg()] if hasattr(os, "getloadavg") else None
    rows = []
    for surface in surfaces:
        numpy_s = reference_time(surface) if reference else None
        for size in sizes:
            if isolate:
                row = _child(surface, size, repeats, max_repeat_s)
            else:
                row = bench_row(surface, size, repeats, max_repeat_s)
            if numpy_s is not None:
                row["numpy_one_s"] = numpy_s
                row["numpy_batch_s"] = numpy_s * size
                row["speedup"] = numpy_s * size / row["run_s"]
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
        "dtype": DTYPE,
        "samples": fj.Config().n_samples,
        "isolated_processes": isolate,
        "repeats": repeats,
        "max_repeat_s": max_repeat_s,
        "method": METHOD,
        "rows": rows,
    }


COLUMNS = (
    ("surface", "surface", "<15", "{}"),
    ("batch", "batch", ">5", "{}"),
    ("trace_s", "trace [s]", ">9", "{:.2f}"),
    ("compile_s", "compile [s]", ">11", "{:.2f}"),
    ("run_s", "run [s]", ">8", "{:.3f}"),
    ("runs", "runs", ">4", "{}"),
    ("sims_per_s", "sims/s", ">8", "{:.1f}"),
    ("steps_per_s", "steps/s", ">9", "{:.3g}"),
    ("peak_rss_MiB", "peak RSS", ">9", "{:.0f}"),
    ("rss_delta_MiB", "RSS +", ">6", "{:.0f}"),
    ("device_peak_MiB", "dev peak", ">8", "{:.0f}"),
    ("numpy_batch_s", "NumPy [s]", ">9", "{:.1f}"),
    ("speedup", "x NumPy", ">7", "{:.1f}"),
)


def format_row(row: dict) -> str:
    cells = []
    for key, _, spec, fmt in COLUMNS:
        value = row.get(key)
        value = SURFACE_TEXT.get(value, value) if key == "surface" else value
        cells.append(format("-" if value is None else fmt.format(value), spec))
    return "  ".join(cells)


def format_header() -> str:
    head = "  ".join(format(label, spec) for _, label, spec, _ in COLUMNS)
    return head + "\n" + "-" * len(head)


def format_bench(result: dict) -> str:
    return "\n".join(
        [
            f"device: {', '.join(result['devices'])} ({result['device_kind']}); "
            f"{result['cpu_count']} CPU cores; jax {result['jax']}; dtype {result['dtype']}; "
            f"full GL history; {result['samples']} samples (10 s at T = 1 ms); load average "
            f"before the run {result['load_average']}",
            result["method"],
            "peak RSS / RSS + in MiB (fresh process per row: "
            f"{result['isolated_processes']}); dev peak: device peak_bytes_in_use in MiB "
            "('-': the device does not report it); NumPy [s]: one reference run x batch",
            format_header(),
            *(format_row(r) for r in result["rows"]),
        ]
    )


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m experiments.bench_batch", description=__doc__)
    parser.add_argument("--sizes", type=int, nargs="+", default=list(SIZES))
    parser.add_argument("--surfaces", nargs="+", default=list(SURFACES))
    parser.add_argument("--repeats", type=int, default=3, help="runs per row (best)")
    parser.add_argument(
        "--max-repeat-s", type=float, default=30.0,
        help="stop repeating a row once its runs have taken this long (default: 30 s)",
    )  # fmt: skip
    parser.add_argument(
        "--no-isolate", action="store_true", help="run the rows in this process (no clean RSS)"
    )
    parser.add_argument("--no-reference", action="store_true", help="skip the NumPy reference")
    parser.add_argument("--json", type=Path, metavar="PATH", help="also write the rows as JSON")
    parser.add_argument("--child", nargs=2, metavar=("SURFACE", "SIZE"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        row = bench_row(args.child[0], int(args.child[1]), args.repeats, args.max_repeat_s)
        print(json.dumps(row))
        return 0
    for surface in args.surfaces:
        if surface not in fj.SURFACES:
            print(f"bench_batch: error: surface {surface!r}; allowed: {fj.SURFACES}")
            return 2
    enable_x64()
    print(f"devices: {jax.devices()}", file=sys.stderr, flush=True)
    print(format_header(), file=sys.stderr, flush=True)
    result = run_bench(
        sizes=args.sizes,
        surfaces=args.surfaces,
        repeats=args.repeats,
        max_repeat_s=args.max_repeat_s,
        isolate=not args.no_isolate,
        reference=not args.no_reference,
        log=lambda line: print(line, file=sys.stderr, flush=True),
    )
    print(format_bench(result))
    if args.json is not None:
        write_json(args.json, result)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
