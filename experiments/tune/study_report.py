"""Tables and figures of ``flexjax tune-study`` (from its JSON alone)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

import tuning as tu

from ..style import STYLE, save_figure

FLOOR = 1e-5  # J - J* below this is drawn at it (log axis)
COLORS = {
    "adam": "tab:gray", "guided": "tab:orange", "gradient-cma-es": "tab:red",
    "random": "tab:blue", "cma-es": "tab:green", "quasi-newton": "tab:purple",
}  # fmt: skip


def _summarized(data: dict):
    """(name, entry, summary, J*) of every problem of the study that has its summary."""
    for name, entry in data["problems"].items():
        if entry.get("summary"):
            yield name, entry, entry["summary"], entry["reference_J"]


def format_summary(data: dict) -> str:
    """One block per problem: median J (min-max), regret, regret at equal wall clock."""
    lines = []
    for name, entry, summary, star in _summarized(data):
        lines.append(
            f"\n{name} (d = {entry['dimension']}, budget {entry['budget']['sims']} sims, "
            f"{entry['gradient_mode']} mode; J* = {star:.5f}; equal wall clock "
            f"{summary['equal_wall_s']:.1f} s)"
        )
        lines.append(
            f"  {'method':16s} {'grad':>4s} {'median J':>9s} {'min':>8s} {'max':>8s} "
            f"{'regret':>9s} {'at equal wall':>13s} {'wall s':>7s}"
        )
        for method, row in summary["methods"].items():
            grad = "yes" if entry["methods"][method]["uses_gradient"] else "no"
            at_equal = row["median_tuning_J_at_equal_wall"] - star
            lines.append(
                f"  {method:16s} {grad:>4s} {row['median_J']:9.5f} {row['min_J']:8.5f} "
                f"{row['max_J']:8.5f} {row['regret']:9.5f} {at_equal:13.5f} "
                f"{row['median_wall_s']:7.1f}"
            )
        held = {
            m: [r["held_out"] for r in v["runs"] if "held_out" in r]
            for m, v in entry["methods"].items()
        }
        if any(held.values()):
            lines.append("  held-out (64 scenarios), median over seeds: mean J / worst J")
            for method, rows in held.items():
                if rows:
                    mean = np.median([r["J_mean"] for r in rows])
                    worst = np.median([r["J_worst"] for r in rows])
                    lines.append(f"  {method:16s} {mean:9.4f} / {worst:8.4f}")
    return "\n".join(lines)


def _curves(runs: list, grid: np.ndarray, axis: int) -> np.ndarray:
    """best J of every run on ``grid`` (axis 0: simulations, 1: seconds), (runs, grid); +inf
    before a run's first point (no J yet)."""
    out = np.full((len(runs), grid.size), np.inf)
    for i, run in enumerate(runs):
        trace = np.asarray(run["trace"], float)
        if trace.size == 0:
            continue
        idx = np.searchsorted(trace[:, axis], grid, side="right") - 1
        out[i] = np.where(idx >= 0, trace[np.clip(idx, 0, None), 2], np.inf)
    return out


def plot_problem(entry: dict, name: str, out: Path) -> Path:
    """Best J - J* against wall clock and simulations: median line, min-max band."""
    import matplotlib.pyplot as plt

    star = entry["reference_J"]
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(1, 2, figsize=(7.2, 3.0), sharey=True)
        for method, value in entry["methods"].items():
            runs = value["runs"]
            if not runs:
                continue
            color = COLORS.get(method)
            style = "-" if value["uses_gradient"] else "--"
            for ax, axis, key in ((axes[0], 1, "wall_s"), (axes[1], 0, "sims")):
                end = max(r[key] for r in runs)
                grid = np.linspace(0.0, end, 200)
                regret = np.maximum(_curves(runs, grid, axis) - star, FLOOR)
                # the median over seeds (defined once most seeds have a point: a seed that
                # compiled first starts late), the band over the seeds that have one
                med = np.median(regret, axis=0)
                ok = np.isfinite(med)
                finite = np.where(np.isfinite(regret), regret, np.nan)
                ax.plot(grid[ok], med[ok], style, color=color, label=method)
                ax.fill_between(
                    grid[ok], np.nanmin(finite[:, ok], axis=0), np.nanmax(finite[:, ok], axis=0),
                    color=color, alpha=0.15,
                )  # fmt: skip
        axes[0].set(xlabel="wall clock (s)", ylabel="best J - J*", yscale="log")
        axes[1].set(xlabel="simulations")
        axes[0].set_title(f"{name}, d = {entry['dimension']}", loc="left")
        axes[1].legend(loc="upper right", frameon=False)
        fig.tight_layout()
        return save_figure(fig, out)


def plot_sweep(data: dict, out: Path) -> Path:
    """Regret (median J - J*, min-max over seeds) against d for every method."""
    import matplotlib.pyplot as plt

    entries = [(n, data["problems"][n]) for n in tu.SWEEP if n in data["problems"]]
    entries = [(n, e) for n, e in entries if "reference_J" in e]
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(figsize=(4.2, 3.0))
        methods = sorted({m for _, e in entries for m in e["methods"]})
        for method in methods:
            d, med, lo, hi = [], [], [], []
            for _, e in entries:
                runs = e["methods"].get(method, {}).get("runs", [])
                if not runs:
                    continue
                regret = np.maximum(np.array([r["J"] for r in runs]) - e["reference_J"], FLOOR)
                d.append(e["dimension"])
                med.append(np.median(regret))
                lo.append(regret.min())
                hi.append(regret.max())
            if not d:
                continue
            uses = data["problems"][entries[0][0]]["methods"][method]["uses_gradient"]
            ax.errorbar(
                d, med, yerr=[np.subtract(med, lo), np.subtract(hi, med)], marker="o",
                ls="-" if uses else "--", color=COLORS.get(method), label=method, capsize=2,
            )  # fmt: skip
        ax.set(xscale="log", yscale="log", xlabel="tunables d", ylabel="regret  J - J*")
        ax.set_xticks([6, 12, 24, 48, 96], labels=["6", "12", "24", "48", "96"])
        ax.legend(frameon=False)
        fig.tight_layout()
        return save_figure(fig, out)


def _regime(runs: list) -> str:
    rows = [r["regime"] for r in runs if "regime" in r]
    if not rows:
        return "-"
    stuck = np.median([r["stuck_fraction"] for r in rows])
    changes = np.median([r["mode_changes"] for r in rows])
    volts = np.median([r["V_mean"] for r in rows])
    return f"{stuck:.2f} / {changes:g} / {volts:.3f} V"


def _chatter(row: dict) -> str:
    if "median_chatter_V_per_s" not in row:
        return "-"
    return f"{row['median_chatter_V_per_s']:.2f} ({row['n_chattering']})"


def _baseline(entry: dict) -> str:
    base = entry.get("table_ii")
    if not base:
        return ""
    return f"; Table II: J = {base['J']:.5f}, chatter {base['chatter_V_per_s']:.2f} V/s"


def format_markdown(data: dict) -> str:
    """The summary as Markdown tables (one per problem), for papers and docs."""
    out = []
    for name, entry, summary, star in _summarized(data):
        seeds = max(len(m["runs"]) for m in entry["methods"].values())
        out.append(
            f"**{name}** (d = {entry['dimension']}, {entry['budget']['sims']} simulations, "
            f"{entry['gradient_mode']}-mode gradients, {seeds} seeds; J* = {star:.5f}; equal "
            f"wall clock = {summary['equal_wall_s']:.1f} s{_baseline(entry)})\n"
        )
        held = any("held_out" in r for m in entry["methods"].values() for r in m["runs"])
        head = "| method | gradient | median J (min - max) | regret | regret at equal wall clock "
        head += "| median wall s | max J change, plant step / 2 | controller T / 2 | Lyapunov |"
        head += f" chatter V/s, median (runs > {tu.CHATTER_FLAG:g}x Table II) |"
        head += " t >= 5 s: stuck share / mode changes / V (median) |"
        head += " held-out mean / worst J |" if held else ""
        out.append(head)
        out.append("|" + "---|" * (12 if held else 11))
        for method, row in summary["methods"].items():
            runs = entry["methods"][method]["runs"]
            checks = [r["step_check"] for r in runs if "step_check" in r]
            steps = [c["max_rel_change"] for c in checks]
            periods = [c["controller"]["rel_change"] for c in checks if "controller" in c]
            lyap = [r.get("lyapunov") for r in runs if "lyapunov" in r]
            cells = [
                method,
                "yes" if entry["methods"][method]["uses_gradient"] else "no",
                f"{row['median_J']:.5f} ({row['min_J']:.5f} - {row['max_J']:.5f})",
                f"{row['regret']:.5f}",
                f"{row['median_tuning_J_at_equal_wall'] - star:.5f}",
                f"{row['median_wall_s']:.1f}",
                f"{max(steps):.1e}" if steps else "-",
                f"{max(periods):.2%}" if periods else "-",
                ("all pass" if all(lyap) else "FAIL") if lyap else "-",
                _chatter(row),
                _regime(runs),
            ]
            if held:
                rows = [r["held_out"] for r in runs if "held_out" in r]
                mean = np.median([r["J_mean"] for r in rows])
                worst = np.median([r["J_worst"] for r in rows])
                cells.append(f"{mean:.4f} / {worst:.4f}")
            out.append("| " + " | ".join(cells) + " |")
        out.append("")
    return "\n".join(out)
