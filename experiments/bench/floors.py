"""Floors: the machine's copy bandwidth, the bytes the exact blocked Grunwald-Letnikov
layout must read per step and the time that takes, the slab products (GEMMs) alone, and
micro-benchmarks of the step body's parts (in this process)."""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

import flexjax as fj

from .machine import best_of
from .settings import bench_config, n_ops

COPY_BYTES = 256 * 2**20


def copy_bandwidth(nbytes: int = COPY_BYTES, repeats: int = 5) -> float:
    """GB/s of a NumPy copy of ``nbytes`` (bytes read + bytes written, best of ``repeats``)."""
    src = np.ones(nbytes // 8)
    dst = np.empty_like(src)
    best, _, _ = best_of(lambda: np.copyto(dst, src), repeats)
    return 2 * src.nbytes / best / 1e9


def gl_bytes_per_step(surface: str, config: fj.Config, batch: int, devices: int = 1) -> float:
    """Bytes the exact blocked GL layout reads per step (slab per device + histories)."""
    orders = n_ops(surface)
    if not orders:
        return 0.0
    word = np.dtype(config.dtype).itemsize
    n_old = max(config.n_history - 1, 1)
    block = config.block_size
    slab = sum(orders) * block * n_old * word * devices
    history = len(orders) * batch * n_old * word
    return (slab + history) / block


# begin_block's slab @ reversed history, vmapped over the scenarios as in the loop (the plain
# ``history @ slab.T`` takes a slow path at batch 1 here: ~7 ms instead of ~0.4 ms)
_slab_product = jax.jit(jax.vmap(lambda slab, history: slab @ history, in_axes=(None, 0)))


def gemm_time(rows: int, cols: int, batch: int, dtype: str, repeats: int = 5) -> float:
    """Best time of one slab product: (rows, cols) x (cols,) per scenario, vmapped."""
    slab = jnp.full((rows, cols), 1e-3, dtype)
    history = jnp.ones((batch, cols), dtype)
    jax.block_until_ready(_slab_product(slab, history))
    return best_of(lambda: _slab_product(slab, history), repeats)[0]


def gl_gemm_seconds(surface: str, config: fj.Config, batch: int, cache: dict) -> float:
    """Measured time of all the blocks' slab products of a run (``batch`` per device)."""
    n_blocks = -(-config.n_samples // config.block_size)
    n_old = max(config.n_history - 1, 1)
    total = 0.0
    for orders in n_ops(surface):
        key = (orders * config.block_size, n_old, batch, config.dtype)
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


def _chain_time(batch: int, n_steps: int, counts: tuple[int, int, int]) -> float:
    return best_of(_chain(batch, n_steps, "float64", counts), 3)[0]


def micro_benchmarks(sizes: Sequence[int], n_steps: int, counts: tuple[int, int, int]) -> dict:
    """Per-step fixed cost of a scan step, and the step's transcendental operations and
    divisions (each set alone, minus the empty scan)."""
    n_cos, n_sqrt, n_div = counts
    empty = _chain_time(1, n_steps, (0, 0, 0))
    rows = []
    for batch in sorted(set(sizes)):
        base = _chain_time(batch, n_steps, (0, 0, 0))
        cos = _chain_time(batch, n_steps, (n_cos, n_sqrt, 0))
        div = _chain_time(batch, n_steps, (0, 0, n_div))
        rows.append(
            {"batch": batch, "empty_scan_s": base, "cos_s": cos - base, "div_s": div - base}
        )
    return {
        "n_steps": n_steps,
        "empty_step_us": empty / n_steps * 1e6,
        "counts": dict(zip(("cos", "sqrt", "divide"), counts)),
        "rows": rows,
    }


def floors(throughput: list[dict], n_steps: int, *, horizon, micro: bool) -> dict:
    """The bandwidth floor and GEMM time of each GL throughput row, and (``micro``) the
    micro-benchmarks at the batch sizes of the one-device rows."""
    bandwidth = copy_bandwidth()
    gemm_cache: dict = {}
    rows = []
    for row in throughput:
        if "error" in row or row["method"] == "-":
            continue
        if row["method"] == "soe":
            rows.append({**_floor_key(row), "bytes_per_step": None, "note": "O(1) state"})
            continue
        config = bench_config(
            row["surface"],
            dtype=row["dtype"],
            history=None if row["history"] == "full" else int(row["history"]),
            horizon=horizon,
        )
        per_device = row["padded_batch"] // row["devices"]
        moved = gl_bytes_per_step(row["surface"], config, row["padded_batch"], row["devices"])
        floor_s = moved * n_steps / (bandwidth * 1e9)
        gemm_s = gl_gemm_seconds(row["surface"], config, per_device, gemm_cache)
        n_blocks = -(-config.n_samples // config.block_size)
        n_old = max(config.n_history - 1, 1)
        flops = 2 * sum(n_ops(row["surface"])) * config.block_size * n_old * per_device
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
    bench = None
    if micro:
        counts = _transcendental_counts(throughput)
        sizes = sorted({r["batch"] for r in throughput if r.get("devices") == 1})
        bench = micro_benchmarks(sizes or [1], n_steps, counts)
        body = {r["batch"]: r for r in throughput if _is_baseline(r)}
        for m in bench["rows"]:
            if m["batch"] in body:
                m["pd_run_s"] = body[m["batch"]]["run_s"]
                m["pd_kernels"] = (body[m["batch"]].get("step") or {}).get("kernels")
    return {"copy_GBps": bandwidth, "copy_bytes": COPY_BYTES, "gl": rows, "micro": bench}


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
