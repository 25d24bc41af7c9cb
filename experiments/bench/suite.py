"""One run of the suite: the throughput rows with the NumPy loop timed before and after
them, the gradient rows, the floors and the targets."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

from ..common import enable_x64
from .batch import Row, add_speedup, bench_row, child_row, reference_time
from .compiles import compile_counts
from .floors import floors
from .gradient import child_gradient_row, gradient_row, relative
from .machine import load_average, machine, quiet
from .plan import Plan
from .settings import bench_config, parse_method
from .tables import GRADIENT, THROUGHPUT
from .targets import targets


def _error(exc: Exception) -> str:
    return " ".join(str(exc).split())[-400:]


def _load_1min() -> float | None:
    load = load_average()
    return load[0] if load else None


def _throughput_row(spec: tuple, plan: Plan) -> dict:
    surface, size, dtype, method, devices, integration = spec
    fractional, history = parse_method("gl-full" if method == "-" else method)
    config = Row(surface, size, dtype, history, fractional, plan.horizon, devices, integration)
    load = _load_1min()
    try:
        row_of = child_row if plan.isolate or devices > 1 else bench_row
        row = row_of(config, plan.repeats, plan.max_repeat_s)
    except (RuntimeError, ValueError) as exc:
        row = {"surface": surface, "batch": size, "dtype": dtype, "devices": devices}
        row["integration"] = integration
        row["error"] = _error(exc)
    row["method"] = method
    row["load_1min"] = load
    return row


def _gradient_row(spec: dict, plan: Plan) -> dict:
    args = dict(
        spec, repeats=plan.gradient_repeats, max_repeat_s=plan.max_repeat_s, horizon=plan.horizon
    )
    load = _load_1min()
    try:
        row = child_gradient_row(args) if plan.isolate else gradient_row(**args)
    except (RuntimeError, ValueError) as exc:
        row = {**spec, "error": _error(exc)}
    row["load_1min"] = load
    return row


def _references(specs: list[tuple], n_steps: int) -> tuple[list[tuple], list[dict]]:
    """The (surface, history) pairs the throughput rows compare with, and their records."""
    pairs = []
    for surface, _, _, method, _, _ in specs:
        history = None if method == "-" else parse_method(method)[1]
        history = None if history is None else min(history, n_steps + 1)
        if (surface, history) not in pairs:
            pairs.append((surface, history))
    records = [
        {"surface": s, "history": "full" if h is None else h, "n_steps": n_steps, "samples": []}
        for s, h in pairs
    ]
    return pairs, records


def run_suite(plan: Plan, log: Callable[[str], None] = quiet) -> dict:
    """Every table's rows, the floors and the targets (what ``--json`` writes)."""
    enable_x64()
    load_before = load_average()
    started = time.perf_counter()
    n_steps = bench_config("pd_mu", horizon=plan.horizon).n_steps

    specs = plan.throughput_specs()
    pairs, reference = _references(specs, n_steps)

    def time_references(when: str) -> None:
        if plan.reference_repeats < 1:
            return
        for ref, (surface, history) in zip(reference, pairs):
            seconds = reference_time(
                surface, history=history, n_steps=n_steps, repeats=plan.reference_repeats
            )
            ref["samples"].append(seconds)
            ref["numpy_s"], ref["runs"] = min(ref["samples"]), len(ref["samples"])
            log(f"NumPy {surface} history {ref['history']} ({when}): {seconds:.3f} s")

    def speedup(row: dict) -> None:
        history = "full" if row["method"] in ("-", "soe") else row.get("history")
        ref = next(
            (r for r in reference if (r["surface"], r["history"]) == (row["surface"], history)),
            None,
        )
        if "error" not in row and ref is not None and "numpy_s" in ref:
            add_speedup(row, ref["numpy_s"])

    time_references("before the rows")
    log(THROUGHPUT.header())
    throughput = []
    for spec in specs:
        row = _throughput_row(spec, plan)
        speedup(row)
        throughput.append(row)
        log(THROUGHPUT.line(row))
    time_references("after the rows")  # the best of both: less bias from a changing load
    for row in throughput:
        speedup(row)
    reference = [r for r in reference if "numpy_s" in r]

    gradient = []
    if plan.gradient_specs():
        log(GRADIENT.header())
    for spec in plan.gradient_specs():
        row = _gradient_row(spec, plan)
        gradient.append(row)
        relative(gradient)
        log(GRADIENT.line(row))

    compiles = [compile_counts(surface) for surface in plan.compile_surfaces]
    for counts in compiles:
        log(
            f"simulate_batch compiles, {counts['surface']}, chunk {counts['chunk']}: "
            + ", ".join(f"{r['size']}: {r['compiles']}" for r in counts["rows"])
        )
    floor_rows = floors(throughput, n_steps, horizon=plan.horizon, micro=plan.micro)
    result = {
        "machine": machine(),
        "load_average_before": load_before,
        "load_average_after": load_average(),
        "wall_s": time.perf_counter() - started,
        "n_steps": n_steps,
        "plan": dataclasses.asdict(plan),
        "throughput": throughput,
        "reference": reference,
        "gradient": gradient,
        "floors": floor_rows,
        "compiles": compiles,
    }
    result["targets"] = targets(result)
    return result
