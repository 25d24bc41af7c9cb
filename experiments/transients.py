"""The four panels of a transient in Fig. 7's layout: (a) tip angle against the desired
trajectory (51), (b) contact force against F_d, (c) coupling torque Gamma_l, (d) voltage u;
one run or several (``flexjax fig7``, ``flexjax simulate --plot``, ``flexjax tune``'s
transients)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import flexjax as fj

from .common import series_numpy, surface_tex
from .style import FIGSIZE, RAD2DEG, REF, STYLE, save_figure, surface_color, surface_line

# Quantities of the four panels: (series key, scale, panel title, y label).
PANELS = (
    ("theta_t", RAD2DEG, "(a) Tip angle", r"$\theta_t$ [deg]"),
    ("F_e", 1.0, "(b) Contact force", r"$F_e$ [N]"),
    ("Gamma_l", 1.0, "(c) Coupling torque", r"$\Gamma_l$ [N$\cdot$m]"),
    ("u", 1.0, "(d) Control voltage", r"$u$ [V]"),
)

INSET_FROM = 4.5  # s, start of the e_f window t_p: the inset of (b) zooms on it


def plot_panels(
    runs: Mapping[str, Mapping[str, np.ndarray]],
    F_d: float,
    *,
    theta_c_deg: float | None = None,
    labels: Mapping[str, str] | None = None,
    title: str | None = None,
):
    """The 2x2 figure of Fig. 7 for runs keyed by surface name; returns the Figure.

    ``F_d`` (N) is drawn in (b), the wall angle ``theta_c_deg`` (if given) in (a).
    """
    labels = {name: surface_tex(name) for name in runs} if labels is None else dict(labels)
    first = next(iter(runs.values()))
    t = first["t"]
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(2, 2, figsize=FIGSIZE, sharex=True, layout="constrained")
        for ax, (key, scale, panel_title, ylabel) in zip(axes.flat, PANELS):
            if key == "theta_t":
                ax.plot(t, first["theta_d"] * RAD2DEG, label=r"desired $\theta_d$", **REF)
                if theta_c_deg is not None:
                    ax.axhline(
                        theta_c_deg, color="0.35", lw=0.8, ls=":", zorder=1.6,
                        label=rf"wall $\theta_c$ = {theta_c_deg:g}°",
                    )  # fmt: skip
                ax.legend(loc="lower right", frameon=False)
            if key == "F_e":
                ax.axhline(F_d, label=rf"desired $F_d$ = {F_d:g} N", **REF)
                ax.legend(loc="upper left", bbox_to_anchor=(0.0, 0.9), frameon=False)
                if t[-1] >= INSET_FROM + 2.0:  # a horizon long enough to regulate
                    _zoom(ax, runs, key, F_d, t_from=INSET_FROM)
            _plot_runs(ax, runs, key, scale, labels)
            ax.set_title(panel_title, loc="left", fontweight="bold")
            ax.set_ylabel(ylabel)
            ax.set_xlim(t[0], t[-1])
            ax.margins(y=0.08)
        for ax in axes[1]:
            ax.set_xlabel("time $t$ [s]")
        handles, names = axes[0, 0].get_legend_handles_labels()
        surface_names = set(labels.values())
        keep = [(h, n) for h, n in zip(handles, names) if n in surface_names]
        if len(keep) > 1:  # one run: its name is in the title
            fig.legend(
                *zip(*keep), loc="outside lower center" if title else "outside upper center",
                ncol=len(keep), frameon=False, handlelength=3.0, columnspacing=2.0,
            )  # fmt: skip
        if title:
            fig.suptitle(title, fontsize=9)
    return fig


def _plot_runs(ax, runs, key, scale, labels) -> None:
    for name, run in runs.items():
        ax.plot(
            run["t"],
            run[key] * scale,
            color=surface_color(name),
            ls=surface_line(name),
            label=labels.get(name, name),
            zorder=2,
        )


def _zoom(ax, runs, key, level: float, t_from: float) -> None:
    """Inset of the regulated phase t >= t_from, where the surfaces differ by ~0.1 N."""
    inset = ax.inset_axes([0.47, 0.13, 0.5, 0.5])
    _plot_runs(inset, runs, key, 1.0, {})
    inset.axhline(level, **REF)
    t = next(iter(runs.values()))["t"]
    window = t >= t_from
    values = np.concatenate([run[key][window] for run in runs.values()] + [[level]])
    low, high = float(np.min(values)), float(np.max(values))
    pad = 0.1 * max(high - low, 1e-3)
    inset.set_xlim(t_from, t[-1])
    inset.set_ylim(low - pad, high + pad)
    inset.tick_params(labelsize=6.5)
    inset.grid(True)
    inset.set_title(rf"$t \geq {t_from:g}$ s", fontsize=7, pad=2)
    for side in ("top", "right"):
        inset.spines[side].set_visible(True)


def save_run_plot(
    out: str | Path, params: fj.Params, surface: str, series: fj.Series, title: str | None = None
) -> Path:
    """The four panels of Fig. 7 for one run (``flexjax simulate --plot``)."""
    fig = plot_panels(
        {surface: series_numpy(series)},
        float(params.impedance.F_d),
        theta_c_deg=float(params.environment.theta_c) * RAD2DEG,
        title=title,
    )
    return save_figure(fig, out)
