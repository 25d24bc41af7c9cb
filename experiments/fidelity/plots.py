"""The study's four figures: Table III under each operator, the Gamma_c sweep, the phi sweep
with the (Gamma_c, phi) plane, and the degree-number readings of the motor equation (4)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np

import flexjax as fj

from ..style import REF, STYLE, save_figure, surface_color, surface_line
from .analysis import operator_spread
from .plan import COLUMNS

FIGURES = ("operator", "gamma_c", "phi", "degree")
METHOD_MARKERS = {"gl_full": "o", "gl_short": "s", "soe": "D"}
ORDER_MARKERS = ("^", "v", "<", ">", "P", "X")
PAPER_STYLE = dict(color="k", marker="_", ms=16, mew=1.6, ls="none", zorder=4)
VARIANT_COLORS = ("#000000", "#E69F00", "#56B4E9", "#009E73", "#D55E00", "#0072B2", "#CC79A7")
OUTCOME_COLORS = {"regulates": "#009E73", "saturated": "#E69F00", "diverged": "#D55E00"}
TRACE_VARIANTS = ("rad", "plant_nominal_Jv", "plant_Jv", "plant_nominal_v", "plant_nominal_J")
TRACE_LIMIT_V = 40.0  # |u| beyond this: the run is left out of the time panels (named there)


def figure_path(out_dir: str | Path, name: str) -> Path:
    return Path(out_dir) / f"fidelity_{name}.png"


def _method_marker(key: str) -> str:
    if key in METHOD_MARKERS:
        return METHOD_MARKERS[key]
    order = int(key.rsplit("_", 1)[1])
    return ORDER_MARKERS[(order // 2 - 1) % len(ORDER_MARKERS)]


def plot_operator(data: Mapping, out: str | Path) -> Path:
    """Table III per surface: every operator (markers, side by side) and the paper (bar)."""
    import matplotlib.pyplot as plt

    surfaces = data["meta"]["surfaces"]
    methods = data["table3"]
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(2, 2, figsize=(7.2, 5.0), layout="constrained")
        width = 0.6
        for ax, (col, label) in zip(axes.flat, COLUMNS):
            for x, surface in enumerate(surfaces):
                present = [k for k in methods if surface in methods[k]["rows"]]
                offsets = (
                    np.linspace(-width / 2, width / 2, len(present)) if len(present) > 1 else [0]
                )
                for dx, key in zip(offsets, present):
                    ax.plot(
                        x + dx, methods[key]["rows"][surface][col], _method_marker(key),
                        color=surface_color(surface), mfc="white" if key == "soe" else
                        surface_color(surface), ms=5, zorder=3,
                    )  # fmt: skip
                ax.plot(x, data["paper"][surface][col], **PAPER_STYLE)
            ax.set_xticks(range(len(surfaces)), [fj.get_surface(s).tex for s in surfaces])
            ax.set_xlim(-0.6, len(surfaces) - 0.4)
            ax.set_title(f"({'abcd'[COLUMNS.index((col, label))]}) {_tex_label(label)}",
                         loc="left", fontweight="bold")  # fmt: skip
            ax.grid(axis="x", visible=False)
            shown = [m["rows"][s][col] for m in methods.values() for s in m["rows"]]
            shown += [data["paper"][s][col] for s in surfaces]
            low, high = min(shown), max(shown)
            ax.set_ylim(low - 0.42 * (high - low), high + 0.12 * (high - low))  # room for notes
            notes = [f"|Oustaloup − GL full| ≤ {operator_spread(data, col):.0e}"]
            if "gl_short" in methods:
                notes.append(f"|GL short − GL full| ≤ {operator_spread(data, col, 'gl_short'):.0e}")
            ax.text(0.02, 0.04, "\n".join(notes), transform=ax.transAxes, fontsize=6.5,
                    color="0.3")  # fmt: skip
        handles = [
            plt.Line2D([], [], marker=_method_marker(k), ls="none", color="0.35",
                       mfc="white" if k == "soe" else "0.35", label=methods[k]["label"])
            for k in methods
        ]  # fmt: skip
        handles.append(plt.Line2D([], [], label="paper (Table III)", **PAPER_STYLE))
        fig.legend(handles=handles, loc="outside lower center", ncol=4, frameon=False)
        fig.suptitle(
            "Table III under each fractional operator (PD and PID have none: one row each)",
            fontsize=9,
        )
    return save_figure(fig, out)


def _tex_label(label: str) -> str:
    return label.replace("e_p", "$e_p$").replace("e_f", "$e_f$")


def _paper_line(ax, value: float, color) -> None:
    ax.axhline(value, color=color, lw=0.9, ls=(0, (1, 2)), zorder=1.5)


def plot_gamma_c(data: Mapping, out: str | Path) -> Path:
    """The four Table III metrics against Gamma_c (phi of the preset); the paper dotted."""
    import matplotlib.pyplot as plt

    study = data["gamma_c"]
    preset = data["meta"]["preset"]["plant.gamma_c"]
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(2, 2, figsize=(7.2, 5.0), sharex=True, layout="constrained")
        for n, (ax, (col, label)) in enumerate(zip(axes.flat, COLUMNS)):
            for surface, rows in study["rows"].items():
                color = surface_color(surface)
                ax.plot(
                    [r["gamma_c"] for r in rows], [r[col] for r in rows], marker=".", color=color,
                    ls=surface_line(surface), label=fj.get_surface(surface).tex, zorder=2,
                )  # fmt: skip
                _paper_line(ax, data["paper"][surface][col], color)
                match = study["best_match"][surface]
                if match["converged"]:
                    ax.plot(match["gamma_c"], match["metrics"][col], "*", color=color, ms=9,
                            mec="k", mew=0.5, zorder=4)  # fmt: skip
            ax.axvline(preset, color="0.45", lw=0.8, ls="--", zorder=1.4)
            ax.set_title(f"({'abcd'[n]}) {_tex_label(label)}", loc="left", fontweight="bold")
        for ax in axes[1]:
            ax.set_xlabel(r"Coulomb friction $\Gamma_c$ [N$\cdot$m]")
        handles, names = axes[0, 0].get_legend_handles_labels()
        handles += [
            plt.Line2D([], [], color="0.3", lw=0.9, ls=(0, (1, 2)), label="paper (Table III)"),
            plt.Line2D(
                [], [], color="0.45", lw=0.8, ls="--", label=rf"preset $\Gamma_c$ = {preset:g}"
            ),
            plt.Line2D([], [], marker="*", color="0.3", mec="k", mew=0.5, ms=9, ls="none",
                       label=r"$\Gamma_c$ giving the paper's $e_p$"),
        ]  # fmt: skip
        fig.legend(handles=handles, loc="outside lower center", ncol=4, frameon=False)
        fig.suptitle(
            rf"Table III against the Coulomb friction $\Gamma_c$ (not in the paper; "
            rf"$\varphi$ = {data['meta']['preset']['gains.phi']:g})",
            fontsize=9,
        )
    return save_figure(fig, out)


def plot_phi(data: Mapping, out: str | Path) -> Path:
    """(a, b) e_p, e_f against phi; (c) e_f with Gamma_c refitted to the paper's e_p;
    (d) the (Gamma_c, phi) plane: where e_p and e_f equal the paper's."""
    import matplotlib.pyplot as plt

    study, grid = data["phi"], data["grid"]
    preset = data["meta"]["preset"]
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(2, 2, figsize=(7.2, 5.4), layout="constrained")
        (ax_p, ax_f), (ax_c, ax_g) = axes
        for surface, rows in study["rows"].items():
            color, style = surface_color(surface), surface_line(surface)
            phis = [r["phi"] for r in rows]
            for ax, col in ((ax_p, "e_p_deg"), (ax_f, "e_f_N")):
                ax.plot(phis, [r[col] for r in rows], marker=".", color=color, ls=style,
                        label=fj.get_surface(surface).tex)  # fmt: skip
                _paper_line(ax, data["paper"][surface][col], color)
            curve = [f for f in study["matched_curve"][surface] if f["converged"]]
            ax_c.plot([f["phi"] for f in curve], [f["metrics"]["e_f_N"] for f in curve],
                      marker=".", color=color, ls=style)  # fmt: skip
            _paper_line(ax_c, data["paper"][surface]["e_f_N"], color)
            ax_g.plot([f["gamma_c"] for f in curve], [f["phi"] for f in curve], color=color,
                      lw=1.4)  # fmt: skip
            g = np.asarray(grid["gamma_c"])
            p = np.asarray(grid["phi"])
            e_f = np.asarray(grid["surfaces"][surface]["e_f_N"], float)
            if e_f.shape == (p.size, g.size) and min(e_f.shape) > 1:
                ax_g.contour(g, p, e_f, levels=[data["paper"][surface]["e_f_N"]], colors=[color],
                             linewidths=0.9, linestyles=[(0, (3, 1.5))])  # fmt: skip
            for f in study["joint_match"][surface]:
                if f["converged"]:
                    for ax, x, y in ((ax_c, f["phi"], f["metrics"]["e_f_N"]),
                                     (ax_g, f["gamma_c"], f["phi"])):  # fmt: skip
                        ax.plot(x, y, "*", color=color, ms=10, mec="k", mew=0.5, zorder=4)
        for ax in (ax_p, ax_f, ax_c):
            ax.set_xscale("log")
            ax.axvline(preset["gains.phi"], color="0.45", lw=0.8, ls="--", zorder=1.4)
            ax.set_xlabel(r"boundary layer $\varphi$ of sat()")
        ax_g.set_yscale("log")
        ax_g.axhline(preset["gains.phi"], color="0.45", lw=0.8, ls="--", zorder=1.4)
        ax_g.axvline(preset["plant.gamma_c"], color="0.45", lw=0.8, ls="--", zorder=1.4)
        ax_g.set_xlabel(r"Coulomb friction $\Gamma_c$ [N$\cdot$m]")
        ax_g.set_ylabel(r"$\varphi$")
        ax_p.set_ylabel(r"$e_p$ [deg]")
        ax_f.set_ylabel(r"$e_f$ [N]")
        ax_c.set_ylabel(r"$e_f$ [N]")
        g_pre = preset["plant.gamma_c"]
        ax_p.set_title(rf"(a) $e_p$, $\Gamma_c$ = {g_pre:g}", loc="left", fontweight="bold")
        ax_f.set_title(rf"(b) $e_f$, $\Gamma_c$ = {g_pre:g}", loc="left", fontweight="bold")
        ax_c.set_title(r"(c) $e_f$, $\Gamma_c$ refitted to the paper's $e_p$", loc="left",
                       fontweight="bold")  # fmt: skip
        ax_g.set_title(r"(d) paper's $e_p$ (solid), $e_f$ (dashed)", loc="left",
                       fontweight="bold")  # fmt: skip
        handles, _ = ax_p.get_legend_handles_labels()
        handles += [
            plt.Line2D([], [], color="0.3", lw=0.9, ls=(0, (1, 2)), label="paper (Table III)"),
            plt.Line2D([], [], color="0.45", lw=0.8, ls="--", label="preset"),
            plt.Line2D([], [], marker="*", color="0.3", mec="k", mew=0.5, ms=10, ls="none",
                       label=r"paper's $e_p$ and $e_f$ both"),
        ]  # fmt: skip
        fig.legend(handles=handles, loc="outside lower center", ncol=4, frameon=False)
        fig.suptitle(r"The boundary layer $\varphi$ of sat() (not in the paper) against "
                     r"$e_p$ and $e_f$", fontsize=9)  # fmt: skip
    return save_figure(fig, out)


def plot_degree(data: Mapping, out: str | Path) -> Path:
    """Degree-number readings of (4): u(t) and F_e(t) of the variants, their RMSV, and the
    RMSV^2 by phase of the closed loop and of the ideal-tracking estimates."""
    import matplotlib.pyplot as plt

    study = data["degree"]
    surface = data["meta"]["trace_surface"]
    traces = data.get("_traces", {})
    keys = [k for k in TRACE_VARIANTS if k in traces and k in study["variants"]]
    on = [k for k in keys if study["variants"][k]["rows"][surface]["u_max_V"] <= TRACE_LIMIT_V]
    off = [k for k in keys if k not in on]
    paper = data["paper"][surface]["rmsv_V"]
    with plt.rc_context(STYLE):
        fig = plt.figure(figsize=(7.2, 6.2), layout="constrained")
        top, bottom = fig.subfigures(2, 1, height_ratios=[1.0, 1.05])
        ax_u, ax_f = top.subplots(1, 2, sharex=True)
        ax_r, ax_d = bottom.subplots(1, 2, width_ratios=[1.0, 1.1])
        for n, key in enumerate(on):
            tr = traces[key]
            style = dict(color=VARIANT_COLORS[n % len(VARIANT_COLORS)], lw=1.0,
                         ls=("-", "--", "-.", ":")[n // len(VARIANT_COLORS) % 4])  # fmt: skip
            label = study["variants"][key]["label"]
            ax_u.plot(tr["t"], tr["u"], label=label, **style)
            ax_f.plot(tr["t"], tr["F_e"], **style)
        v_sat = 10.0
        for level in (v_sat, -v_sat):
            ax_u.axhline(level, color="0.35", lw=0.8, ls=":")
        ax_f.axhline(20.0, label=r"$F_d$", **REF)
        if off:
            names = ", ".join(study["variants"][k]["label"] for k in off)
            ax_u.text(0.02, 0.97, f"off scale: {names}", transform=ax_u.transAxes, fontsize=6.5,
                      va="top", color="0.3", wrap=True)  # fmt: skip
        ax_u.set_title(f"(a) control voltage, {fj.get_surface(surface).tex}", loc="left",
                       fontweight="bold")  # fmt: skip
        ax_f.set_title("(b) contact force", loc="left", fontweight="bold")
        ax_u.set_ylabel("$u$ [V]")
        ax_f.set_ylabel("$F_e$ [N]")
        for ax in (ax_u, ax_f):
            ax.set_xlabel("time $t$ [s]")
            ax.set_xlim(0, tr["t"][-1] if on else 10)
        top.legend(*ax_u.get_legend_handles_labels(), loc="outside lower center", ncol=4,
                   frameon=False, fontsize=7)  # fmt: skip

        # (c) RMSV of each variant
        rows = [(study["variants"][k]["label"], study["variants"][k]["rows"][surface])
                for k in study["variants"]]  # fmt: skip
        y = np.arange(len(rows))[::-1]
        for yi, (_, row) in zip(y, rows):
            color = OUTCOME_COLORS.get(row["outcome"], "0.55")
            ax_r.barh(yi, row["rmsv_V"], color=color, height=0.7)
            value = row["rmsv_V"]
            text = (
                f"{value:.2f}" if value < 100 else f"{value:.0f}" if value < 1e4 else f"{value:.1e}"
            )
            ax_r.text(value * 1.08, yi, text, va="center", fontsize=6.5)
        ax_r.set_yticks(y, [r[0] for r in rows], fontsize=7)
        ax_r.set_xscale("log")
        ax_r.axvline(paper, color="k", lw=1.0, ls="--")
        ax_r.set_xlabel("RMSV [V]")
        ax_r.grid(axis="y", visible=False)
        ax_r.set_xlim(right=max(r[1]["rmsv_V"] for r in rows) * 4)
        ax_r.set_title(f"(c) RMSV by reading, {fj.get_surface(surface).tex}", loc="left",
                       fontweight="bold")  # fmt: skip
        outcome_handles = [
            plt.Rectangle((0, 0), 1, 1, color=c, label=k) for k, c in OUTCOME_COLORS.items()
        ] + [plt.Rectangle((0, 0), 1, 1, color="0.55", label="does not regulate"),
             plt.Line2D([], [], color="k", ls="--", label=f"paper {paper:.2f} V")]  # fmt: skip
        ax_r.legend(handles=outcome_handles, fontsize=6.5, loc="upper center",
                    bbox_to_anchor=(0.5, -0.2), ncol=3, frameon=False)  # fmt: skip

        # (d) RMSV^2 by phase, linear (the phases add up); an off-scale bar is cut and labelled
        post = study["post_hoc"][surface]
        ideal = study["ideal_tracking"]
        rad_sq = post["closed_loop_rad"]["rmsv_sq_by_phase_V2"]
        deg_sq = post["closed_loop_deg_numbers"]["rmsv_sq_by_phase_V2"]
        free = next(iter(rad_sq))
        mixed = {k: (deg_sq[k] if k == free else v) for k, v in rad_sq.items()}
        sources = [
            ("closed loop, rad (ours)", rad_sq),
            ("ours, free motion in deg", mixed),
            ("closed loop, (4) in deg", deg_sq),
            ("ideal tracking, rad", ideal["rad_numbers"]["rmsv_sq_by_phase_V2"]),
            ("ideal tracking, deg", ideal["degree_numbers"]["rmsv_sq_by_phase_V2"]),
        ]
        totals = [sum(src.values()) for _, src in sources]
        limit = 1.45 * max([paper**2] + [t for t in totals if t < 3 * paper**2])
        phase_colors = ("#56B4E9", "#E69F00", "#009E73")
        y = np.arange(len(sources))[::-1]
        for yi, (_, src), total in zip(y, sources, totals):
            left = 0.0
            for n, (phase, value) in enumerate(src.items()):
                width = max(min(left + value, limit) - left, 0.0)
                ax_d.barh(yi, width, left=left, color=phase_colors[n], height=0.65,
                          label=phase if yi == y[0] else None)  # fmt: skip
                left += value
            if total <= limit:
                ax_d.text(total + 0.03 * limit, yi, f"{math.sqrt(total):.2f} V", va="center",
                          fontsize=6.5, bbox=dict(fc="white", ec="none", pad=0.4))  # fmt: skip
            else:
                ax_d.text(0.98 * limit, yi, f"{total:.0f} V² → {math.sqrt(total):.2f} V",
                          va="center", ha="right", fontsize=6.5, color="white")  # fmt: skip
        ax_d.axvline(paper**2, color="k", lw=1.0, ls="--", label=f"paper ({paper:.2f} V)²")
        ax_d.set_yticks(y, [s[0] for s in sources], fontsize=7)
        ax_d.set_xlim(0, limit * 1.2)
        ax_d.set_xlabel(r"RMSV$^2$ [V$^2$] (the phases add up)")
        ax_d.grid(axis="y", visible=False)
        ax_d.set_title(f"(d) RMSV² by phase, {fj.get_surface(surface).tex}", loc="left",
                       fontweight="bold")  # fmt: skip
        ax_d.legend(fontsize=6.5, loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=2,
                    frameon=False)  # fmt: skip
        fig.suptitle("Degree-number readings of the motor equation (4): hypotheses, not the "
                     "model", fontsize=9)  # fmt: skip
    return save_figure(fig, out)


def write_figures(data: Mapping, out_dir: str | Path) -> list[Path]:
    """The four figures, as :func:`figure_path` names them in ``out_dir``."""
    plots = {
        "operator": plot_operator,
        "gamma_c": plot_gamma_c,
        "phi": plot_phi,
        "degree": plot_degree,
    }
    return [plots[name](data, figure_path(out_dir, name)) for name in FIGURES]
