"""Benchmark of batch throughput (``python -m experiments.bench batch``).

For each surface (PD^mu, PI^lambda D^mu by default) and batch size (1, 16, 64, 256, 1024),
one batch of that many 10 s scenarios (float64, full Grunwald-Letnikov memory, metrics
only: the history is the GL history, not a stored series), the scenarios drawn as in
``flexjax robustness`` (k_e, v_e, m, v, Gamma_c), compiled by ``flexjax.compile_batch``
(the executable ``flexjax.simulate_vmap`` and ``flexjax.simulate_batch`` run):

* trace: wall time of lowering it; compile: wall time of ``.compile()`` (ahead of time,
  as the core rows), so neither is in the run time;
* run: best of up to ``--repeats`` calls of the compiled executable, each ended by
  ``block_until_ready`` (fewer repeats once a row has spent ``--max-repeat-s``);
* sims/s = batch / run, steps/s = batch x 10,000 / run;
* memory: each row runs in a fresh process; peak RSS is that process's ``ru_maxrss``
  (JAX import, compile and run), RSS delta is the peak minus the high-water mark just
  before lowering; on an accelerator also the device's ``peak_bytes_in_use``;
* NumPy: ONE run of the float64 reference loop (``experiments/reference/``, same surface)
  timed once and multiplied by the batch size (the reference has no batch axis);
* Numba: the compiled scalar peer (``experiments/bench/numba_loop.py``, exact GL, float64,
  the paper's integration of (5)) on the same scenarios, one per core (``prange``), best of 2
  after a warm-up call, in both builds: the plain reading of the model (``Numba plain``) and
  the specialised one that leaves out the g = alpha = 0 terms as flexjax's scan does and
  computes the per-run constants once (``Numba``, the fair peer); where the whole batch
  would take more than ~10 s it runs on a part and is scaled to the batch
  (``peer_scenarios``); x Numba = its time / run. Skipped without ``numba`` or for float32.

``--dtype``, ``--history``, ``--fractional``, ``--horizon`` and ``--devices`` change the
configuration of every row; ``--devices N`` (N > 1) runs each row in a process with N XLA
host devices, the batch sharded over them (padded to a multiple of N as
``simulate_batch`` pads its chunks), plus one end-to-end ``simulate_batch`` call
(``api [s]``). The suite (``python -m experiments.bench``) builds on these rows.

Run::

    python -m experiments.bench batch [--sizes 1 16 64] [--json results/bench_batch.json]
"""

from __future__ import annotations

import argparse
import functools
import json
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import NamedTuple

import jax
import numpy as np

import flexjax as fj

from ..common import enable_x64
from ..options import add_horizon, count, history, positive
from ..reference import simulate_reference
from ..robustness import default_ranges
from .hlo import step_body_stats
from .machine import (
    best_of,
    device_peak_mib,
    load_average,
    log,
    machine,
    maxrss_mib,
    quiet,
    run_child,
)
from .settings import DTYPE, FRACTIONAL_SURFACES, bench_config, label
from .tables import Table, columns, report

SIZES = (1, 16, 64, 256, 1024)
METHOD = (
    "trace = jax.jit(simulate_vmap).lower(batch) wall time; compile = .compile() wall time "
    "(ahead of time); run = best of up to N calls of the compiled executable with "
    "block_until_ready; memory: peak RSS (ru_maxrss) of a fresh process per row and its "
    "growth from just before lowering; device peak_bytes_in_use where the device reports "
    "it; NumPy = one run of experiments/reference/ (float64) x batch size"
)


class Row(NamedTuple):
    """One throughput row: ``size`` scenarios of a surface in one configuration."""

    surface: str
    size: int
    dtype: str = DTYPE
    history: int | None = None  # GL history in samples; None: full memory
    fractional: str = "gl"  # Config.fractional
    horizon: float | None = None  # simulated time in s; None: the paper's 10 s
    devices: int = 1  # XLA host devices the batch is sharded over
    integration: str = "hybrid"  # Config.integration of the plant

    def config(self) -> fj.Config:
        return bench_config(
            self.surface,
            dtype=self.dtype,
            history=self.history,
            fractional=self.fractional,
            horizon=self.horizon,
            integration=self.integration,
        )


def bench_row(row: Row, repeats: int, max_repeat_s: float) -> dict:
    """Trace, compile and run one batch of ``row.size`` scenarios (in this process).

    The executable is the one ``flexjax.simulate_batch`` calls with ``chunk_size = size``
    (padded to a multiple of the devices, the batch axis sharded over them).
    """
    enable_x64()
    size, devices = row.size, row.devices
    params = fj.preset("paper")
    batch = fj.sample(params, default_ranges(params), size, seed=0)
    host = jax.tree.map(lambda x: np.asarray(x, row.dtype), batch.params)
    config = row.config()
    local = jax.local_devices()
    if len(local) < devices:
        raise ValueError(
            f"{devices} devices asked for, {len(local)} present; allowed: run with "
            f"XLA_FLAGS=--xla_force_host_platform_device_count={devices} (as child_row does)"
        )
    rss_before = maxrss_mib()
    program = fj.compile_batch(host, config, chunk_size=size, devices=local[:devices])
    args = program.place(host)
    args = jax.device_put(args) if devices == 1 else args
    best, runs, out = best_of(lambda: program(args), repeats, max_repeat_s)
    status = np.asarray(out.metrics.status)[:size]
    api_s = None
    if devices > 1:  # the public path: one end-to-end call (shard, run, fetch)
        t0 = time.perf_counter()
        fj.simulate_batch(host, config, chunk_size=size, devices=local[:devices])
        api_s = time.perf_counter() - t0
    peak = maxrss_mib()
    peer = peer_time(batch.params, config, size) if row.dtype == "float64" else {}
    return {
        "surface": row.surface,
        "batch": size,
        "dtype": row.dtype,
        "history": "full" if config.history_length is None else config.history_length,
        "fractional": row.fractional,
        "integration": row.integration,
        "devices": devices,
        "padded_batch": program.chunk_size,
        "n_steps": config.n_steps,
        "trace_s": program.trace_s,
        "compile_s": program.compile_s,
        "run_s": best,
        "runs": runs,
        "api_s": api_s,
        "sims_per_s": size / best,
        "steps_per_s": size * config.n_steps / best,
        "peak_rss_MiB": peak,
        "rss_delta_MiB": peak - rss_before,
        "device_peak_MiB": device_peak_mib(),
        "n_diverged": int(np.sum(status == fj.DIVERGED)),
        "rmse_mean": float(np.mean(np.asarray(out.metrics.rmse)[:size])),
        "step": step_body_stats(program.compiled.as_text()),
        "device_list": [str(d) for d in local[:devices]],
        **peer,
        **({"peer_speedup": peer["peer_batch_s"] / best} if peer else {}),
        **({"peer_plain_speedup": peer["peer_plain_batch_s"] / best} if peer else {}),
    }


PEER_BUDGET_S = 10.0  # the peer runs on a part of a batch that would take longer


def peer_time(params: fj.Params, config: fj.Config, size: int) -> dict:
    """The compiled scalar peer on the row's scenarios, both builds (numba_loop's doc): its
    time for the whole batch (one scenario per core), the scenarios it ran, its cores; {}
    without numba. ``peer_batch_s`` is the specialised build's (the fair peer: it leaves out
    the g = alpha = 0 terms flexjax's scan leaves out), ``peer_plain_batch_s`` the plain
    reading's; where g or alpha is not zero, both are the plain build's."""
    try:
        from . import numba_loop
    except ImportError:  # pragma: no cover - numba is in the bench and test extras
        return {}
    try:
        import numba
    except ImportError:  # pragma: no cover
        return {}
    vectors = numba_loop.pack_batch(params, size)
    kwargs = dict(
        observer=config.observer,
        n_steps=config.n_steps,
        dt=config.dt,
        history_length=config.history_length,
        windows=(config.t_c, config.t_p, config.t_steady),
    )
    try:
        numba_loop.check_known_zero(vectors)
        builds = {"plain": False, "specialised": True}
    except ValueError:
        builds = {"plain": False}
    cores = numba.get_num_threads()
    out = {"peer_cores": cores}
    for name, specialised in builds.items():
        out.update(_peer_build(numba_loop, vectors, config.surface, specialised, kwargs, name))
    fair = "specialised" if "specialised" in builds else "plain"
    out["peer_batch_s"] = out[f"peer_{fair}_batch_s"]
    out["peer_scenarios"] = out[f"peer_{fair}_scenarios"]
    out["peer_build"] = fair
    return out


def _peer_build(numba_loop, vectors, surface, specialised, kwargs, name) -> dict:
    """One build of the peer on ``vectors``: its time for all of them (one per core), scaled
    from a part where the whole would take more than ``PEER_BUDGET_S``."""
    import numba

    size, cores = len(vectors), numba.get_num_threads()
    run = functools.partial(
        numba_loop.simulate_metrics, surface=surface, specialised=specialised, **kwargs
    )
    run(vectors[:1])  # compile, warm up
    t_one, _, _ = best_of(lambda: run(vectors[:1], parallel=False), 1)
    n = size if t_one * size / cores <= PEER_BUDGET_S else max(cores, int(PEER_BUDGET_S / t_one))
    n = min(n, size)
    best, _, _ = best_of(lambda: run(vectors[:n]), 2)
    return {f"peer_{name}_batch_s": best * size / n, f"peer_{name}_scenarios": n}


def child_row(row: Row, repeats: int, max_repeat_s: float) -> dict:
    """``bench_row`` in a fresh Python process (a clean peak RSS) with ``row.devices`` XLA
    host devices."""
    args = [
        "batch", "--child", row.surface, str(row.size),
        "--repeats", str(repeats), "--max-repeat-s", str(max_repeat_s),
        "--dtype", row.dtype, "--history", "full" if row.history is None else str(row.history),
        "--fractional", row.fractional, "--devices", str(row.devices),
        "--integration", row.integration,
    ]  # fmt: skip
    if row.horizon is not None:
        args += ["--horizon", repr(float(row.horizon))]
    return run_child(args, row.devices, f"bench row {row.surface} x {row.size}")


def reference_time(
    surface: str, *, history: int | None = None, n_steps: int | None = None, repeats: int = 1
) -> float:
    """Best wall time of ``repeats`` runs of the NumPy reference (float64; full memory by
    default; ``n_steps`` steps, default the paper's 10,000)."""
    pdict = fj.params_to_dict(fj.preset("paper"))
    extra = {} if n_steps is None else {"n_steps": n_steps}
    run_s, _, _ = best_of(
        lambda: simulate_reference(pdict, surface, history_length=history, **extra),
        max(repeats, 1),
    )
    return run_s


def add_speedup(row: dict, numpy_s: float) -> None:
    """The NumPy loop's time for the row's batch (one run x batch) and x NumPy."""
    row["numpy_batch_s"] = numpy_s * row["batch"]
    row["speedup"] = row["numpy_batch_s"] / row["run_s"]


def run_bench(
    *,
    sizes: Sequence[int] = SIZES,
    surfaces: Sequence[str] = FRACTIONAL_SURFACES,
    repeats: int = 3,
    max_repeat_s: float = 30.0,
    isolate: bool = True,
    reference: bool = True,
    dtype: str = DTYPE,
    history: int | None = None,
    fractional: str = "gl",
    horizon: float | None = None,
    devices: int = 1,
    integration: str = "hybrid",
    log: Callable[[str], None] = quiet,
) -> dict:
    """All rows and the machine they ran on."""
    enable_x64()
    load = load_average()
    log(TABLE.header())
    first = Row(surfaces[0], 1, dtype, history, fractional, horizon, devices, integration)
    n_steps = first.config().n_steps
    rows = []
    for surface in surfaces:
        numpy_s = reference_time(surface, history=history, n_steps=n_steps) if reference else None
        for size in sizes:
            row_of = child_row if isolate else bench_row
            row = row_of(first._replace(surface=surface, size=size), repeats, max_repeat_s)
            if numpy_s is not None:
                row["numpy_one_s"] = numpy_s
                add_speedup(row, numpy_s)
            rows.append(row)
            log(TABLE.line(row))
    return {
        **machine(),
        "load_average": load,
        "dtype": dtype,
        "history": "full" if history is None else history,
        "fractional": fractional,
        "integration": integration,
        "row_devices": devices,
        "samples": n_steps + 1,
        "isolated_processes": isolate,
        "repeats": repeats,
        "max_repeat_s": max_repeat_s,
        "method": METHOD,
        "rows": rows,
    }


def _view(row: dict) -> dict:
    return {**row, "surface": label(row["surface"])}


TABLE = Table(
    columns(
        "surface integration batch trace_s* compile_s* run_s* runs* sims_per_s steps_per_s* "
        "peak_rss_MiB* rss_delta_MiB* device_peak_MiB api_s numpy_batch_s speedup* "
        "peer_plain_batch_s peer_batch_s peer_plain_speedup peer_speedup"
    ),
    _view,
)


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
            *TABLE.lines(result["rows"]),
        ]
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--sizes", type=count(1), nargs="+", default=list(SIZES))
    parser.add_argument("--surfaces", nargs="+", default=list(FRACTIONAL_SURFACES))
    parser.add_argument("--repeats", type=count(1), default=3, help="runs per row (best)")
    parser.add_argument(
        "--max-repeat-s", type=positive, default=30.0,
        help="stop repeating a row once its runs have taken this long (default: 30 s)",
    )  # fmt: skip
    parser.add_argument(
        "--no-isolate", action="store_true", help="run the rows in this process (no clean RSS)"
    )
    parser.add_argument("--no-reference", action="store_true", help="skip the NumPy reference")
    parser.add_argument("--json", type=Path, metavar="PATH", help="also write the rows as JSON")
    parser.add_argument("--dtype", choices=["float64", "float32"], default=DTYPE)
    parser.add_argument(
        "--history", type=history, default=None, metavar="N|full",
        help="GL history in samples, or 'full' (default)",
    )  # fmt: skip
    parser.add_argument("--fractional", choices=["gl", "soe", "oustaloup"], default="gl")
    parser.add_argument(
        "--integration", choices=["hybrid", "paper"], default="hybrid",
        help="plant integration of every row (default: hybrid, the converged plant)",
    )  # fmt: skip
    add_horizon(parser)
    parser.add_argument(
        "--devices", type=count(1), default=1,
        help="XLA host devices per row (> 1: rows sharded as simulate_batch does)",
    )  # fmt: skip
    parser.add_argument("--child", nargs=2, metavar=("SURFACE", "SIZE"), help=argparse.SUPPRESS)


def run(args: argparse.Namespace) -> int:
    options = {name: getattr(args, name) for name in Row._fields[2:]}  # dtype ... integration
    if args.child:
        row = Row(args.child[0], int(args.child[1]), **options)
        print(json.dumps(bench_row(row, args.repeats, args.max_repeat_s)))
        return 0
    if args.devices > 1 and args.no_isolate:
        raise ValueError("--devices > 1 needs isolated rows (no --no-isolate)")
    for surface in args.surfaces:
        if surface not in fj.SURFACES:
            raise ValueError(f"surface {surface!r}; allowed: {fj.SURFACES}")
    enable_x64()
    log(f"devices: {jax.devices()}")
    result = run_bench(
        sizes=args.sizes,
        surfaces=args.surfaces,
        repeats=args.repeats,
        max_repeat_s=args.max_repeat_s,
        isolate=not args.no_isolate,
        reference=not args.no_reference,
        **options,
        log=log,
    )
    report(format_bench(result), result, args.json)
    return 0
