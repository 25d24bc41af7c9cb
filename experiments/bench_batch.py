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
* NumPy: ONE run of the float64 reference loop (``experiments/reference.py``, same surface)
  timed once and multiplied by the batch size (the reference has no batch axis).

``--dtype``, ``--history``, ``--fractional``, ``--horizon`` and ``--devices`` change the
configuration of every row; ``--devices N`` (N > 1) runs each row in a process with N XLA
host devices and times the executable ``flexjax.simulate_batch`` calls (the batch sharded
over the devices, padded to a multiple of N as ``simulate_batch`` pads its chunks), plus
one end-to-end ``simulate_batch`` call (``api [s]``). ``experiments/bench.py`` builds on
these rows.

Run::

    python -m experiments.bench_batch [--sizes 1 16 64] [--json results/bench_batch.json]
"""

from __future__ import annotations

import argparse
import collections
import json
import math
import os
import platform
import re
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
from .common import SURFACE_TEXT, enable_x64, make_config, write_json

SIZES = (1, 16, 64, 256, 1024)
SURFACES = ("pd_mu", "pi_lambda_d_mu")
DTYPE = "float64"
METHOD = (
    "trace = jax.jit(simulate_vmap).lower(batch) wall time; compile = .compile() wall time "
    "(ahead of time); run = best of up to N calls of the compiled executable with "
    "block_until_ready; memory: peak RSS (ru_maxrss) of a fresh process per row and its "
    "growth from just before lowering; device peak_bytes_in_use where the device reports "
    "it; NumPy = one run of experiments/reference.py (float64) x batch size"
)


TRANSCENDENTAL = ("cosine", "sine", "exponential", "exponential-minus-one", "log", "tanh")
TRANSCENDENTAL += ("sqrt", "rsqrt", "power", "atan2")
KERNELS = ("fusion", "dot", "copy", "custom-call", "dynamic-update-slice", "dynamic-slice")


# the compiled step body (HLO text of a row's executable)
_HEADER = re.compile(r"^(?:ENTRY )?%?([\w.\-]+) \(.*\) -> .* \{$")
_OPCODE = re.compile(r"\s([a-z][a-z0-9\-]*)\(")
_ARRAY = re.compile(r"^(pred|[suf]\d+|bf16)\[([\d,]*)\]")
_WORD = {"pred": 1, "bf16": 2}


def _computations(text: str) -> dict[str, list[str]]:
    comps: dict[str, list[str]] = {}
    current = None
    for line in text.splitlines():
        header = _HEADER.match(line)
        if header:
            current = header.group(1)
            comps[current] = []
        elif line.startswith("}"):
            current = None
        elif current is not None and " = " in line:
            comps[current].append(line.strip())
    return comps


def _opcode(line: str) -> str:
    match = _OPCODE.search(" " + line.split(" = ", 1)[1])
    return match.group(1) if match else "?"


def _result_bytes(line: str) -> int:
    match = _ARRAY.match(line.split(" = ", 1)[1])
    if match is None:
        return 0
    kind, dims = match.groups()
    word = _WORD.get(kind, int(kind[1:]) // 8 if kind[1:].isdigit() else 8)
    return word * math.prod(int(d) for d in dims.split(",") if d)


def step_body_stats(text: str) -> dict:
    """What XLA runs per sample: the innermost ``while`` body of the executable's HLO.

    kernels: its fusions, dots, copies, dynamic slices and custom calls (each one launched
    per step); transcendentals: cos, sin, exp, log, tanh, sqrt, power, ... ops in it and the
    computations it calls (each on the whole batch); copy_bytes: bytes its copies write.
    """
    comps = _computations(text)
    bodies = {}
    for lines in comps.values():
        for line in lines:
            if _opcode(line) == "while":
                match = re.search(r"body=%?([\w.\-]+)", line)
                if match and match.group(1) in comps:
                    bodies[match.group(1)] = comps[match.group(1)]
    inner = [b for b, lines in bodies.items() if not any(_opcode(x) == "while" for x in lines)]
    if not inner:
        return {}
    body = max(inner, key=lambda b: len(comps[b]))
    counts: collections.Counter = collections.Counter()

    def visit(name: str, seen: tuple = ()) -> None:
        for line in comps.get(name, ()):
            counts[_opcode(line)] += 1
            for callee in re.findall(r"(?:calls|to_apply)=%?([\w.\-]+)", line):
                if callee not in seen:
                    visit(callee, (*seen, callee))

    visit(body)
    top = [_opcode(line) for line in comps[body]]
    copies = sum(_result_bytes(line) for line in comps[body] if _opcode(line) == "copy")
    return {
        "kernels": sum(op in KERNELS for op in top),
        "fusions": top.count("fusion"),
        "dots": counts["dot"],
        "copy_bytes": copies,
        "transcendentals": sum(counts[op] for op in TRANSCENDENTAL),
        "divides": counts["divide"],
        "multiply_add": counts["multiply"] + counts["add"] + counts["subtract"],
        "ops": {op: counts[op] for op in TRANSCENDENTAL if counts[op]},
    }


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


def bench_config(
    surface: str,
    *,
    dtype: str = DTYPE,
    history: int | None = None,
    fractional: str = "gl",
    horizon: float | None = None,
) -> fj.Config:
    """The Config of a row: the metric windows clipped to a short ``horizon`` (as
    ``common.make_config``) and ``history`` clipped to the run's samples."""
    config = make_config(surface, dtype=dtype, horizon=horizon)
    if history is not None:
        history = min(int(history), config.n_samples)
    return config.replace(history_length=history, fractional=fractional)


def _host_devices_env(devices: int) -> dict:
    """The environment of a child process with ``devices`` XLA host devices."""
    flags = [
        f for f in os.environ.get("XLA_FLAGS", "").split()
        if not f.startswith("--xla_force_host_platform_device_count")
    ]  # fmt: skip
    if devices > 1:
        flags.append(f"--xla_force_host_platform_device_count={devices}")
    return {**os.environ, "XLA_FLAGS": " ".join(flags), "XLA_PYTHON_CLIENT_PREALLOCATE": "false"}


def _batch_executable(params: fj.Params, config: fj.Config, size: int, devices: int):
    """(jitted function, its arguments, their batch size) for one row.

    One device: ``jax.jit(simulate_vmap)`` on the batch. Several: the jitted function that
    ``flexjax.simulate_batch`` calls, on the batch padded to a multiple of the devices and
    placed as ``simulate_batch`` places a chunk (batch axis sharded, scalars replicated), so
    that an ahead-of-time compile here is the compile ``simulate_batch`` reuses.
    """
    if devices == 1:
        return jax.jit(lambda p: fj.simulate_vmap(p, config)), jax.device_put(params), size
    from flexjax import _batch  # private: simulate_batch has no ahead-of-time entry point

    local = jax.local_devices()
    if len(local) < devices:
        raise ValueError(
            f"{devices} devices asked for, {len(local)} present; allowed: run with "
            f"XLA_FLAGS=--xla_force_host_platform_device_count={devices} (as _child does)"
        )
    _, axes_key, _ = fj.batch_axes(params)
    padded = -(-size // devices) * devices
    index = np.minimum(np.arange(padded), size - 1)
    args = _batch._shard(_batch._take(params, axes_key, index), axes_key, local[:devices])
    treedef = jax.tree_util.tree_structure(params)
    return _batch._compiled(axes_key, treedef, config, False), args, padded


def bench_row(
    surface: str,
    size: int,
    repeats: int,
    max_repeat_s: float,
    *,
    dtype: str = DTYPE,
    history: int | None = None,
    fractional: str = "gl",
    horizon: float | None = None,
    devices: int = 1,
) -> dict:
    """Trace, compile and run one batch of ``size`` scenarios (in this process)."""
    from .robustness import default_ranges

    enable_x64()
    params = fj.preset("paper")
    batch = fj.sample(params, default_ranges(params), size, seed=0)
    host = jax.tree.map(lambda x: np.asarray(x, dtype), batch.params)
    config = bench_config(
        surface, dtype=dtype, history=history, fractional=fractional, horizon=horizon
    )
    fn, args, padded = _batch_executable(host, config, size, devices)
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
    status = np.asarray(out.metrics.status)[:size]
    api_s = None
    if devices > 1:  # the public path: one end-to-end call (shard, run, fetch)
        t0 = time.perf_counter()
        fj.simulate_batch(host, config, chunk_size=size, devices=jax.local_devices()[:devices])
        api_s = time.perf_counter() - t0
    peak = _maxrss_mib()
    return {
        "surface": surface,
        "batch": size,
        "dtype": dtype,
        "history": "full" if config.history_length is None else config.history_length,
        "fractional": fractional,
        "devices": devices,
        "padded_batch": padded,
        "n_steps": config.n_steps,
        "trace_s": traced - start,
        "compile_s": done - traced,
        "run_s": best,
        "runs": runs,
        "api_s": api_s,
        "sims_per_s": size / best,
        "steps_per_s": size * config.n_steps / best,
        "peak_rss_MiB": peak,
        "rss_delta_MiB": peak - rss_before,
        "device_peak_MiB": _device_peak_mib(),
        "n_diverged": int(np.sum(status == fj.DIVERGED)),
        "rmse_mean": float(np.mean(np.asarray(out.metrics.rmse)[:size])),
        "step": step_body_stats(compiled.as_text()),
        "device_list": [str(d) for d in jax.local_devices()[:devices]],
    }


def _child(
    surface: str,
    size: int,
    repeats: int,
    max_repeat_s: float,
    *,
    dtype: str = DTYPE,
    history: int | None = None,
    fractional: str = "gl",
    horizon: float | None = None,
    devices: int = 1,
) -> dict:
    """``bench_row`` in a fresh Python process (a clean peak RSS) with ``devices`` XLA host
    devices."""
    cmd = [
        sys.executable, "-m", "experiments.bench_batch", "--child", surface, str(size),
        "--repeats", str(repeats), "--max-repeat-s", str(max_repeat_s),
        "--dtype", dtype, "--history", "full" if history is None else str(history),
        "--fractional", fractional, "--devices", str(devices),
    ]  # fmt: skip
    if horizon is not None:
        cmd += ["--horizon", repr(float(horizon))]
    root = Path(__file__).resolve().parents[1]
    proc = subprocess.run(
        cmd, capture_output=True, text=True, cwd=root, env=_host_devices_env(devices)
    )
    if proc.returncode != 0:
        raise RuntimeError(f"bench row {surface} x {size} failed:\n{proc.stderr[-2000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def reference_time(
    surface: str, *, history: int | None = None, n_steps: int | None = None, repeats: int = 1
) -> float | None:
    """Best wall time of ``repeats`` runs of the NumPy reference (float64; full memory by
    default; ``n_steps`` steps, default the paper's 10,000), or None without tests/."""
    ref = _reference()
    if ref is None:
        return None
    simulate_reference, _, params_to_dict = ref
    pdict = params_to_dict(fj.preset("paper"))
    extra = {} if n_steps is None else {"n_steps": n_steps}
    best = float("inf")
    for _ in range(max(repeats, 1)):
        start = time.perf_counter()
        simulate_reference(pdict, surface, history_length=history, **extra)
        best = min(best, time.perf_counter() - start)
    return best


def run_bench(
    *,
    sizes: Sequence[int] = SIZES,
    surfaces: Sequence[str] = SURFACES,
    repeats: int = 3,
    max_repeat_s: float = 30.0,
    isolate: bool = True,
    reference: bool = True,
    dtype: str = DTYPE,
    history: int | None = None,
    fractional: str = "gl",
    horizon: float | None = None,
    devices: int = 1,
    log: Callable[[str], None] | None = None,
) -> dict:
    """All rows and the machine they ran on."""
    enable_x64()
    load = [round(x, 2) for x in os.getloadavg()] if hasattr(os, "getloadavg") else None
    options = dict(
        dtype=dtype, history=history, fractional=fractional, horizon=horizon, devices=devices
    )
    n_steps = bench_config(
        surfaces[0], dtype=dtype, history=history, fractional=fractional, horizon=horizon
    ).n_steps
    rows = []
    for surface in surfaces:
        numpy_s = reference_time(surface, history=history, n_steps=n_steps) if reference else None
        for size in sizes:
            if isolate:
                row = _child(surface, size, repeats, max_repeat_s, **options)
            else:
                row = bench_row(surface, size, repeats, max_repeat_s, **options)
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
        "dtype": dtype,
        "history": "full" if history is None else history,
        "fractional": fractional,
        "row_devices": devices,
        "samples": n_steps + 1,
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
    ("api_s", "api [s]", ">7", "{:.3f}"),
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
            f"{result['history']} history ({result['fractional']}); rows on "
            f"{result['row_devices']} device(s); {result['samples']} samples (T = 1 ms); "
            f"load average before the run {result['load_average']}",
            result["method"],
            "peak RSS / RSS + in MiB (fresh process per row: "
            f"{result['isolated_processes']}); dev peak: device peak_bytes_in_use in MiB "
            "('-': the device does not report it); api [s]: one simulate_batch call (several "
            "devices only); NumPy [s]: one reference run x batch",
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
    parser.add_argument("--dtype", choices=["float64", "float32"], default=DTYPE)
    parser.add_argument(
        "--history", default="full", help="GL history in samples, or 'full' (default)"
    )
    parser.add_argument("--fractional", choices=["gl", "soe", "oustaloup"], default="gl")
    parser.add_argument("--horizon", type=float, help="simulated time in s (default: 10)")
    parser.add_argument(
        "--devices", type=int, default=1,
        help="XLA host devices per row (> 1: rows sharded as simulate_batch does)",
    )  # fmt: skip
    parser.add_argument("--child", nargs=2, metavar=("SURFACE", "SIZE"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    history = None if args.history == "full" else int(args.history)
    options = dict(
        dtype=args.dtype,
        history=history,
        fractional=args.fractional,
        horizon=args.horizon,
        devices=args.devices,
    )
    if args.child:
        row = bench_row(
            args.child[0], int(args.child[1]), args.repeats, args.max_repeat_s, **options
        )
        print(json.dumps(row))
        return 0
    if args.devices > 1 and args.no_isolate:
        print("bench_batch: error: --devices > 1 needs isolated rows (no --no-isolate)")
        return 2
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
        **options,
        log=lambda line: print(line, file=sys.stderr, flush=True),
    )
    print(format_bench(result))
    if args.json is not None:
        write_json(args.json, result)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
