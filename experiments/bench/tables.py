"""The suite's tables as text: one column set per table, a row per line."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import numpy as np

import flexjax as fj

from .settings import label


def _cell(value, spec: str, fmt: str) -> str:
    return format("-" if value is None else fmt.format(value), spec)


def table(columns, rows) -> list[str]:
    """Header, rule and one line per row; ``columns``: (key, label, alignment, format)."""
    head = "  ".join(format(title, spec) for _, title, spec, _ in columns)
    lines = [head, "-" * len(head)]
    for row in rows:
        lines.append("  ".join(_cell(row.get(k), spec, fmt) for k, _, spec, fmt in columns))
    return lines


# Every table's columns: name -> (label, alignment and width, format); the row key is the
# name without its "*". Names with "*": how the batch and core tables label that key.
COLUMNS = {
    # the suite: throughput
    "surface_text": ("surface", "<14", "{}"),
    "method": ("method", "<7", "{}"),
    "integration": ("plant", "<6", "{}"),
    "dtype": ("dtype", "<7", "{}"),
    "batch": ("batch", ">5", "{}"),
    "devices": ("dev", ">3", "{}"),
    "trace_s": ("trace[s]", ">8", "{:.2f}"),
    "compile_s": ("compile[s]", ">10", "{:.2f}"),
    "run_s": ("run[s]", ">7", "{:.3f}"),
    "runs": ("n", ">2", "{}"),
    "sims_per_s": ("sims/s", ">8", "{:.1f}"),
    "steps_per_s": ("steps/s", ">8", "{:.3g}"),
    "peak_rss_MiB": ("RSS[MiB]", ">8", "{:.0f}"),
    "speedup": ("xNumPy", ">6", "{:.1f}"),
    "kernels": ("kern/step", ">9", "{}"),
    "transcendentals": ("transc/step", ">11", "{}"),
    "ns_per_scenario_step": ("ns/(sc*step)", ">12", "{:.0f}"),
    "load_1min": ("load", ">5", "{:.1f}"),
    # gradients
    "mode": ("mode", "<6", "{}"),
    "x_primal": ("x primal", ">8", "{:.2f}"),
    "rss_delta_MiB": ("RSS+[MiB]", ">9", "{:.0f}"),
    "executable_MiB": ("XLA[MiB]", ">8", "{:.0f}"),
    "J": ("J", ">7", "{:.4f}"),
    "grad_norm": ("|dJ|", ">8", "{:.3g}"),
    "rev_vs_fwd": ("rev-fwd", ">8", "{:.1e}"),
    # the NumPy loop
    "history": ("history", ">7", "{}"),
    "n_steps": ("steps", ">6", "{}"),
    "numpy_s": ("best[s]", ">7", "{:.3f}"),
    "samples_text": ("before, after [s]", "<18", "{}"),
    "us": ("us/step", ">7", "{:.1f}"),
    # floors and micro-benchmarks
    "MB_per_step": ("MB/step", ">7", "{:.2f}"),
    "floor_s": ("floor[s]", ">8", "{:.3f}"),
    "fraction": ("floor/run", ">9", "{:.2f}"),
    "gemm_s": ("GEMMs[s]", ">8", "{:.3f}"),
    "gemm_share": ("GEMMs/run", ">9", "{:.2f}"),
    "gemm_GFLOP": ("GFLOP/dev", ">9", "{:.1f}"),
    "gemm_GFLOPps": ("GFLOP/s", ">7", "{:.1f}"),
    "note": ("", "<12", "{}"),
    "pd_run_s": ("PD run[s]", ">9", "{:.3f}"),
    "pd_us_step": ("PD us/step", ">10", "{:.2f}"),
    "pd_us_kernel": ("us/kernel", ">9", "{:.3f}"),
    "empty_scan_s": ("empty scan[s]", ">13", "{:.3f}"),
    "cos_s": ("cos+sqrt[s]", ">11", "{:.3f}"),
    "div_s": ("div[s]", ">7", "{:.3f}"),
    "share": ("(cos+div)/PD", ">12", "{:.2f}"),
    # targets
    "target": ("target", "<44", "{}"),
    "goal": ("goal", "<8", "{}"),
    "measured": ("measured", ">10", "{}"),
    "verdict": ("verdict", "<11", "{}"),
    "row": ("row", "<0", "{}"),
    # the batch and core tables
    "surface": ("surface", "<15", "{}"),
    "trace_s*": ("trace [s]", ">9", "{:.2f}"),
    "compile_s*": ("compile [s]", ">11", "{:.2f}"),
    "run_s*": ("run [s]", ">8", "{:.3f}"),
    "runs*": ("runs", ">4", "{}"),
    "steps_per_s*": ("steps/s", ">9", "{:.3g}"),
    "peak_rss_MiB*": ("peak RSS", ">9", "{:.0f}"),
    "rss_delta_MiB*": ("RSS +", ">6", "{:.0f}"),
    "device_peak_MiB": ("dev peak", ">8", "{:.0f}"),
    "api_s": ("api [s]", ">7", "{:.3f}"),
    "numpy_batch_s": ("NumPy [s]", ">9", "{:.1f}"),
    "speedup*": ("x NumPy", ">7", "{:.1f}"),
    "peer_plain_batch_s": ("Numba plain [s]", ">15", "{:.3f}"),
    "peer_batch_s": ("Numba [s]", ">9", "{:.3f}"),
    "peer_plain_speedup": ("x plain", ">7", "{:.2f}"),
    "peer_speedup": ("x Numba", ">7", "{:.2f}"),
    "dtype*": ("dtype", "<8", "{}"),
    "sims": ("sims/s", ">7", "{:.1f}"),
    "numpy_s*": ("NumPy [s]", ">9", "{:.3f}"),
    "rmse_diff": ("|dRMSE|", ">8", "{:.1e}"),
    # the widths table
    "what": ("what", "<28", "{}"),
    "width": ("width", ">5", "{}"),
    "run_ms": ("run [ms]", ">9", "{:.2f}"),
    "vs_plain": ("x plain", ">7", "{:.2f}"),
    "price_sims": ("price", ">6", "{:.1f}"),
    "peer_ms": ("peer [ms]", ">9", "{:.2f}"),
    "vs_peer": ("peer/fj", ">7", "{:.2f}"),
}


def columns(names: str) -> tuple[tuple[str, str, str, str], ...]:
    """(row key, label, alignment and width, format) of each named column of
    :data:`COLUMNS`."""
    return tuple((name.rstrip("*"), *COLUMNS[name]) for name in names.split())


class Table(NamedTuple):
    """The columns of a table and the view of a row they read (the row itself by default)."""

    columns: tuple
    view: Callable[[dict], dict] = dict

    def header(self) -> str:
        return "\n".join(table(self.columns, []))

    def lines(self, rows) -> list[str]:
        return table(self.columns, [self.view(r) for r in rows])

    def line(self, row: dict) -> str:
        """One row; a failed row's error on the next line."""
        view = self.view(row)
        text = table(self.columns, [view])[-1]
        return text + (f"\n    error: {view['error']}" if "error" in view else "")


def report(text: str, result: dict, path: Path | None) -> None:
    """Print the tables; with ``path``, also write ``result`` there as JSON."""
    print(text)
    if path is not None:
        fj.write_json_atomic(path, result)
        print(f"wrote {path}")


def where(row: dict) -> str:
    """Which throughput row: surface, method, dtype, batch and devices."""
    return (
        f"{row['surface']} {row['method']} {row['dtype']} batch {row['batch']} "
        f"on {row['devices']} device(s)"
    )


def _view(row: dict, marked: str) -> dict:
    """The row with its surface's name; a failed row says ERROR after its ``marked`` field."""
    view = {**row, "surface_text": label(row.get("surface"))}
    if "error" in row:
        view[marked] = f"{row.get(marked)} ERROR"
    return view


def _throughput_view(row: dict) -> dict:
    view = _view(row, "method")
    view.update({k: (row.get("step") or {}).get(k) for k in ("kernels", "transcendentals")})
    if "run_s" in row:
        view["ns_per_scenario_step"] = row["run_s"] / (row["batch"] * row["n_steps"]) * 1e9
    return view


def _gradient_view(row: dict) -> dict:
    view = _view(row, "mode")
    value = row.get("value")
    if value is not None and row.get("mode") == "primal":
        view["J"] = value[0]
    elif value is not None:
        view["grad_norm"] = float(np.linalg.norm(value))
    return view


def _reference_view(row: dict) -> dict:
    return {
        **row,
        "surface_text": label(row["surface"]),
        "us": row["numpy_s"] / row["n_steps"] * 1e6,
        "samples_text": ", ".join(f"{x:.3f}" for x in row["samples"]),
    }


def _floor_view(row: dict) -> dict:
    moved = row.get("bytes_per_step")
    mb = None if moved is None else moved / 1e6
    return {**row, "surface_text": label(row["surface"]), "MB_per_step": mb}


def _target_view(row: dict) -> dict:
    return {**row, "verdict": {True: "met", False: "NOT MET", None: "n/a"}[row["met"]]}


THROUGHPUT = Table(
    columns(
        "surface_text integration method dtype batch devices trace_s compile_s run_s runs "
        "sims_per_s steps_per_s peak_rss_MiB speedup kernels transcendentals "
        "ns_per_scenario_step load_1min"
    ),
    _throughput_view,
)
GRADIENT = Table(
    columns(
        "surface_text method mode batch compile_s run_s runs x_primal executable_MiB "
        "peak_rss_MiB rss_delta_MiB J grad_norm rev_vs_fwd load_1min"
    ),
    _gradient_view,
)
REFERENCE = Table(
    columns("surface_text history n_steps numpy_s samples_text us"),
    _reference_view,
)
FLOOR = Table(
    columns(
        "surface_text method dtype batch devices MB_per_step floor_s run_s fraction "
        "gemm_s gemm_share gemm_GFLOP gemm_GFLOPps note"
    ),
    _floor_view,
)
MICRO = Table(columns("batch pd_run_s pd_us_step pd_us_kernel empty_scan_s cos_s div_s share"))
TARGET = Table(
    columns("target goal measured verdict row"),
    _target_view,
)


def _head(result: dict) -> list[str]:
    m, plan = result["machine"], result["plan"]
    return [
        f"device: {', '.join(m['devices'])} ({m['device_kind']}; jax.devices() of this process; "
        f"'dev' > 1 rows ran with one XLA host device per core); {m['cpu_count']} CPU cores "
        f"({m['cpu']}); jax {m['jax']}; python {m['python']}",
        f"load average (1, 5, 15 min): before {result['load_average_before']}, after "
        f"{result['load_average_after']}; 'load' column: 1-min load when the row started; "
        f"suite wall time {result['wall_s']:.0f} s",
        f"{result['n_steps']} steps per simulation (T = 1 ms); rows in fresh processes: "
        f"{plan['isolate']}; run = best of up to {plan['repeats']} "
        f"(gradients {plan['gradient_repeats']}), fewer once a row has spent "
        f"{plan['max_repeat_s']} s",
    ]


def _throughput(result: dict) -> list[str]:
    lines = [
        "1. Throughput (compile: ahead-of-time .lower().compile(), not in run; dev > 1: the "
        "executable simulate_batch calls, batch sharded over host devices, padded to a "
        "multiple of them; kern/step: fusions, dots, copies, dynamic slices XLA launches per "
        "sample; transc/step: cos, sqrt, exp, sin, power ... ops per sample, each on the batch)",
        *THROUGHPUT.lines(result["throughput"]),
    ]
    errors = [r for r in result["throughput"] if "error" in r]
    return lines + [
        f"    error ({where({**r, 'method': r.get('method')})}): {r['error']}" for r in errors
    ]


def _reference(result: dict) -> list[str]:
    rows = result["reference"]
    return [
        "2. NumPy reference loop (experiments/reference/, float64, one scenario; timed "
        "before and after the throughput rows, best of both, x NumPy = best x batch / run)",
        *(REFERENCE.lines(rows) if rows else ["(not run)"]),
    ]


def _gradient(result: dict) -> list[str]:
    lines = [
        "3. Gradients of J = mean(RMSE + RMSV) over the batch w.r.t. S_p, S_d, mu, k_s, k_st, "
        "L (L_free = L_contact), float64, 1 device (grad: reverse mode, blocks checkpointed; "
        "jacfwd: forward mode, 6 tangents; x primal: time / the primal J of the same batch; "
        "rev-fwd: max |grad - jacfwd| / max |jacfwd|; XLA: the executable's working "
        "memory (temporaries + arguments + outputs, compiled.memory_analysis()); RSS: the "
        "process's peak, which includes the compiler's own memory)",
    ]
    if not result["gradient"]:
        return [*lines, "(not run)"]
    lines += GRADIENT.lines(result["gradient"])
    return lines + [
        f"    error ({r['method']} {r['mode']}): {r['error']}"
        for r in result["gradient"]
        if "error" in r
    ]


def _floors(floors: dict) -> list[str]:
    lines = [
        f"4. Floors. Copy bandwidth {floors['copy_GBps']:.1f} GB/s (NumPy copy of "
        f"{floors['copy_bytes'] // 2**20} MiB, best of 5, bytes read + written / time). GL "
        "exact blocked layout, bytes read per step = [n_ops B (N_h-1) w x devices (slab) + "
        "n_signals b (N_h-1) w (histories)] / B, w = word size; floor = that x steps / "
        "bandwidth; GEMMs: the measured slab products alone (one per block and signal, "
        "batch per device); soe: O(1) words per step (16-sample window + ~40 tail states "
        "per signal), no bandwidth floor",
    ]
    return lines + (FLOOR.lines(floors["gl"]) if floors["gl"] else ["(no GL rows)"])


def _micro(micro: dict | None) -> list[str]:
    if not micro:
        return []
    c = micro["counts"]
    lines = [
        "",
        f"   Step-body micro-benchmarks (float64, {micro['n_steps']} steps, 1 device): an "
        f"empty scan step costs {micro['empty_step_us']:.3f} us; cos+sqrt: {c['cos']} cos "
        f"and {c['sqrt']} sqrt per step, div: {c['divide']} divisions per step (the counts "
        "of the PD step body's HLO), each on the batch vector in one fused scan, minus the "
        "empty scan; PD run: the whole loop without a fractional operator (table 1), "
        "us/kernel: its time per step / its kernels per step",
    ]
    rows = []
    for r in micro["rows"]:
        view = dict(r)
        if r.get("pd_run_s"):
            view["share"] = (r["cos_s"] + r["div_s"]) / r["pd_run_s"]
            view["pd_us_step"] = r["pd_run_s"] / micro["n_steps"] * 1e6
            if r.get("pd_kernels"):
                view["pd_us_kernel"] = view["pd_us_step"] / r["pd_kernels"]
        rows.append(view)
    return lines + ["   " + x for x in MICRO.lines(rows)]


def format_suite(result: dict) -> str:
    """The five tables of a suite result (what :func:`experiments.bench.suite.run_suite`
    returns)."""
    lines = [
        *_head(result),
        "",
        *_throughput(result),
        "",
        *_reference(result),
        "",
        *_gradient(result),
        "",
        *_floors(result["floors"]),
        *_micro(result["floors"].get("micro")),
        "",
        "5. Targets",
        *TARGET.lines(result["targets"]),
    ]
    return "\n".join(lines)
