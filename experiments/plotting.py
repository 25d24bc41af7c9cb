"""Plotting shared by the robustness figures (Figs. 8-12), in the style of Fig. 7.

A figure is a 2x2 grid of :class:`Panel` s (a series against time, optionally a detail
window) over a list of :class:`Curve` s (one scenario each). The y range of a panel is set by
the curves marked ``on_scale``; a diverged or saturated run that leaves that range is clipped
and named in the panel ("off scale: ..."), so the regulated runs stay readable. Style,
reference-line look and PNG writer are those of every figure (:mod:`experiments.style`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import matplotlib
import matplotlib.pyplot as plt
import numpy as np

import flexjax as fj

from .style import FIGSIZE, RAD2DEG, REF, STYLE

LINE_STYLES = ("-", "--", "-.", (0, (1.2, 1.2)), (0, (5, 1.5, 1, 1.5)))
MARGIN = 0.08  # relative y margin around the on-scale curves
GUIDE = dict(color="0.35", lw=0.8, ls=":", zorder=1.6)  # wall angle, +-V_sat


@dataclasses.dataclass(frozen=True)
class Panel:
    """One panel: ``key`` of the series (or of ``Curve.extra``) times ``scale``."""

    key: str
    title: str  # e.g. "(a) Contact force"
    ylabel: str
    scale: float = 1.0
    xlim: tuple[float, float] | None = None  # a detail window, s
    reference: str | None = None  # "theta_d", "F_d", "v_sat" or "zero"
    ylim: tuple[float, float] | None = None  # fixed range (else from the on-scale curves)


@dataclasses.dataclass
class Curve:
    """One scenario: its series (float64 arrays keyed like flexjax.Series), its look."""

    label: str
    series: Mapping[str, np.ndarray]
    color: str | tuple = "k"
    style: str | tuple = "-"
    short: str = ""  # name in "off scale: ..." notes (default: label)
    on_scale: bool = True  # sets the y range of the panels
    end: int | None = None  # draw samples [0, end] only (a diverged run froze there)
    extra: Mapping[str, np.ndarray] = dataclasses.field(default_factory=dict)
    width: float = 1.25
    alpha: float = 1.0

    def y(self, key: str) -> np.ndarray:
        return self.extra[key] if key in self.extra else self.series[key]


def sigma_label(surface: str) -> str:
    """y label of the sliding variable: S_p e + S_d D^mu e is in rad/s^mu (S_d = 1)."""
    return r"$\sigma$ [rad/s]" if surface in ("pd", "pid") else r"$\sigma$ [rad/s$^{\mu}$]"


def sweep_colors(n: int, cmap: str = "viridis") -> list[tuple]:
    """``n`` colours of a sequential map (dark to light, no pale yellow end)."""
    return [tuple(c) for c in matplotlib.colormaps[cmap](np.linspace(0.0, 0.85, max(n, 1)))[:n]]


def sweep_curves(
    series: Sequence[Mapping[str, np.ndarray]],
    labels: Sequence[str],
    *,
    shorts: Sequence[str] | None = None,
    on_scale: Sequence[bool] | None = None,
    ends: Sequence[int | None] | None = None,
) -> list[Curve]:
    """Curves of an ordered sweep: sequential colours, cycling line styles."""
    colors = sweep_colors(len(series))
    return [
        Curve(
            label,
            s,
            color=colors[i],
            style=LINE_STYLES[i % len(LINE_STYLES)],
            short=(shorts[i] if shorts else ""),
            on_scale=True if on_scale is None else bool(on_scale[i]),
            end=None if ends is None else ends[i],
            # runs that leave the range: thinner and lighter, under the others
            width=1.25 if on_scale is None or on_scale[i] else 0.8,
            alpha=1.0 if on_scale is None or on_scale[i] else 0.55,
        )
        for i, (s, label) in enumerate(zip(series, labels))
    ]


def _window(t: np.ndarray, xlim) -> np.ndarray:
    if xlim is None:
        return np.ones_like(t, dtype=bool)
    return (t >= xlim[0]) & (t <= xlim[1])


def plot_grid(
    curves: Sequence[Curve],
    panels: Sequence[Panel],
    *,
    F_d: float | None = None,
    theta_c_deg: float | None = None,
    v_sat: float | None = None,
    title: str | None = None,
    legend_title: str | None = None,
    ncol: int | None = None,
    decorate: Callable[[np.ndarray], None] | None = None,
):
    """The 2x2 figure; returns ``(fig, axes)``. ``decorate(axes)`` adds figure-specific
    marks before the legend is drawn."""
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(2, 2, figsize=FIGSIZE, layout="constrained")
        for ax, panel in zip(axes.flat, panels):
            _draw_panel(ax, panel, curves, F_d=F_d, theta_c_deg=theta_c_deg, v_sat=v_sat)
        for ax in axes[1]:
            ax.set_xlabel("time $t$ [s]")
        if decorate is not None:
            decorate(axes)
        handles = [
            matplotlib.lines.Line2D(
                [],
                [],
                color=c.color,
                ls=c.style,
                lw=max(c.width, 1.1),
                alpha=c.alpha,
                label=c.label,
            )  # fmt: skip
            for c in curves
        ]
        longest = max(len(c.label) for c in curves)
        if ncol is None:
            ncol = 1 if longest > 70 else 2 if longest > 34 else min(len(curves), 5)
        fig.legend(
            handles=handles, loc="outside lower center", ncol=ncol, frameon=False,
            handlelength=3.0, columnspacing=1.6, title=legend_title, title_fontsize=8,
        )  # fmt: skip
        if title:
            fig.suptitle(title, fontsize=9)
    return fig, axes


def _draw_panel(ax, panel: Panel, curves, *, F_d, theta_c_deg, v_sat) -> None:
    t = curves[0].series["t"]
    window = _window(t, panel.xlim)
    levels = []
    if panel.reference == "theta_d":
        ax.plot(t, curves[0].series["theta_d"] * RAD2DEG, label=r"desired $\theta_d$", **REF)
        if panel.xlim is None:  # a detail window keeps its own range
            levels += list(curves[0].series["theta_d"][window] * RAD2DEG)
        if theta_c_deg is not None:
            ax.axhline(theta_c_deg, **GUIDE)
            _edge_note(ax, theta_c_deg, rf"wall $\theta_c$ = {theta_c_deg:g}°", left=True)
    elif panel.reference == "F_d" and F_d is not None:
        ax.axhline(F_d, **REF)
        _edge_note(ax, F_d, rf"$F_d$ = {F_d:g} N")
        levels += [F_d] if panel.xlim is None else []
    elif panel.reference == "v_sat" and v_sat is not None:
        for level in (v_sat, -v_sat):
            ax.axhline(level, **GUIDE)
    elif panel.reference == "zero":
        ax.axhline(0.0, color="0.6", lw=0.8, zorder=1.5)
        levels.append(0.0)
    for curve in curves:
        stop = None if curve.end is None else curve.end + 1
        ax.plot(
            curve.series["t"][:stop], curve.y(panel.key)[:stop] * panel.scale,
            color=curve.color, ls=curve.style, lw=curve.width, alpha=curve.alpha,
            zorder=2 if curve.on_scale else 1.8,
        )  # fmt: skip
        if curve.end is not None:
            ax.plot(
                curve.series["t"][curve.end], curve.y(panel.key)[curve.end] * panel.scale,
                marker="x", ms=5, mew=1.2, color=curve.color, zorder=3, clip_on=True,
            )  # fmt: skip
    ax.set_title(panel.title, loc="left", fontweight="bold")
    ax.set_ylabel(panel.ylabel)
    ax.set_xlim(*(panel.xlim or (t[0], t[-1])))
    low, high = _range(curves, panel, window, levels)
    ax.set_ylim(low, high)
    clipped = [
        c.short or c.label
        for c in curves
        if not c.on_scale and _leaves(c, panel, window, low, high)
    ]
    if clipped:
        ax.text(
            0.01, 0.98, "off scale: " + ", ".join(clipped), transform=ax.transAxes,
            fontsize=6.5, color="0.3", ha="left", va="top", zorder=4,
            bbox=dict(boxstyle="round,pad=0.2", fc="white", ec="none", alpha=0.8),
        )  # fmt: skip


def _values(curve: Curve, panel: Panel, window) -> np.ndarray:
    y = curve.y(panel.key) * panel.scale
    mask = window.copy()
    if curve.end is not None:
        mask[curve.end + 1 :] = False
    return y[mask]


def _range(curves, panel: Panel, window, levels) -> tuple[float, float]:
    if panel.ylim is not None:
        return panel.ylim
    chosen = [c for c in curves if c.on_scale] or list(curves)
    values = np.concatenate([_values(c, panel, window) for c in chosen] + [np.asarray(levels)])
    values = values[np.isfinite(values)]
    low, high = (float(np.min(values)), float(np.max(values))) if values.size else (0.0, 1.0)
    pad = MARGIN * max(high - low, 1e-3 * max(abs(high), 1.0), 1e-9)
    return low - pad, high + pad


def _leaves(curve: Curve, panel: Panel, window, low: float, high: float) -> bool:
    y = _values(curve, panel, window)
    return bool(np.any(y < low) or np.any(y > high))


def _edge_note(ax, level: float, text: str, left: bool = False) -> None:
    """A small label at the right (or left) end of a horizontal reference line."""
    ax.annotate(
        text, xy=(0.0 if left else 1.0, level), xycoords=("axes fraction", "data"),
        xytext=(2 if left else -2, 2), textcoords="offset points",
        ha="left" if left else "right", va="bottom", fontsize=6.5, color="0.35",
        annotation_clip=True,
    )  # fmt: skip


def save_curves(curves: Sequence[Curve], panels: Sequence[Panel], out: str | Path) -> Path:
    """The plotted data as NPZ: ``t``, ``labels`` and ``c<i>__<key>`` per curve and
    panel quantity (scaled as plotted)."""
    data = {"t": curves[0].series["t"], "labels": np.asarray([c.label for c in curves])}
    keys = {p.key: p.scale for p in panels}
    for i, curve in enumerate(curves):
        for key, scale in keys.items():
            data[f"c{i}__{key}"] = curve.y(key) * scale
    return fj.save_npz_atomic(out, **data)
