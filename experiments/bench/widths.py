"""The widths users wait at (``flexjax bench widths``): one table by width.

For each width W (default 1, 16, 48, 1,024), in one process, float64, one device:

* ``simulation``: W 10 s PD^mu runs (SOE, the converged plant), W payloads batched
  (``simulate`` at W = 1, ``simulate_vmap`` above);
* ``population``: the tuner's population of W gain sets on the nominal scenario
  (``tuning.Objective(...).jitted.population``, d = 6), and the same W gain sets as a plain
  ``simulate_vmap`` (what a member costs beside a scenario of a plain batch);
* ``gradient``: the tuner's forward-mode gradient (d = 6) at W points in one call
  (``jitted.gradients``; W = 1: ``value_and_grad``) and its price, the gradient's time over
  one simulation's at the same width; the reverse-mode gradient of the scheduled problem
  (d = 48) at W = 1;
* ``peer``: W PD runs of flexjax beside the fair compiled peer
  (``experiments/bench/numba_loop.py``, specialised, ``prange`` over the cores) in the same run.

Compile and run are timed apart (``.lower()`` + ``.compile()`` ahead of time; run = best of
``--repeats`` calls of the compiled executable with ``block_until_ready``). Run::

    python -m experiments.bench widths [--widths 1 16 48 1024] [--json PATH]
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import flexjax as fj
import tuning as tu

from ..common import enable_x64
from ..options import count
from .batch import peer_time
from .machine import best_of, compile_ahead, load_average, log, machine
from .tables import Table, columns, report

WIDTHS = (1, 16, 48, 1024)
GRADIENT_WIDTHS = (1, 16, 48)  # gradients in one call at these widths (1,024: minutes)
SPREAD = 0.05  # gain sets: Table II's z plus normal noise of this size (seeded)


def _cpu() -> dict:
    model, flags = fj.cpu_info()
    return {"cpu_model": model, "avx512": "avx512f" in flags, "avx2": "avx2" in flags}


def _time(fn, args, repeats):
    compiled, trace_s, compile_s = compile_ahead(fn, *args)
    run_s, _, out = best_of(lambda: compiled(*args), repeats)
    return {"trace_s": trace_s, "compile_s": compile_s, "run_s": run_s}, out


def _payloads(base: fj.Params, width: int) -> fj.Params:
    m = float(base.plant.m) * (1.0 + 0.1 * np.linspace(-1.0, 1.0, width))
    return base.replace(plant=base.plant.replace(m=m))


def _simulation(surface: str, width: int, repeats: int) -> dict:
    base = fj.preset("paper")
    config = fj.Config(surface=surface, fractional="soe")
    if width == 1:
        zeros = fj.known_zeros(base)
        fn = jax.jit(lambda p: fj.simulate(fj.pin_zeros(p, zeros), config.primal(), series=False))
        timing, _ = _time(fn, (base,), repeats)
    else:
        params = _payloads(base, width)
        zeros = fj.known_zeros(params)
        fn = jax.jit(lambda p: fj.simulate_vmap(fj.pin_zeros(p, zeros), config.primal()))
        timing, _ = _time(fn, (params,), repeats)
    return {"what": f"simulation {surface}", "width": width, **timing}


def _gain_sets(objective: tu.Objective, width: int) -> np.ndarray:
    z0 = objective.space.from_params(fj.preset("paper"))
    rng = np.random.default_rng(width)
    return z0 + SPREAD * rng.standard_normal((width, z0.size))


def _population(width: int, repeats: int) -> list[dict]:
    objective = tu.problem("nominal_pd_mu").objective
    Z = jnp.asarray(_gain_sets(objective, width))
    shared, zeros = objective.jitted.shared, objective.jitted.zeros
    fn = jax.jit(lambda Z, p: shared.population(Z, p, zeros=zeros))
    timing, _ = _time(fn, (Z, objective.params), repeats)
    rows = [{"what": "population (objective)", "width": width, **timing}]
    tuned = objective.space.apply(Z, objective.params)
    config = objective.primal_config
    plain = jax.jit(lambda p: fj.simulate_vmap(fj.pin_zeros(p, zeros), config).metrics)
    timing, _ = _time(plain, (tuned,), repeats)
    rows.append({"what": "same gains (simulate_vmap)", "width": width, **timing})
    rows[0]["vs_plain"] = rows[0]["run_s"] / rows[1]["run_s"]
    return rows


def _gradient(width: int, repeats: int, sim_s: float | None) -> dict:
    objective = tu.problem("nominal_pd_mu").objective
    shared, zeros = objective.jitted.shared, objective.jitted.zeros
    Z = jnp.asarray(_gain_sets(objective, width))
    if width == 1:
        fn = jax.jit(lambda z, p: shared.value_and_grad(z, p, zeros=zeros)[:2])
        timing, _ = _time(fn, (Z[0], objective.params), repeats)
    else:
        fn = jax.jit(lambda Z, p: shared.gradients(Z, p, zeros=zeros))
        timing, _ = _time(fn, (Z, objective.params), repeats)
    row = {"what": f"gradient forward d={objective.space.dim}", "width": width, **timing}
    if sim_s:
        row["price_sims"] = timing["run_s"] / sim_s
    return row


def _reverse(repeats: int) -> dict:
    prob = tu.problem("scheduled_pd_mu")
    objective = prob.objective.replace(mode="reverse")
    shared, zeros = objective.jitted.shared, objective.jitted.zeros
    z = jnp.asarray(prob.z0)
    grad = jax.jit(lambda z, p: shared.value_and_grad(z, p, zeros=zeros)[:2])
    value = jax.jit(lambda z, p: shared.value(z, p, zeros=zeros)[0])
    timing, _ = _time(grad, (z, objective.params), repeats)
    primal, _ = _time(value, (z, objective.params), repeats)
    row = {"what": f"gradient reverse d={objective.space.dim}", "width": 1, **timing}
    row["price_sims"] = timing["run_s"] / primal["run_s"]
    return row


def _peer(width: int, repeats: int) -> dict:
    base = fj.preset("paper")
    params = _payloads(base, width)
    config = fj.Config(surface="pd")
    if width == 1:
        primal = config.primal()
        fn = jax.jit(lambda p: fj.simulate(fj.pin_zeros(p, ("g", "alpha")), primal, series=False))
        timing, _ = _time(fn, (base,), repeats)
    else:
        fn = jax.jit(lambda p: fj.simulate_vmap(fj.pin_zeros(p, ("g", "alpha")), config.primal()))
        timing, _ = _time(fn, (params,), repeats)
    row = {"what": "PD (flexjax)", "width": width, **timing}
    peer = peer_time(params, config, width)
    if peer:
        row["peer_s"] = peer["peer_batch_s"]
        row["vs_peer"] = peer["peer_batch_s"] / timing["run_s"]
        row["peer_cores"] = peer["peer_cores"]
    return row


def run_widths(widths, repeats: int, log=log) -> dict:
    """Every row of the table (module doc) and the machine."""
    rows = []
    for width in widths:
        sim = _simulation("pd_mu", width, repeats)
        rows.append(sim)
        log(f"widths: {sim}")
        rows.extend(_population(width, repeats))
        if width in GRADIENT_WIDTHS:
            rows.append(_gradient(width, repeats, sim["run_s"]))
        rows.append(_peer(width, repeats))
        log(f"widths: width {width} done")
    rows.append(_reverse(repeats))
    return {
        **machine(),
        **_cpu(),
        "dtype": "float64",
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "load_average": load_average(),
        "compilation_cache": bool(jax.config.jax_enable_compilation_cache),
        "repeats": repeats,
        "rows": rows,
    }


def _view(row: dict) -> dict:
    ms = {"run_ms": row["run_s"] * 1e3}
    if "peer_s" in row:
        ms["peer_ms"] = row["peer_s"] * 1e3
    return {**row, **ms}


TABLE = Table(
    columns("what width trace_s* compile_s* run_ms vs_plain price_sims peer_ms vs_peer"), _view
)


def format_widths(result: dict) -> str:
    return "\n".join(
        [
            f"{result['cpu_model']} ({result['cpu_count']} cores, AVX-512 "
            f"{'yes' if result['avx512'] else 'no'}); {result['platform']}, one device; jax "
            f"{result['jax']}, Python {result['python']}; float64; 10 s at T = 1 ms; run = "
            f"best of {result['repeats']}; load average before {result['load_average']}; "
            f"persistent compilation cache {'on' if result['compilation_cache'] else 'off'}",
            "vs_plain: the tuner's population / the same gain sets as simulate_vmap; "
            "price_sims: gradient / one simulation at the same width; vs_peer: the compiled "
            "peer's time / flexjax's (> 1: flexjax faster)",
            *TABLE.lines(result["rows"]),
        ]
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--widths", type=count(1), nargs="+", default=list(WIDTHS))
    parser.add_argument("--repeats", type=count(1), default=5, help="runs per row (best)")
    parser.add_argument("--json", type=Path, metavar="PATH", help="also write the rows as JSON")


def run(args: argparse.Namespace) -> int:
    enable_x64()
    # compile times are XLA's, not a load from the persistent cache
    jax.config.update("jax_enable_compilation_cache", False)
    config = fj.Config(surface="pd_mu", fractional="soe")
    for width in args.widths:  # a width that would not fit is refused before any run
        tangents = 7 if width in GRADIENT_WIDTHS else 1  # d = 6 forward-mode tangents
        fj.check_memory(config, width * tangents, what=f"--widths {width}", batched_gains=True,
                        hints=("a smaller width",))  # fmt: skip
    result = run_widths(args.widths, args.repeats)
    report(format_widths(result), result, args.json)
    return 0
