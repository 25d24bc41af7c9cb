"""The performance suite of flexjax (a script, not a test): throughput, the NumPy loop,
gradients, the memory-bandwidth floor of the Grunwald-Letnikov history, and the targets.

Five tables, each row of tables 1 and 3 in a fresh process (a clean peak RSS):

1. Throughput (``experiments/bench_batch.py`` rows): per surface, batch size, dtype and
   fractional method (``gl-full``: exact blocked GL over the whole history; ``gl-1000``:
   GL over the last 1,000 samples; ``soe``: full-memory GL as a window plus a sum of
   exponentials, O(1) per step), on one XLA CPU device or on one host device per core
   (``XLA_FLAGS=--xla_force_host_platform_device_count=<cores>``; the executable
   ``flexjax.simulate_batch`` calls with ``chunk_size = batch``, its batch axis sharded).
   compile = ahead-of-time ``.lower().compile()`` wall time (not in the run time); run =
   best of N calls of the compiled executable ended by ``block_until_ready``; sims/s,
   steps/s, peak RSS (``ru_maxrss``), x NumPy, and what the compiled step body holds
   (kernels per step: fusions, dots and copies XLA launches per sample; transcendental
   operations per scenario and sample).
2. The NumPy reference loop (``experiments/reference.py``, float64), one scenario per surface and
   history, timed in the same run; table 1's x NumPy is that time x batch / run.
3. Gradients of a robust cost: J = mean over 64 scenarios (seed 0: k_e 10-1000 N/m and v_e
   0.1-10 N s/m log-uniform, payload m and viscous friction v +-25 %, Coulomb friction
   Gamma_c +-50 %) of RMSE + RMSV, with respect to the six default tunables S_p, S_d, mu,
   k_s, k_st and L (L_free = L_contact tied), through ``flexjax.simulate_vmap``: primal,
   ``jax.grad`` (reverse mode; flexjax checkpoints each 100-sample block) and
   ``jax.jacfwd`` (forward mode), each compiled ahead of time; time, peak RSS and time /
   primal of the same batch.
4. Floors: the machine's copy bandwidth (NumPy copy of a 256 MiB array, best of 5, bytes
   read + written / time); per GL row the bytes the exact blocked layout must read per step
   (per block: the weight slab, n_ops B (N_h - 1) words, read once per device and shared
   by its scenarios, plus each signal's history, b (N_h - 1) words; divided by B) and the
   time that takes for the run at that bandwidth; achieved fraction = floor / run. Beside
   it the measured time of the per-block slab products alone (one GEMM per block and
   signal, as XLA runs it here) and micro-benchmarks of the step body's parts: one scan
   step's fixed overhead, and the transcendental operations of a step at each batch size.
   soe moves O(1) words per step (a 16-sample window and ~40 tail states per signal).
5. Targets (measured value, met / not met).

The machine may be shared: the load average is printed before, after and per row.

Run::

    python -m experiments.bench [--quick | --full] [--json results/bench.json]

Default (about 10 min on an idle 2-core machine; ~20 with the load at 5): PD^mu at batch 1,
64 and 256 in float64 with gl-full, gl-1000 and soe on one device, and at 256 on all cores;
float32 soe at 256; PI^lambda D^mu at 256 with gl-full and soe (also on all cores); PD (no
fractional operator) at 1 and 256 (and 256 on all cores) as the loop body's baseline; the
gradients of PD^mu with the three methods; the micro-benchmarks. ``--full``:
every surface, batch 1 / 64 / 256 / 1,024, both dtypes, all methods, 1 and all devices, the
gradients of both fractional surfaces (hours on 2 cores). ``--quick``: a smoke run of a
minute or two (PD^mu at 16 scenarios, gradients of 8 with gl-1000). Any of --surfaces,
--sizes, --dtypes, --methods or --devices replaces the product and drops the extra rows.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import re
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import flexjax as fj

from . import bench_batch as bb
from .common import SURFACE_TEXT, enable_x64, write_json

# the GL orders of each surface, per signal (e, e'): flexjax._sliding.FRACTIONAL_ORDERS
N_OPS = {"pd": (), "pid": (), "pd_mu": (1, 1), "pi_lambda_d_mu": (3, 1)}
FRACTIONAL_SURFACES = ("pd_mu", "pi_lambda_d_mu")
METHODS = ("gl-full", "gl-1000", "soe")
TUNABLES = ("S_p", "S_d", "mu", "k_s", "k_st", "L")
GRADIENT_MODES = ("primal", "grad", "jacfwd")
COPY_BYTES = 256 * 2**20
TARGET_RUN_S = 0.5
TARGET_SPEEDUP = 250.0
TARGET_GRAD_RATIO = 5.0
TARGET_GRAD_BYTES = 2e9
TARGET_COMPILE_S = 10.0


def parse_method(method: str) -> tuple[str, int | None]:
    """``gl-full`` / ``gl-<N>`` / ``soe`` -> (Config.fractional, Config.history_length)."""
    if method == "soe":
        return "soe", None
    if method == "gl-full":
        return "gl", None
    match = re.fullmatch(r"gl-(\d+)", method)
    if match is None or int(match.group(1)) < 1:
        raise ValueError(f"method {method!r}; allowed: gl-full, gl-<N> (N >= 1) or soe")
    return "gl", int(match.group(1))


def _load() -> list[float] | None:
    return [round(x, 2) for x in os.getloadavg()] if hasattr(os, "getloadavg") else None


# ---------------------------------------------------------------------------------------
# 3. gradient rows
# ---------------------------------------------------------------------------------------
def robust_cost(config: fj.Config) -> Callable:
    """J(theta, params) = mean over the batch of RMSE + RMSV (theta: the six tunables)."""

    def cost(theta, params: fj.Params):
        gains = params.gains.replace(
            S_p=theta[0],
            S_d=theta[1],
            mu=theta[2],
            k_s=theta[3],
            k_st=theta[4],
            L_free=theta[5],
            L_contact=theta[5],
        )
        metrics = fj.simulate_vmap(params.replace(gains=gains), config).metrics
        return jnp.mean(metrics.rmse + metrics.rmsv_V)

    return cost


def gradient_row(
    surface: str,
    method: str,
    size: int,
    mode: str,
    repeats: int,
    max_repeat_s: float,
    horizon: float | None = None,
) -> dict:
    """Compile (ahead of time) and time the primal J, ``jax.grad`` or ``jax.jacfwd`` of it."""
    from .robustness import default_ranges

    enable_x64()
    fractional, history = parse_method(method)
    config = bb.bench_config(surface, history=history, fractional=fractional, horizon=horizon)
    base = fj.preset("paper")
    batch = fj.sample(base, default_ranges(base), size, seed=0)
    params = jax.device_put(jax.tree.map(lambda x: np.asarray(x, np.float64), batch.params))
    g = base.gains
    theta = jnp.asarray([float(getattr(g, n if n != "L" else "L_free")) for n in TUNABLES])
    cost = robust_cost(config)
    transform = {"primal": lambda f: f, "grad": jax.grad, "jacfwd": jax.jacfwd}[mode]
    fn = jax.jit(transform(cost))
    rss_before = bb._maxrss_mib()
    start = time.perf_counter()
    lowered = fn.lower(theta, params)
    traced = time.perf_counter()
    compiled = lowered.compile()
    done = time.perf_counter()
    best, runs, spent, out = float("inf"), 0, 0.0, None
    while runs < repeats and (runs == 0 or spent < max_repeat_s):
        t0 = time.perf_counter()
        out = jax.block_until_ready(compiled(theta, params))
        elapsed = time.perf_counter() - t0
        best, runs, spent = min(best, elapsed), runs + 1, spent + elapsed
    peak = bb._maxrss_mib()
    value = np.atleast_1d(np.asarray(out, np.float64))
    return {
        "surface": surface,
        "method": method,
        "mode": mode,
        "batch": size,
        "dtype": config.dtype,
        "n_steps": config.n_steps,
        "remat": config.remat,
        "trace_s": traced - start,
        "compile_s": done - traced,
        "run_s": best,
        "runs": runs,
        "peak_rss_MiB": peak,
        "rss_delta_MiB": peak - rss_before,
        "value": value.tolist(),
        "finite": bool(np.all(np.isfinite(value))),
    }


def _gradient_child(spec: dict) -> dict:
    """``gradient_row`` in a fresh process (one device)."""
    cmd = [sys.executable, "-m", "experiments.bench", "--gradient-child", json.dumps(spec)]
    root = Path(__file__).resolve().parents[1]
    proc = subprocess.run(
        cmd, capture_output=True, text=True, cwd=root, env=bb._host_devices_env(1)
    )
    if proc.returncode != 0:
        raise RuntimeError(
            f"gradient row {spec} failed (rc {proc.returncode}):\n{proc.stderr[-2000:]}"
        )
    return json.loads(proc.stdout.strip().splitlines()[-1])


# ---------------------------------------------------------------------------------------
# 4. floors and micro-benchmarks (in this process)
# ---------------------------------------------------------------------------------------
def copy_bandwidth(nbytes: int = COPY_BYTES, repeats: int = 5) -> float:
    """GB/s of a NumPy copy of ``nbytes`` (bytes read + bytes written, best of ``repeats``)."""
    src = np.ones(nbytes // 8)
    dst = np.empty_like(src)
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        np.copyto(dst, src)
        best = min(best, time.perf_counter() - start)
    return 2 * src.nbytes / best / 1e9


def gl_bytes_per_step(surface: str, config: fj.Config, batch: int, devices: int = 1) -> float:
    """Bytes the exact blocked GL layout reads per step (slab per device + histories)."""
    n_ops = N_OPS[surface]
    if not n_ops:
        return 0.0
    word = np.dtype(config.dtype).itemsize
    n_old = max(config.n_history - 1, 1)
    block = config.block_size
    slab = sum(n_ops) * block * n_old * word * devices
    history = len(n_ops) * batch * n_old * word
    return (slab + history) / block


def _best_time(fn: Callable[[], object], repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - start)
    return best


# begin_block's slab @ reversed history, vmapped over the scenarios as in the loop (the plain
# ``history @ slab.T`` takes a slow path at batch 1 here: ~7 ms instead of ~0.4 ms)
_slab_product = jax.jit(jax.vmap(lambda slab, history: slab @ history, in_axes=(None, 0)))


def gemm_time(rows: int, cols: int, batch: int, dtype: str, repeats: int = 5) -> float:
    """Best time of one slab product: (rows, cols) x (cols,) per scenario, vmapped."""
    slab = jnp.full((rows, cols), 1e-3, dtype)
    history = jnp.ones((batch, cols), dtype)
    jax.block_until_ready(_slab_product(slab, history))
    return _best_time(lambda: _slab_product(slab, history), repeats)


def gl_gemm_seconds(surface: str, config: fj.Config, batch: int, cache: dict) -> float:
    """Measured time of all the blocks' slab products of a run (``batch`` per device)."""
    n_blocks = -(-config.n_samples // config.block_size)
    n_old = max(config.n_history - 1, 1)
    total = 0.0
    for n_ops in N_OPS[surface]:
        key = (n_ops * config.block_size, n_old, batch, config.dtype)
        if key not in cache:
            cache[key] = gemm_time(*key)
        total += cache[key]
    return total * n_blocks


def _chain(batch: int, n_steps: int, dtype: str, counts: tuple[int, int, int]):
    """A scan of ``n_steps`` steps on a (batch,) carry doing n_cos cos, n_sqrt sqrt and
    n_div divisions per step (each dependent on the last)."""
    n_cos, n_sqrt, n_div = counts

    def step(y, _):
        for _ in range(n_cos):
            y = y + 1e-3 * jnp.cos(y)
        for _ in range(n_sqrt):
            y = jnp.sqrt(y * y + 1e-3)
        for _ in range(n_div):
            y = y + 1e-3 / (1.0 + y * y)
        if not any(counts):
            y = y * 0.999 + 1e-3
        return y, None

    fn = jax.jit(lambda y: jax.lax.scan(step, y, None, length=n_steps)[0])
    y0 = jnp.linspace(0.1, 0.2, batch, dtype=dtype)
    jax.block_until_ready(fn(y0))
    return lambda: fn(y0)


def micro_benchmarks(sizes: Sequence[int], n_steps: int, counts: tuple[int, int, int]) -> dict:
    """Per-step fixed cost of a scan step, and the step's transcendental operations and
    divisions (each set alone, minus the empty scan)."""
    n_cos, n_sqrt, n_div = counts
    empty = _best_time(_chain(1, n_steps, "float64", (0, 0, 0)), 3)
    rows = []
    for batch in sorted(set(sizes)):
        base = _best_time(_chain(batch, n_steps, "float64", (0, 0, 0)), 3)
        cos = _best_time(_chain(batch, n_steps, "float64", (n_cos, n_sqrt, 0)), 3)
        div = _best_time(_chain(batch, n_steps, "float64", (0, 0, n_div)), 3)
        rows.append(
            {"batch": batch, "empty_scan_s": base, "cos_s": cos - base, "div_s": div - base}
        )
    return {
        "n_steps": n_steps,
        "empty_step_us": empty / n_steps * 1e6,
        "counts": dict(zip(("cos", "sqrt", "divide"), counts)),
        "rows": rows,
    }


# ---------------------------------------------------------------------------------------
# the plan
# ---------------------------------------------------------------------------------------
ALL_CORES = os.cpu_count() or 1


@dataclasses.dataclass(frozen=True)
class Plan:
    """What one run of the suite measures: the product of surfaces x methods x dtypes x
    sizes x devices (several devices only from ``multi_min_size`` scenarios on), plus the
    ``extra`` rows (surface, size, dtype, method, devices), and the gradient rows."""

    surfaces: tuple[str, ...] = ("pd_mu",)
    sizes: tuple[int, ...] = (1, 64, 256)
    dtypes: tuple[str, ...] = ("float64",)
    methods: tuple[str, ...] = METHODS
    devices: tuple[int, ...] = (1, ALL_CORES)
    multi_min_size: int = 256
    extra: tuple[tuple, ...] = (
        ("pd_mu", 256, "float32", "soe", 1),
        ("pi_lambda_d_mu", 256, "float64", "gl-full", 1),
        ("pi_lambda_d_mu", 256, "float64", "soe", 1),
        ("pi_lambda_d_mu", 256, "float64", "gl-full", ALL_CORES),
        ("pi_lambda_d_mu", 256, "float64", "soe", ALL_CORES),
        ("pd", 1, "float64", "-", 1),  # the loop body without a fractional operator
        ("pd", 256, "float64", "-", 1),
        ("pd", 256, "float64", "-", ALL_CORES),
    )
    gradient_surfaces: tuple[str, ...] = ("pd_mu",)
    gradient_methods: tuple[str, ...] = METHODS
    gradient_modes: tuple[str, ...] = GRADIENT_MODES
    gradient_size: int = 64
    horizon: float | None = None
    repeats: int = 3
    gradient_repeats: int = 2
    max_repeat_s: float = 12.0
    reference_repeats: int = 1
    micro: bool = True
    isolate: bool = True

    def throughput_specs(self) -> list[tuple]:
        specs = []
        for surface in self.surfaces:
            methods = self.methods if N_OPS[surface] else ("-",)
            for method in methods:
                for dtype in self.dtypes:
                    for size in self.sizes:
                        for devices in self.devices:
                            if devices > 1 and size < self.multi_min_size:
                                continue
                            specs.append((surface, size, dtype, method, devices))
        specs += [s for s in self.extra if s not in specs]
        return specs

    def gradient_specs(self) -> list[dict]:
        return [
            dict(surface=s, method=m, size=self.gradient_size, mode=mode)
            for s in self.gradient_surfaces
            for m in self.gradient_methods
            for mode in self.gradient_modes
        ]


QUICK = Plan(
    sizes=(16,),
    methods=("gl-full", "soe"),
    multi_min_size=16,
    extra=(),
    gradient_methods=("gl-1000",),
    gradient_modes=("primal", "grad"),
    gradient_size=8,
    repeats=2,
    gradient_repeats=1,
    max_repeat_s=3.0,
    micro=False,
)
FULL = Plan(
    surfaces=tuple(fj.SURFACES),
    sizes=(1, 64, 256, 1024),
    dtypes=("float64", "float32"),
    multi_min_size=1,
    extra=(),
    gradient_surfaces=FRACTIONAL_SURFACES,
    max_repeat_s=20.0,
)


# ---------------------------------------------------------------------------------------
# running
# ---------------------------------------------------------------------------------------
def _throughput_row(spec: tuple, plan: Plan) -> dict:
    surface, size, dtype, method, devices = spec
    fractional, history = parse_method("gl-full" if method == "-" else method)
    options = dict(
        dtype=dtype, history=history, fractional=fractional, horizon=plan.horizon, devices=devices
    )
    load = _load()
    try:
        if plan.isolate or devices > 1:
            row = bb._child(surface, size, plan.repeats, plan.max_repeat_s, **options)
        else:
            row = bb.bench_row(surface, size, plan.repeats, plan.max_repeat_s, **options)
    except (RuntimeError, ValueError) as exc:
        row = {"surface": surface, "batch": size, "dtype": dtype, "devices": devices}
        row["error"] = " ".join(str(exc).split())[-400:]
    row["method"] = method
    row["load_1min"] = load[0] if load else None
    return row


def _gradient(spec: dict, plan: Plan) -> dict:
    args = dict(
        spec, repeats=plan.gradient_repeats, max_repeat_s=plan.max_repeat_s, horizon=plan.horizon
    )
    load = _load()
    try:
        row = _gradient_child(args) if plan.isolate else gradient_row(**args)
    except (RuntimeError, ValueError) as exc:
        row = {**spec, "error": " ".join(str(exc).split())[-400:]}
    row["load_1min"] = load[0] if load else None
    return row


def _machine() -> dict:
    device = jax.devices()[0]
    return {
        "devices": [str(d) for d in jax.devices()],
        "platform": device.platform,
        "device_kind": getattr(device, "device_kind", ""),
        "jax": jax.__version__,
        "python": platform.python_version(),
        "cpu": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
    }


def run_suite(plan: Plan, log: Callable[[str], None] | None = None) -> dict:
    """Every table's rows, the floors and the targets (what ``--json`` writes)."""
    enable_x64()
    log = log or (lambda line: None)
    load_before = _load()
    started = time.perf_counter()
    config = bb.bench_config("pd_mu", horizon=plan.horizon)
    n_steps = config.n_steps

    specs = plan.throughput_specs()
    pairs = []
    for surface, _, _, method, _ in specs:
        history = None if method == "-" else parse_method(method)[1]
        history = None if history is None else min(history, n_steps + 1)
        if (surface, history) not in pairs:
            pairs.append((surface, history))
    reference = [
        {"surface": s, "history": "full" if h is None else h, "n_steps": n_steps, "samples": []}
        for s, h in pairs
    ]

    def time_references(when: str) -> None:
        for ref, (surface, history) in zip(reference, pairs):
            if plan.reference_repeats < 1:
                return
            seconds = bb.reference_time(
                surface, history=history, n_steps=n_steps, repeats=plan.reference_repeats
            )
            if seconds is None:
                return
            ref["samples"].append(seconds)
            ref["numpy_s"], ref["runs"] = min(ref["samples"]), len(ref["samples"])
            log(f"NumPy {surface} history {ref['history']} ({when}): {seconds:.3f} s")

    def add_speedup(row: dict) -> None:
        history = "full" if row["method"] in ("-", "soe") else row.get("history")
        ref = next(
            (r for r in reference if (r["surface"], r["history"]) == (row["surface"], history)),
            None,
        )
        if "error" not in row and ref is not None and "numpy_s" in ref:
            row["numpy_batch_s"] = ref["numpy_s"] * row["batch"]
            row["speedup"] = row["numpy_batch_s"] / row["run_s"]

    time_references("before the rows")
    log(format_throughput_header())
    throughput = []
    for spec in specs:
        row = _throughput_row(spec, plan)
        add_speedup(row)
        throughput.append(row)
        log(format_throughput_row(row))
    time_references("after the rows")  # the best of both: less bias from a changing load
    for row in throughput:
        add_speedup(row)
    reference = [r for r in reference if "numpy_s" in r]

    gradient = []
    if plan.gradient_specs():
        log(format_gradient_header())
    for spec in plan.gradient_specs():
        row = _gradient(spec, plan)
        gradient.append(row)
        _relative(gradient)
        log(format_gradient_row(row))

    floors = _floors(plan, throughput, n_steps)
    result = {
        "machine": _machine(),
        "load_average_before": load_before,
        "load_average_after": _load(),
        "wall_s": time.perf_counter() - started,
        "n_steps": n_steps,
        "plan": dataclasses.asdict(plan),
        "throughput": throughput,
        "reference": reference,
        "gradient": gradient,
        "floors": floors,
    }
    result["targets"] = targets(result)
    return result


def _relative(rows: list[dict]) -> None:
    """time / primal, and reverse against forward, per (surface, method, batch)."""
    primal = {
        (r["surface"], r["method"], r["batch"]): r["run_s"]
        for r in rows
        if r.get("mode") == "primal" and "run_s" in r
    }
    values = {(r["surface"], r["method"], r["batch"], r["mode"]): r.get("value") for r in rows}
    for r in rows:
        key = (r["surface"], r["method"], r["batch"])
        if "run_s" in r and key in primal:
            r["x_primal"] = r["run_s"] / primal[key]
        rev, fwd = values.get((*key, "grad")), values.get((*key, "jacfwd"))
        if r.get("mode") in ("grad", "jacfwd") and rev and fwd:
            a, b = np.asarray(rev), np.asarray(fwd)
            r["rev_vs_fwd"] = float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


def _floors(plan: Plan, throughput: list[dict], n_steps: int) -> dict:
    bandwidth = copy_bandwidth()
    gemm_cache: dict = {}
    rows = []
    for row in throughput:
        if "error" in row or row["method"] == "-":
            continue
        if row["method"] == "soe":
            rows.append({**_floor_key(row), "bytes_per_step": None, "note": "O(1) state"})
            continue
        config = bb.bench_config(
            row["surface"],
            dtype=row["dtype"],
            history=None if row["history"] == "full" else int(row["history"]),
            horizon=plan.horizon,
        )
        per_device = row["padded_batch"] // row["devices"]
        moved = gl_bytes_per_step(row["surface"], config, row["padded_batch"], row["devices"])
        floor_s = moved * n_steps / (bandwidth * 1e9)
        gemm_s = gl_gemm_seconds(row["surface"], config, per_device, gemm_cache)
        n_blocks = -(-config.n_samples // config.block_size)
        n_old = max(config.n_history - 1, 1)
        flops = 2 * sum(N_OPS[row["surface"]]) * config.block_size * n_old * per_device
        rows.append(
            {
                **_floor_key(row),
                "bytes_per_step": moved,
                "floor_s": floor_s,
                "fraction": floor_s / row["run_s"],
                "gemm_s": gemm_s,
                "gemm_share": gemm_s / row["run_s"],
                "gemm_GFLOP": flops * n_blocks / 1e9,
                "gemm_GFLOPps": flops * n_blocks / gemm_s / 1e9,
            }
        )
    micro = None
    if plan.micro:
        counts = _transcendental_counts(throughput)
        sizes = sorted({r["batch"] for r in throughput if r.get("devices") == 1})
        micro = micro_benchmarks(sizes or [1], n_steps, counts)
        body = {r["batch"]: r for r in throughput if _is_baseline(r)}
        for m in micro["rows"]:
            if m["batch"] in body:
                m["pd_run_s"] = body[m["batch"]]["run_s"]
                m["pd_kernels"] = (body[m["batch"]].get("step") or {}).get("kernels")
    return {"copy_GBps": bandwidth, "copy_bytes": COPY_BYTES, "gl": rows, "micro": micro}


def _floor_key(row: dict) -> dict:
    keys = ("surface", "method", "dtype", "batch", "devices", "run_s")
    return {k: row.get(k) for k in keys}


def _is_baseline(row: dict) -> bool:
    return (
        row.get("surface") == "pd"
        and row.get("dtype") == "float64"
        and row.get("devices") == 1
        and "run_s" in row
    )


def _transcendental_counts(throughput: list[dict]) -> tuple[int, int, int]:
    """(cos, sqrt, divide) per step of the PD step body, from its HLO (13, 5, 23 if absent)."""
    for row in throughput:
        ops = (row.get("step") or {}).get("ops")
        if row.get("surface") == "pd" and ops is not None:
            return ops.get("cosine", 0), ops.get("sqrt", 0), row["step"].get("divides", 0)
    return 13, 5, 23


def _best_row(rows, **match) -> dict | None:
    """The fastest error-free row with these fields."""
    found = [
        r
        for r in rows
        if "run_s" in r
        and all(r.get(k) in (v if isinstance(v, tuple) else (v,)) for k, v in match.items())
    ]
    return min(found, key=lambda r: r["run_s"]) if found else None


def targets(result: dict) -> list[dict]:
    """Each target: what was measured, on which row, met or not (None: not measured)."""
    out = []
    full_run = result["n_steps"] == 10_000
    best = _best_row(
        result["throughput"],
        surface="pd_mu",
        batch=256,
        dtype="float64",
        method=("gl-full", "soe"),
    )
    where = _where(best) if best else "not run (needs pd_mu, batch 256, float64, gl-full/soe)"
    if best and not full_run:
        where += f" ({result['n_steps']} steps, not 10,000: no verdict)"
    run = best["run_s"] if best else None
    speedup = best.get("speedup") if best else None
    out.append(
        _target(
            "PD^mu x 256, float64, full memory: run",
            f"<= {TARGET_RUN_S} s",
            run,
            run is not None and run <= TARGET_RUN_S,
            where,
            full_run,
            "{:.3f} s",
        )
    )
    out.append(
        _target(
            "  the same, against the NumPy loop",
            f">= {TARGET_SPEEDUP:.0f}x",
            speedup,
            speedup is not None and speedup >= TARGET_SPEEDUP,
            where,
            full_run,
            "{:.0f}x",
        )
    )
    grads = [r for r in result["gradient"] if r.get("mode") != "primal" and "x_primal" in r]
    for method in dict.fromkeys(r["method"] for r in grads):
        pick = min((r for r in grads if r["method"] == method), key=lambda r: r["x_primal"])
        where = f"{pick['surface']} {method} {pick['mode']}, batch {pick['batch']}"
        verdict = pick["batch"] == 64 and full_run
        ratio, rss = pick["x_primal"], pick["peak_rss_MiB"]
        name = f"gradient of J, {method}: time / primal"
        goal = f"<= {TARGET_GRAD_RATIO:.0f}x"
        out.append(
            _target(name, goal, ratio, ratio <= TARGET_GRAD_RATIO, where, verdict, "{:.2f}x")
        )
        ok = rss * 2**20 <= TARGET_GRAD_BYTES
        out.append(
            _target("  the same: peak RSS", "<= 2 GB", rss, ok, where, verdict, "{:.0f} MiB")
        )
    for surface in dict.fromkeys(r["surface"] for r in result["throughput"]):
        rows = [r for r in result["throughput"] if r["surface"] == surface and "compile_s" in r]
        if not rows:
            continue
        total = [r["trace_s"] + r["compile_s"] for r in rows]
        median = float(np.median(total))
        where = f"median of {len(rows)} rows (range {min(total):.1f}-{max(total):.1f} s)"
        out.append(
            _target(
                f"trace + compile, {SURFACE_TEXT[surface]}",
                f"<= {TARGET_COMPILE_S:.0f} s",
                median,
                median <= TARGET_COMPILE_S,
                where,
                True,
                "{:.2f} s",
            )
        )
    return out


def _target(name, goal, value, ok, where, verdict, fmt) -> dict:
    met = None if value is None or not verdict else bool(ok)
    text = "-" if value is None else fmt.format(value)
    return {
        "target": name,
        "goal": goal,
        "value": value,
        "measured": text,
        "met": met,
        "row": where,
    }


def _where(row: dict) -> str:
    return (
        f"{row['surface']} {row['method']} {row['dtype']} batch {row['batch']} "
        f"on {row['devices']} device(s)"
    )


# ---------------------------------------------------------------------------------------
# tables
# ---------------------------------------------------------------------------------------
def _cell(value, spec: str, fmt: str) -> str:
    return format("-" if value is None else fmt.format(value), spec)


def _table(columns, rows) -> list[str]:
    head = "  ".join(format(label, spec) for _, label, spec, _ in columns)
    lines = [head, "-" * len(head)]
    for row in rows:
        lines.append("  ".join(_cell(row.get(k), spec, fmt) for k, _, spec, fmt in columns))
    return lines


THROUGHPUT_COLUMNS = (
    ("surface_text", "surface", "<14", "{}"),
    ("method", "method", "<7", "{}"),
    ("dtype", "dtype", "<7", "{}"),
    ("batch", "batch", ">5", "{}"),
    ("devices", "dev", ">3", "{}"),
    ("trace_s", "trace[s]", ">8", "{:.2f}"),
    ("compile_s", "compile[s]", ">10", "{:.2f}"),
    ("run_s", "run[s]", ">7", "{:.3f}"),
    ("runs", "n", ">2", "{}"),
    ("sims_per_s", "sims/s", ">8", "{:.1f}"),
    ("steps_per_s", "steps/s", ">8", "{:.3g}"),
    ("peak_rss_MiB", "RSS[MiB]", ">8", "{:.0f}"),
    ("speedup", "xNumPy", ">6", "{:.1f}"),
    ("kernels", "kern/step", ">9", "{}"),
    ("transcendentals", "transc/step", ">11", "{}"),
    ("ns_per_scenario_step", "ns/(sc*step)", ">12", "{:.0f}"),
    ("load_1min", "load", ">5", "{:.1f}"),
)


def _throughput_view(row: dict) -> dict:
    view = {**row, "surface_text": SURFACE_TEXT.get(row.get("surface"), row.get("surface"))}
    view.update({k: (row.get("step") or {}).get(k) for k in ("kernels", "transcendentals")})
    if "run_s" in row:
        view["ns_per_scenario_step"] = row["run_s"] / (row["batch"] * row["n_steps"]) * 1e9
    if "error" in row:
        view["method"] = f"{row.get('method')} ERROR"
    return view


def format_throughput_header() -> str:
    return "\n".join(_table(THROUGHPUT_COLUMNS, []))


def format_throughput_row(row: dict) -> str:
    line = _table(THROUGHPUT_COLUMNS, [_throughput_view(row)])[-1]
    return line + (f"\n    error: {row['error']}" if "error" in row else "")


GRADIENT_COLUMNS = (
    ("surface_text", "surface", "<14", "{}"),
    ("method", "method", "<7", "{}"),
    ("mode", "mode", "<6", "{}"),
    ("batch", "batch", ">5", "{}"),
    ("compile_s", "compile[s]", ">10", "{:.2f}"),
    ("run_s", "run[s]", ">7", "{:.3f}"),
    ("runs", "n", ">2", "{}"),
    ("x_primal", "x primal", ">8", "{:.2f}"),
    ("peak_rss_MiB", "RSS[MiB]", ">8", "{:.0f}"),
    ("rss_delta_MiB", "RSS+[MiB]", ">9", "{:.0f}"),
    ("J", "J", ">7", "{:.4f}"),
    ("grad_norm", "|dJ|", ">8", "{:.3g}"),
    ("rev_vs_fwd", "rev-fwd", ">8", "{:.1e}"),
    ("load_1min", "load", ">5", "{:.1f}"),
)


def _gradient_view(row: dict) -> dict:
    view = {**row, "surface_text": SURFACE_TEXT.get(row.get("surface"), row.get("surface"))}
    value = row.get("value")
    if value is not None and row.get("mode") == "primal":
        view["J"] = value[0]
    elif value is not None:
        view["grad_norm"] = float(np.linalg.norm(value))
    if "error" in row:
        view["mode"] = f"{row.get('mode')} ERROR"
    return view


def format_gradient_header() -> str:
    return "\n".join(_table(GRADIENT_COLUMNS, []))


def format_gradient_row(row: dict) -> str:
    line = _table(GRADIENT_COLUMNS, [_gradient_view(row)])[-1]
    return line + (f"\n    error: {row['error']}" if "error" in row else "")


FLOOR_COLUMNS = (
    ("surface_text", "surface", "<14", "{}"),
    ("method", "method", "<7", "{}"),
    ("dtype", "dtype", "<7", "{}"),
    ("batch", "batch", ">5", "{}"),
    ("devices", "dev", ">3", "{}"),
    ("MB_per_step", "MB/step", ">7", "{:.2f}"),
    ("floor_s", "floor[s]", ">8", "{:.3f}"),
    ("run_s", "run[s]", ">7", "{:.3f}"),
    ("fraction", "floor/run", ">9", "{:.2f}"),
    ("gemm_s", "GEMMs[s]", ">8", "{:.3f}"),
    ("gemm_share", "GEMMs/run", ">9", "{:.2f}"),
    ("gemm_GFLOP", "GFLOP/dev", ">9", "{:.1f}"),
    ("gemm_GFLOPps", "GFLOP/s", ">7", "{:.1f}"),
    ("note", "", "<12", "{}"),
)
MICRO_COLUMNS = (
    ("batch", "batch", ">5", "{}"),
    ("pd_run_s", "PD run[s]", ">9", "{:.3f}"),
    ("pd_us_step", "PD us/step", ">10", "{:.2f}"),
    ("pd_us_kernel", "us/kernel", ">9", "{:.3f}"),
    ("empty_scan_s", "empty scan[s]", ">13", "{:.3f}"),
    ("cos_s", "cos+sqrt[s]", ">11", "{:.3f}"),
    ("div_s", "div[s]", ">7", "{:.3f}"),
    ("share", "(cos+div)/PD", ">12", "{:.2f}"),
)


def format_suite(result: dict) -> str:
    m = result["machine"]
    lines = [
        f"device: {', '.join(m['devices'])} ({m['device_kind']}; jax.devices() of this process; "
        f"'dev' > 1 rows ran with one XLA host device per core); {m['cpu_count']} CPU cores "
        f"({m['cpu']}); jax {m['jax']}; python {m['python']}",
        f"load average (1, 5, 15 min): before {result['load_average_before']}, after "
        f"{result['load_average_after']}; 'load' column: 1-min load when the row started; "
        f"suite wall time {result['wall_s']:.0f} s",
        f"{result['n_steps']} steps per simulation (T = 1 ms); rows in fresh processes: "
        f"{result['plan']['isolate']}; run = best of up to {result['plan']['repeats']} "
        f"(gradients {result['plan']['gradient_repeats']}), fewer once a row has spent "
        f"{result['plan']['max_repeat_s']} s",
        "",
        "1. Throughput (compile: ahead-of-time .lower().compile(), not in run; dev > 1: the "
        "executable simulate_batch calls, batch sharded over host devices, padded to a "
        "multiple of them; kern/step: fusions, dots, copies, dynamic slices XLA launches per "
        "sample; transc/step: cos, sqrt, exp, sin, power ... ops per sample, each on the batch)",
        *_table(THROUGHPUT_COLUMNS, [_throughput_view(r) for r in result["throughput"]]),
    ]
    errors = [r for r in result["throughput"] if "error" in r]
    lines += [
        f"    error ({_where({**r, 'method': r.get('method')})}): {r['error']}" for r in errors
    ]
    lines += [
        "",
        "2. NumPy reference loop (experiments/reference.py, float64, one scenario; timed before and "
        "after the throughput rows, best of both, x NumPy = best x batch / run)",
    ]
    ref_cols = (
        ("surface_text", "surface", "<14", "{}"),
        ("history", "history", ">7", "{}"),
        ("n_steps", "steps", ">6", "{}"),
        ("numpy_s", "best[s]", ">7", "{:.3f}"),
        ("samples_text", "before, after [s]", "<18", "{}"),
        ("us", "us/step", ">7", "{:.1f}"),
    )
    ref_rows = [
        {
            **r,
            "surface_text": SURFACE_TEXT[r["surface"]],
            "us": r["numpy_s"] / r["n_steps"] * 1e6,
            "samples_text": ", ".join(f"{x:.3f}" for x in r["samples"]),
        }
        for r in result["reference"]
    ]
    lines += _table(ref_cols, ref_rows) if ref_rows else ["(not run)"]
    lines += [
        "",
        "3. Gradients of J = mean(RMSE + RMSV) over the batch w.r.t. S_p, S_d, mu, k_s, k_st, "
        "L (L_free = L_contact), float64, 1 device (grad: reverse mode, blocks checkpointed; "
        "jacfwd: forward mode, 6 tangents; x primal: time / the primal J of the same batch; "
        "rev-fwd: max |grad - jacfwd| / max |jacfwd|)",
    ]
    if result["gradient"]:
        lines += _table(GRADIENT_COLUMNS, [_gradient_view(r) for r in result["gradient"]])
        lines += [
            f"    error ({r['method']} {r['mode']}): {r['error']}"
            for r in result["gradient"]
            if "error" in r
        ]
    else:
        lines.append("(not run)")
    floors = result["floors"]
    lines += [
        "",
        f"4. Floors. Copy bandwidth {floors['copy_GBps']:.1f} GB/s (NumPy copy of "
        f"{floors['copy_bytes'] // 2**20} MiB, best of 5, bytes read + written / time). GL "
        "exact blocked layout, bytes read per step = [n_ops B (N_h-1) w x devices (slab) + "
        "n_signals b (N_h-1) w (histories)] / B, w = word size; floor = that x steps / "
        "bandwidth; GEMMs: the measured slab products alone (one per block and signal, "
        "batch per device); soe: O(1) words per step (16-sample window + ~40 tail states "
        "per signal), no bandwidth floor",
    ]
    gl_rows = [
        {
            **r,
            "surface_text": SURFACE_TEXT[r["surface"]],
            "MB_per_step": None if r.get("bytes_per_step") is None else r["bytes_per_step"] / 1e6,
        }
        for r in floors["gl"]
    ]
    lines += _table(FLOOR_COLUMNS, gl_rows) if gl_rows else ["(no GL rows)"]
    micro = floors.get("micro")
    if micro:
        c = micro["counts"]
        lines += [
            "",
            f"   Step-body micro-benchmarks (float64, {micro['n_steps']} steps, 1 device): an "
            f"empty scan step costs {micro['empty_step_us']:.3f} us; cos+sqrt: {c['cos']} cos "
            f"and {c['sqrt']} sqrt per step, div: {c['divide']} divisions per step (the counts "
            "of the PD step body's HLO), each on the batch vector in one fused scan, minus the "
            "empty scan; PD run: the whole loop without a fractional operator (table 1), "
            "us/kernel: its time per step / its kernels per step",
        ]
        micro_rows = []
        for r in micro["rows"]:
            view = dict(r)
            if r.get("pd_run_s"):
                view["share"] = (r["cos_s"] + r["div_s"]) / r["pd_run_s"]
                view["pd_us_step"] = r["pd_run_s"] / micro["n_steps"] * 1e6
                if r.get("pd_kernels"):
                    view["pd_us_kernel"] = view["pd_us_step"] / r["pd_kernels"]
            micro_rows.append(view)
        lines += ["   " + x for x in _table(MICRO_COLUMNS, micro_rows)]
    lines += ["", "5. Targets"]
    target_cols = (
        ("target", "target", "<44", "{}"),
        ("goal", "goal", "<8", "{}"),
        ("measured", "measured", ">10", "{}"),
        ("verdict", "verdict", "<11", "{}"),
        ("row", "row", "<0", "{}"),
    )
    verdict = {True: "met", False: "NOT MET", None: "n/a"}
    lines += _table(target_cols, [{**t, "verdict": verdict[t["met"]]} for t in result["targets"]])
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------
# command line
# ---------------------------------------------------------------------------------------
def _devices(values: Sequence[str]) -> tuple[int, ...]:
    out = []
    for v in values:
        n = (os.cpu_count() or 1) if v == "all" else int(v)
        if n < 1:
            raise ValueError(f"--devices {v!r}; allowed: integers >= 1 or 'all'")
        if n not in out:
            out.append(n)
    return tuple(out)


def plan_from_args(args: argparse.Namespace) -> Plan:
    plan = QUICK if args.quick else FULL if args.full else Plan()
    changes: dict = {}
    for name in ("surfaces", "sizes", "dtypes", "methods", "gradient_methods", "gradient_modes"):
        value = getattr(args, name)
        if value is not None:
            changes[name] = tuple(value)
    if args.devices is not None:  # asked for: every batch size on every device count
        changes["devices"] = _devices(args.devices)
        changes["multi_min_size"] = 1
    for name in ("horizon", "repeats", "gradient_size", "max_repeat_s"):
        value = getattr(args, name)
        if value is not None:
            changes[name] = value
    if args.gradient_surface is not None:
        changes["gradient_surfaces"] = tuple(args.gradient_surface)
    if args.no_gradient:
        changes["gradient_modes"] = ()
    if args.no_reference:
        changes["reference_repeats"] = 0
    if args.no_micro:
        changes["micro"] = False
    if args.no_extra or any(
        k in changes for k in ("surfaces", "sizes", "dtypes", "methods", "devices")
    ):
        changes["extra"] = ()
    if args.no_isolate:
        changes["isolate"] = False
    plan = dataclasses.replace(plan, **changes)
    for s in (*plan.surfaces, *plan.gradient_surfaces):
        if s not in fj.SURFACES:
            raise ValueError(f"surface {s!r}; allowed: {list(fj.SURFACES)}")
    for m in (*plan.methods, *plan.gradient_methods):
        parse_method(m)
    for mode in plan.gradient_modes:
        if mode not in GRADIENT_MODES:
            raise ValueError(f"gradient mode {mode!r}; allowed: {list(GRADIENT_MODES)}")
    if plan.gradient_modes and "primal" not in plan.gradient_modes:
        plan = dataclasses.replace(plan, gradient_modes=("primal", *plan.gradient_modes))
    if any(n < 1 for n in (*plan.sizes, plan.gradient_size, plan.repeats)):
        raise ValueError("batch sizes, --gradient-size and --repeats must be >= 1")
    return plan


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m experiments.bench",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    size = parser.add_mutually_exclusive_group()
    size.add_argument(
        "--quick",
        action="store_true",
        help="a smoke run (about a minute on an idle 2-core machine)",
    )
    size.add_argument("--full", action="store_true", help="the whole matrix (hours on 2 cores)")
    parser.add_argument("--surfaces", nargs="+", help="throughput surfaces")
    parser.add_argument("--sizes", type=int, nargs="+", help="batch sizes")
    parser.add_argument("--dtypes", nargs="+", choices=["float64", "float32"])
    parser.add_argument("--methods", nargs="+", help="gl-full, gl-<N>, soe")
    parser.add_argument("--devices", nargs="+", help="device counts per row: integers or 'all'")
    parser.add_argument("--horizon", type=float, help="simulated time in s (default: 10)")
    parser.add_argument("--repeats", type=int, help="throughput runs per row (best)")
    parser.add_argument("--max-repeat-s", type=float, help="stop repeating a row after this")
    parser.add_argument("--gradient-surface", nargs="+", help="surfaces of the gradient rows")
    parser.add_argument("--gradient-methods", nargs="+", help="gl-full, gl-<N>, soe")
    parser.add_argument("--gradient-modes", nargs="+", help="primal, grad, jacfwd")
    parser.add_argument("--gradient-size", type=int, help="scenarios of J (default: 64)")
    parser.add_argument("--no-gradient", action="store_true", help="skip the gradient rows")
    parser.add_argument("--no-reference", action="store_true", help="skip the NumPy loop")
    parser.add_argument("--no-micro", action="store_true", help="skip the micro-benchmarks")
    parser.add_argument("--no-extra", action="store_true", help="skip the extra default rows")
    parser.add_argument(
        "--no-isolate", action="store_true", help="1-device rows in this process (no clean RSS)"
    )
    parser.add_argument("--json", type=Path, metavar="PATH", help="also write the results as JSON")
    parser.add_argument("--gradient-child", metavar="SPEC", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.gradient_child:
        print(json.dumps(gradient_row(**json.loads(args.gradient_child))))
        return 0
    try:
        plan = plan_from_args(args)
        if plan.horizon is not None:
            bb.bench_config("pd_mu", horizon=plan.horizon)
    except ValueError as exc:
        print(f"bench: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    enable_x64()
    print(f"devices: {jax.devices()}; load average {_load()}", file=sys.stderr, flush=True)
    result = run_suite(plan, log=lambda line: print(line, file=sys.stderr, flush=True))
    print(format_suite(result))
    if args.json is not None:
        write_json(args.json, result)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
