"""Gradient rows: the cost of differentiating a robust cost through the closed loop.

J = mean over the batch (scenarios as in ``flexjax robustness``) of RMSE + RMSV, with
respect to the six default tunables, through ``flexjax.simulate_vmap``: the primal,
``jax.grad`` (reverse mode) and ``jax.jacfwd`` (forward mode), each compiled ahead of time.
"""

from __future__ import annotations

import json
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

import flexjax as fj

from ..common import enable_x64
from ..robustness import default_ranges
from .machine import best_of, compile_ahead, maxrss_mib, run_child
from .settings import bench_config, parse_method

TUNABLES = ("S_p", "S_d", "mu", "k_s", "k_st", "L")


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
    enable_x64()
    fractional, history = parse_method(method)
    config = bench_config(surface, history=history, fractional=fractional, horizon=horizon)
    base = fj.preset("paper")
    batch = fj.sample(base, default_ranges(base), size, seed=0)
    params = jax.device_put(jax.tree.map(lambda x: np.asarray(x, np.float64), batch.params))
    g = base.gains
    theta = jnp.asarray([float(getattr(g, n if n != "L" else "L_free")) for n in TUNABLES])
    cost = robust_cost(config)
    transform = {"primal": lambda f: f, "grad": jax.grad, "jacfwd": jax.jacfwd}[mode]
    rss_before = maxrss_mib()
    compiled, trace_s, compile_s = compile_ahead(jax.jit(transform(cost)), theta, params)
    memory = compiled.memory_analysis()
    working = memory.temp_size_in_bytes + memory.argument_size_in_bytes
    working += memory.output_size_in_bytes
    best, runs, out = best_of(lambda: compiled(theta, params), repeats, max_repeat_s)
    peak = maxrss_mib()
    value = np.atleast_1d(np.asarray(out, np.float64))
    return {
        "surface": surface,
        "method": method,
        "mode": mode,
        "batch": size,
        "dtype": config.dtype,
        "n_steps": config.n_steps,
        "remat": config.remat,
        "trace_s": trace_s,
        "compile_s": compile_s,
        "run_s": best,
        "runs": runs,
        "peak_rss_MiB": peak,
        "rss_delta_MiB": peak - rss_before,
        "executable_MiB": working / 2**20,
        "value": value.tolist(),
        "finite": bool(np.all(np.isfinite(value))),
    }


def child_gradient_row(spec: dict) -> dict:
    """``gradient_row(**spec)`` in a fresh process (one device)."""
    return run_child(["--gradient-child", json.dumps(spec)], 1, f"gradient row {spec}")


def relative(rows: list[dict]) -> None:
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
