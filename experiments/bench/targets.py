"""The suite's targets: what was measured against each goal, on which row, met or not."""

from __future__ import annotations

import numpy as np

from .settings import label
from .tables import where

TARGET_RUN_S = 0.1  # PD^mu x 256, full-memory accuracy
TARGET_SPEEDUP = 250.0  # the same, against the NumPy loop
TARGET_PEER = 3.0  # PD x 1,024 against the compiled scalar loop, one scenario per core
TARGET_GRAD_RATIO = 5.0
TARGET_GRAD_BYTES = 1e9
TARGET_COMPILE_S = 10.0
TARGET_CONVERGED = 2.0  # converged (hybrid) plant / paper integration, same batch (aim 1.25)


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
        integration="hybrid",
    )
    place = where(best) if best else "not run (needs pd_mu, batch 256, float64, gl-full/soe)"
    if best and not full_run:
        place += f" ({result['n_steps']} steps, not 10,000: no verdict)"
    run = best["run_s"] if best else None
    speedup = best.get("speedup") if best else None
    out.append(
        _target(
            "PD^mu x 256, float64, full memory: run",
            f"<= {TARGET_RUN_S} s",
            run,
            run is not None and run <= TARGET_RUN_S,
            place,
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
            place,
            full_run,
            "{:.0f}x",
        )
    )
    for integration, what in (
        ("hybrid", "converged plant"),
        ("paper", "paper integration, the peer's own"),
    ):
        peer = _best_row(
            result["throughput"], surface="pd", batch=1024, dtype="float64", integration=integration
        )
        ratio = peer.get("peer_speedup") if peer else None
        place = where(peer) if peer else f"not run (needs pd, batch 1024, float64, {integration})"
        if peer and ratio is None:
            place += " (no compiled peer: install the bench extra)"
        elif peer:
            place += f" (peer: {peer.get('peer_build', 'plain')} build)"
        out.append(
            _target(
                f"PD x 1024, float64, {what}: throughput / fair compiled scalar loop "
                "(one scenario per core)",
                f">= {TARGET_PEER:.0f}x",
                ratio,
                ratio is not None and ratio >= TARGET_PEER,
                place,
                full_run,
                "{:.2f}x",
            )
        )
    grads = [r for r in result["gradient"] if r.get("mode") != "primal" and "x_primal" in r]
    for method in dict.fromkeys(r["method"] for r in grads):
        pick = min((r for r in grads if r["method"] == method), key=lambda r: r["x_primal"])
        place = f"{pick['surface']} {method} {pick['mode']}, batch {pick['batch']}"
        verdict = pick["batch"] == 64 and full_run
        ratio, working = pick["x_primal"], pick.get("executable_MiB")
        name = f"gradient of J, {method}: time / primal"
        goal = f"<= {TARGET_GRAD_RATIO:.0f}x"
        out.append(
            _target(name, goal, ratio, ratio <= TARGET_GRAD_RATIO, place, verdict, "{:.2f}x")
        )
        ok = working is not None and working * 2**20 <= TARGET_GRAD_BYTES
        goal = f"<= {TARGET_GRAD_BYTES / 1e9:.0f} GB"
        where_ = f"{place}; peak RSS {pick['peak_rss_MiB']:.0f} MiB with the compiler's memory"
        out.append(
            _target(
                "  the same: working memory of the executable", goal, working, ok, where_,
                verdict, "{:.0f} MiB",
            )
        )  # fmt: skip
    for paper in [r for r in result["throughput"] if r.get("integration") == "paper"]:
        keys = ("surface", "batch", "dtype", "method", "devices")
        match = {k: paper.get(k) for k in keys}
        hybrid = _best_row(result["throughput"], integration="hybrid", **match)
        ratio = hybrid["run_s"] / paper["run_s"] if hybrid and "run_s" in paper else None
        out.append(
            _target(
                f"converged plant / paper integration, {label(paper['surface'])} x "
                f"{paper['batch']} ({paper.get('method')}, {paper.get('devices')} device(s))",
                f"<= {TARGET_CONVERGED:.0f}x (aim 1.25x)",
                ratio,
                ratio is not None and ratio <= TARGET_CONVERGED,
                "run time of the two rows, same scenarios",
                full_run,
                "{:.2f}x",
            )
        )
    for surface in dict.fromkeys(r["surface"] for r in result["throughput"]):
        rows = [r for r in result["throughput"] if r["surface"] == surface and "compile_s" in r]
        if not rows:
            continue
        total = [r["trace_s"] + r["compile_s"] for r in rows]
        median = float(np.median(total))
        place = f"median of {len(rows)} rows (range {min(total):.1f}-{max(total):.1f} s)"
        out.append(
            _target(
                f"trace + compile, {label(surface)}",
                f"<= {TARGET_COMPILE_S:.0f} s",
                median,
                median <= TARGET_COMPILE_S,
                place,
                True,
                "{:.2f} s",
            )
        )
    for counts in result.get("compiles", []):
        rows = counts["rows"]
        later = sum(r["compiles"] for r in rows[1:])
        sizes = ", ".join(str(r["size"]) for r in rows)
        out.append(
            _target(
                f"compiles of simulate_batch, {label(counts['surface'])}, batches {sizes}",
                "one (none after the first)",
                later,
                rows[0]["compiles"] >= 1 and later == 0,
                f"chunk {counts['chunk']}; first batch {rows[0]['compiles']} compile(s)",
                True,
                "{} after the first",
            )
        )
    return out


def _target(name, goal, value, ok, place, verdict, fmt) -> dict:
    met = None if value is None or not verdict else bool(ok)
    text = "-" if value is None else fmt.format(value)
    return {
        "target": name,
        "goal": goal,
        "value": value,
        "measured": text,
        "met": met,
        "row": place,
    }
