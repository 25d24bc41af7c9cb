"""One look for every figure: matplotlib style, reference-line look, PNG writer.

Nothing here chooses a backend: the command line does (``matplotlib.use("Agg")`` in
:func:`experiments.cli.main`), so a notebook keeps its inline backend.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

import flexjax as fj

RAD2DEG = 180.0 / np.pi
DPI = 200
FIGSIZE = (7.2, 5.0)  # in: two-column journal width

# Reference curves (desired trajectory, F_d): wide and light, under the runs, over the grid.
REF = dict(color="0.6", lw=2.6, alpha=0.55, solid_capstyle="butt", zorder=1.6)

STYLE = {
    "font.size": 8.5,
    "axes.titlesize": 9,
    "axes.labelsize": 8.5,
    "legend.fontsize": 8,
    "xtick.labelsize": 7.5,
    "ytick.labelsize": 7.5,
    "axes.grid": True,
    "grid.color": "0.88",
    "grid.linewidth": 0.6,
    "axes.linewidth": 0.7,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "lines.linewidth": 1.25,
    "mathtext.fontset": "dejavusans",
}


def save_figure(fig, out: str | Path) -> Path:
    """Save ``fig`` as PNG at :data:`DPI`, atomically, and close it."""
    import matplotlib.pyplot as plt

    out = Path(out)
    with fj.atomic_path(out) as tmp:
        fig.savefig(tmp, format="png", dpi=DPI)
    plt.close(fig)
    return out


# Colour (Okabe-Ito) and line style per built-in surface; other surfaces cycle through more.
SURFACE_COLOR = {"pd": "#0072B2", "pid": "#E69F00", "pd_mu": "#009E73", "pi_lambda_d_mu": "#CC79A7"}
SURFACE_LINE = {"pd": "-", "pid": "--", "pd_mu": "-.", "pi_lambda_d_mu": (0, (1.2, 1.2))}
_MORE_COLORS = ("#D55E00", "#56B4E9", "#F0E442", "#000000")
_MORE_LINES = ((0, (5, 1.5, 1, 1.5)), (0, (3, 1)), ":", "-")


def surface_color(name: str) -> str | None:
    """The colour of a surface in every figure; ``None`` (matplotlib's colour cycle) for a
    curve that is not a registered surface (e.g. "Table II", "CMA-ES")."""
    if name in SURFACE_COLOR:
        return SURFACE_COLOR[name]
    if name not in fj.surface_names():
        return None
    return _MORE_COLORS[sum(map(ord, name)) % len(_MORE_COLORS)]


def surface_line(name: str):
    """The line style of a surface in every figure; solid for any other curve."""
    if name in SURFACE_LINE:
        return SURFACE_LINE[name]
    if name not in fj.surface_names():
        return "-"
    return _MORE_LINES[sum(map(ord, name)) % len(_MORE_LINES)]
