"""Fig. 11 of the paper (section 6.4): payload m and viscous friction v of the true plant.

m and v each at -25 %, 0 and +25 % of the nominal value, all nine combinations (the
controller's nominal model stays at the preset), PD^mu SMC with the observer: (a) tip angle
against theta_d, (b) deviation of the tip angle from the nominal run in free motion
(t <= t_c = 3 s) with its maximum marked (the paper quotes 0.9 deg at m_max, v_min),
(c) contact force, (d) control voltage. Writes the PNG (its data as NPZ beside it) and a
JSON (``max_free_deviation_deg`` and one row per scenario) from one
``flexjax.simulate_batch``; prints a verdict per claim. Run
``flexjax fig11 [--out PATH] [--json PATH] [--surface S]``.
"""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Sequence
from pathlib import Path

import numpy as np

import flexjax as fj

from .. import sweep as sw
from ..common import RESULTS_DIR, scenario
from ..plotting import Panel
from ..style import RAD2DEG
from . import figures

FIGURE = "Fig. 11"
NAMES = ("m", "v")
SPREAD = 0.25  # relative: m_n +- 25 %, v_n +- 25 %
LEVELS = (-1.0, 0.0, 1.0)  # multiples of SPREAD (0: the nominal value, must be present)
DEFAULT_OUT = RESULTS_DIR / "fig11.png"
PAPER_DEVIATION_DEG = 0.9  # section 6.4, at m_max and v_min
DEVIATION_TOL = 0.25  # relative: "holds" if within 25 % of the paper's value
ROW_KEYS = (*NAMES, *sw.ROW_KEYS, "free_deviation_deg")

PANELS = (
    Panel("theta_t", "(a) Tip angle", r"$\theta_t$ [deg]", scale=RAD2DEG, reference="theta_d"),
    Panel(
        "deviation",
        "(b) Deviation from nominal, free motion",
        r"$\theta_t - \theta_{t,\mathrm{nom}}$ [deg]",
        scale=RAD2DEG,
        reference="zero",
    ),  # fmt: skip
    Panel("F_e", "(c) Contact force", r"$F_e$ [N]", reference="F_d"),
    Panel("u", "(d) Control voltage", r"$u$ [V]"),
)

# m: colour (Okabe-Ito blue, black, vermillion for -, 0, +); v: line style.
M_COLORS = {-1: "#0072B2", 0: "#000000", 1: "#D55E00"}
V_STYLES = {-1: "--", 0: "-", 1: (0, (1.2, 1.2))}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    figures.add_figure_options(parser, "fig11")
    parser.add_argument(
        "--spread", type=float, default=SPREAD, metavar="R",
        help=f"relative spread of m and v around the nominal values (default: {SPREAD:g})",
    )  # fmt: skip


def run(args: argparse.Namespace) -> int | None:
    return figures.run_figure(args, run_fig11, spread=args.spread)


def level_values(params: fj.Params, name: str, spread: float, levels: Sequence[float]):
    """The values nominal * (1 + level * spread), the extremes via ``fj.relative_range``."""
    low, high = fj.relative_range(params, name, -spread, spread)
    nominal = sw.preset_value(params, name)
    return [low if lv == -1 else high if lv == 1 else nominal * (1 + lv * spread) for lv in levels]


def _level_text(symbol: str, level: float, spread: float) -> str:
    if level == 0:
        return f"{symbol}$_n$"
    return f"{symbol}$_n$ {'+' if level > 0 else '−'} {abs(level) * spread * 100:g} %"


def run_fig11(
    levels: Sequence[float] = LEVELS,
    *,
    spread: float = SPREAD,
    out: str | Path = DEFAULT_OUT,
    json_path: str | Path | None = None,
    dtype: str = "float64",
    params: fj.Params | None = None,
    params_file: str | None = None,
    **run_options,
) -> dict:
    """Simulate, plot and save Fig. 11; returns the JSON data: ``max_free_deviation_deg``
    (max over the scenarios and t <= t_c of |theta_t - theta_t(nominal)|, deg), where it
    happens, ``scenarios`` (``m``, ``v``, the metrics, ``status``, ``outcome``, ``note``,
    ``free_deviation_deg``) and ``claims``. ``levels`` are multiples of ``spread`` and
    must include 0 (the nominal run). ``params_file``: the file ``params`` came from (named
    in the JSON's run). ``run_options``: ``surface``, ``observer``, ``history_length``,
    ``horizon``, ``base``."""
    levels = [float(lv) for lv in levels]
    if 0.0 not in levels:
        raise ValueError(f"levels = {levels!r} must include 0 (the nominal run)")
    params = scenario(params, dtype)
    values = {name: level_values(params, name, spread, levels) for name in NAMES}
    sweep = sw.run_sweep(values, params=params, dtype=dtype, **run_options)
    grid = [(a, b) for a in levels for b in levels]  # fj.grid order: m slowest
    nominal = grid.index((0.0, 0.0))
    t = sweep.series[0]["t"]
    free = t <= sweep.config.t_c
    theta_nom = sweep.series[nominal]["theta_t"]
    deviations = [s["theta_t"] - theta_nom for s in sweep.series]
    peaks = [float(np.max(np.abs(d[free])) * RAD2DEG) for d in deviations]
    worst = int(np.argmax(peaks))
    k_worst = int(np.argmax(np.abs(deviations[worst][free])))
    rows = sweep.rows()
    for row, peak in zip(rows, peaks):
        row["free_deviation_deg"] = peak

    curves = []
    for i, (lm, lv) in enumerate(grid):
        outcome = sweep.outcomes[i]
        label = f"{_level_text('$m$', lm, spread)}, {_level_text('$v$', lv, spread)}"
        if outcome.tag != "regulates":
            label += f": {outcome.note}"
        curve = figures.outcome_curve(
            label, sweep.series[i], outcome, color=M_COLORS.get(int(np.sign(lm)), "0.5"),
            style=V_STYLES.get(int(np.sign(lv)), "-"), extra={"deviation": deviations[i]},
            width=1.6 if i == nominal else 1.1,
        )  # fmt: skip
        curves.append(curve)
    t_c = float(sweep.config.t_c)
    peak_at = {**sweep.value(worst), "t_s": float(t[k_worst])}

    panels = list(PANELS)
    panels[1] = dataclasses.replace(panels[1], xlim=(0.0, t_c))

    def decorate(axes) -> None:
        ax = axes[0, 1]
        y = deviations[worst][k_worst] * RAD2DEG
        ax.plot(t[k_worst], y, marker="o", ms=5, mfc="none", mec="k", mew=1.0, zorder=4)
        ax.annotate(
            f"max {peaks[worst]:.3f}° at t = {t[k_worst]:.2f} s\n"
            f"(paper: {PAPER_DEVIATION_DEG:g}° at $m_{{max}}$, $v_{{min}}$)",
            xy=(t[k_worst], y), xytext=(0.55, 0.93 if y >= 0 else 0.2),
            textcoords="axes fraction", fontsize=7, va="top",
            arrowprops=dict(arrowstyle="-", color="0.4", lw=0.7),
        )  # fmt: skip

    claims = _claims(sweep, grid, peaks, worst, peak_at)
    title = f"Payload and viscous friction, ±{spread * 100:g} %; {figures.describe(sweep.config)}"
    extra = {
        "max_free_deviation_deg": peaks[worst],
        "max_free_deviation_at": peak_at,
        "paper_max_free_deviation_deg": PAPER_DEVIATION_DEG,
        "free_motion_until_s": t_c,
    }
    return figures.finish_figure(
        FIGURE, sweep, title=title, curves=curves, panels=panels, claims=claims, out=out,
        json_path=json_path, rows=rows, extra=extra, params_file=params_file, ncol=3,
        decorate=decorate,
    )  # fmt: skip


def _claims(sweep: sw.Sweep, grid, peaks, worst, peak_at) -> list[dict]:
    F_d = float(sweep.params.impedance.F_d)
    nominal = grid.index((0.0, 0.0))
    t = sweep.series[0]["t"]
    constrained = t >= sweep.config.t_p
    steady = t >= sweep.config.t_steady
    gaps = [np.abs(s["F_e"] - sweep.series[nominal]["F_e"]) for s in sweep.series]
    force_gap = max(float(np.max(g[constrained])) for g in gaps)
    steady_gap = max(float(np.max(g[steady])) for g in gaps)
    corner = grid.index((1.0, -1.0)) if (1.0, -1.0) in grid else None
    at_corner = grid[worst] == (1.0, -1.0)
    worst_text = f"m = {peak_at['m']:.5g} kg, v = {peak_at['v']:.5g} kg m^2/s"
    peak = peaks[worst]
    return [
        sw.claim(
            f"section 6.4: the largest free-motion deviation from the nominal response is "
            f"{PAPER_DEVIATION_DEG:g} deg (within {DEVIATION_TOL:.0%})",
            abs(peak - PAPER_DEVIATION_DEG) <= DEVIATION_TOL * PAPER_DEVIATION_DEG,
            f"{peak:.3f} deg at t = {peak_at['t_s']:.2f} s",
        ),
        sw.claim(
            "section 6.4: the largest free-motion deviation occurs at m_max, v_min",
            at_corner,
            f"at {worst_text}"
            + (
                f" ({peak:.3f} deg; at m_max, v_min: {peaks[corner]:.3f} deg)"
                if corner is not None
                else ""
            ),
        ),
        sw.claim(
            "section 6.4: the steady-state force error is near zero for every (m, v)",
            all(o.tag == "regulates" for o in sweep.outcomes),
            "F_steady "
            + ", ".join(f"{m['f_steady_N']:.3f}" for m in sweep.metrics)
            + f" N (band ±{sw.BAND:.0%} of F_d); "
            + f"{sum(o.tag == 'regulates' for o in sweep.outcomes)} of {sweep.size} regulate",
        ),
        sw.claim(
            "section 6.4: no deviation from the nominal response in the constrained phase",
            force_gap <= sw.BAND * F_d,
            f"max |F_e - F_e(nominal)| = {force_gap:.3f} N over t >= {sweep.config.t_p:g} s, "
            f"{steady_gap:.3f} N over t >= {sweep.config.t_steady:g} s "
            f"(holds if <= {sw.BAND:.0%} of F_d over t >= {sweep.config.t_p:g} s)",
        ),
        sw.saturation_claim(
            sweep, "section 6.4: the control voltage never exceeds the amplifier saturation"
        ),
    ]
