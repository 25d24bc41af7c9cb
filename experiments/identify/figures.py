"""The figures of ``flexjax identify``: each trace measured against the model with the
residuals beneath, stuck intervals shaded; the estimates with their 95 % intervals."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import flexjax as fj

from ..style import STYLE, save_figure

LABELS = {
    "theta_l": r"$\theta_l$ [rad]",
    "gamma_l": r"$\Gamma_l$ [N m]",
    "u": r"$u$ [V]",
}


def _shade_stuck(ax, t, friction) -> None:
    stuck = np.asarray(friction) == 0
    if not stuck.any():
        return
    edges = np.flatnonzero(np.diff(np.r_[0, stuck.astype(int), 0]))
    for a, b in zip(edges[::2], edges[1::2]):
        ax.axvspan(t[a], t[min(b, len(t) - 1)], color="0.88", lw=0, zorder=0)


def save_fit(path: Path, experiment: fj.Experiment, model: dict, fit: fj.TraceFit) -> Path:
    """Measured and simulated channels of one trace, each with its residual beneath."""
    trace = experiment.trace
    channels = list(fit.fit_percent)
    with plt.rc_context(STYLE):
        ratios = dict(height_ratios=[3, 1] * len(channels))
        size = (7.2, 1.9 * len(channels) + 0.6)
        fig, axes = plt.subplots(2 * len(channels), 1, sharex=True, figsize=size,
                                 gridspec_kw=ratios)  # fmt: skip
        for k, channel in enumerate(channels):
            top, bottom = axes[2 * k], axes[2 * k + 1]
            y, y_hat = getattr(trace, channel), model[channel]
            for ax in (top, bottom):
                _shade_stuck(ax, trace.t, model["friction"])
            top.plot(trace.t, y, color="0.55", lw=1.6, label="measured")
            top.plot(trace.t, y_hat, color="#0072B2", lw=0.9, label="model")
            top.set_ylabel(LABELS[channel])
            note = (
                f"fit {fit.fit_percent[channel]:.1f} %, residual RMS "
                f"{fit.residual_rms[channel]:.3g} (noise {fit.noise[channel]:.3g})"
            )
            box = dict(facecolor="white", edgecolor="none", alpha=0.8, pad=1.0)
            top.text(0.01, 0.97, note, transform=top.transAxes, fontsize=7, va="top", bbox=box)
            bottom.plot(trace.t, y - y_hat, color="#D55E00", lw=0.6)
            bottom.axhline(0.0, color="0.3", lw=0.5)
            bottom.set_ylabel("resid.")
        axes[0].legend(loc="upper right", fontsize=7, frameon=False)
        axes[-1].set_xlabel("t [s] (shaded: the model's motor stuck)")
        fig.suptitle(f"{fit.name} ({fit.kind} loop)", fontsize=9)
        return save_figure(fig, path)


def save_estimates(path: Path, result: fj.Identification, truth: dict | None = None) -> Path:
    """Each estimate and its 95 % interval relative to the estimate, the start beside."""
    estimates = result.estimates
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(figsize=(7.2, 0.42 * len(estimates) + 1.0))
        for i, e in enumerate(estimates):
            if e.identifiable:
                low, high = (np.array(e.ci95) / e.estimate - 1.0) * 100.0
                ax.plot([low, high], [i, i], color="#0072B2", lw=2.4, solid_capstyle="butt")
            else:
                ax.text(0.0, i, "not identifiable", ha="center", va="center", fontsize=7)
            ax.plot(0.0, i, "o", color="#0072B2", ms=4)
            ax.plot((e.start / e.estimate - 1.0) * 100.0, i, "x", color="0.4", ms=5)
            if truth and e.name in truth:
                ax.plot((truth[e.name] / e.estimate - 1.0) * 100.0, i, "|", color="#D55E00",
                        ms=10, mew=1.6)  # fmt: skip
        ax.set_yticks(range(len(estimates)), [e.name for e in estimates])
        ax.axvline(0.0, color="0.3", lw=0.5)
        ax.set_xlabel("relative to the estimate [%] (bar: 95 % interval, x: start"
                      + (", |: truth)" if truth else ")"))  # fmt: skip
        ax.invert_yaxis()
        return save_figure(fig, path)
