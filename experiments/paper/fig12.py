"""Fig. 12 of the paper (section 6.5): the PD^mu SMC with the disturbance observer against
the conventional SMC without it (``Config(observer=False)``, u_n = 0).

Paper preset (k_e = 100 N/m): (a) tip angle against theta_d, (b) contact force against
F_d, (c) control voltage, (d) sliding surface. Writes the PNG (its data as NPZ beside it)
and a JSON of the two runs' metrics (each one ``flexjax.simulate_batch``); prints a verdict
per claim. Run ``flexjax fig12 [--out PATH] [--json PATH] [--surface S]``.

Under our reading the picture differs from the paper's: without the observer nothing
compensates the link's coupling torque and the Coulomb friction, so u stays near
0.06-0.07 V, just at the breakaway voltage Gamma_c/K = 0.071 V; the arm creeps to under
1 deg in 10 s and never reaches the wall, so there is no force to oscillate around F_d.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import flexjax as fj

from .. import sweep as sw
from ..common import RESULTS_DIR, surface_tex, surface_text
from ..style import RAD2DEG
from . import figures
from .fig10 import panels

FIGURE = "Fig. 12"
DEFAULT_OUT = RESULTS_DIR / "fig12.png"
ROW_KEYS = ("controller", "observer", *sw.ROW_KEYS)
# The paper draws the proposed controller black and the conventional SMC red.
COLORS = {True: "#000000", False: "#D55E00"}
STYLES = {True: "-", False: "--"}
MIN_SWITCH_S = 0.005  # chattering: sigma changing sign again within 5 samples


def add_arguments(parser: argparse.ArgumentParser) -> None:
    figures.add_figure_options(parser, "fig12", observer=False)


def run(args: argparse.Namespace) -> int | None:
    return figures.run_figure(args, run_fig12)


def controller_name(surface: str, observer: bool, tex: bool = False) -> str:
    name = surface_tex(surface) if tex else surface_text(surface)
    return f"{name} SMC + observer" if observer else "conventional SMC (no observer)"


def switching(series) -> tuple[int, float]:
    """(sign changes of sigma after t = 0, shortest interval between two of them, s)."""
    sigma, t = series["sigma"], series["t"]
    idx = np.flatnonzero(np.diff(np.sign(sigma[1:])) != 0) + 1
    gap = float(np.min(np.diff(t[idx]))) if idx.size > 1 else float("inf")
    return int(idx.size), gap


def run_fig12(
    *,
    out: str | Path = DEFAULT_OUT,
    json_path: str | Path | None = None,
    surface: str = "pd_mu",
    params: fj.Params | None = None,
    params_file: str | None = None,
    **run_options,
) -> dict:
    """Simulate, plot and save Fig. 12; returns the JSON data (``scenarios``: one row per
    controller with ``controller``, ``observer``, the metrics, ``status``, ``outcome``,
    ``note``; ``claims``). ``params_file``: the file ``params`` came from (named in the
    JSON's run). ``run_options``: ``history_length``, ``dtype``, ``horizon``, ``base``."""
    sweeps = {
        observer: sw.run_sweep({}, params=params, surface=surface, observer=observer, **run_options)
        for observer in (True, False)
    }
    rows, curves = [], []
    for observer, sweep in sweeps.items():
        outcome = sweep.outcomes[0]
        rows.append(
            {
                "controller": controller_name(surface, observer),
                "observer": observer,
                **sweep.rows()[0],
            }
        )
        label = controller_name(surface, observer, tex=True)
        if outcome.tag != "regulates":
            label += f": {figures.tex_note(outcome.note)}"
        look = dict(color=COLORS[observer], style=STYLES[observer])
        curves.append(figures.outcome_curve(label, sweep.series[0], outcome, **look))
    on = sweeps[True]
    breakaway = float(on.params.plant.gamma_c) / float(on.params.plant.K)

    def decorate(axes) -> None:
        ax = axes[1, 0]
        ax.axhline(breakaway, color="0.35", lw=0.8, ls=":", zorder=1.6)
        ax.annotate(
            rf"Coulomb breakaway $\Gamma_c/K$ = {breakaway:.3f} V", xy=(1.0, breakaway),
            xycoords=("axes fraction", "data"), xytext=(-2, 3), textcoords="offset points",
            ha="right", va="bottom", fontsize=6.5, color="0.35",
        )  # fmt: skip

    record = {**on.record(), "observer": [True, False], "swept": ["controller"]}
    k_e = float(on.params.environment.k_e)
    described = figures.describe(on.config, observer=False)
    title = f"Disturbance observer on and off, $k_e$ = {k_e:g} N/m; {described}"
    return figures.finish_figure(
        FIGURE, on, title=title, curves=curves, panels=panels(surface),
        claims=claims(sweeps[True], sweeps[False]), out=out, json_path=json_path, rows=rows,
        record=record, params_file=params_file, ncol=1, decorate=decorate,
    )  # fmt: skip


def claims(on: sw.Sweep, off: sw.Sweep) -> list[dict]:
    """The claims of section 6.5, measured."""
    s_on, s_off = on.series[0], off.series[0]
    m_on, m_off = on.metrics[0], off.metrics[0]
    free = s_on["t"] <= on.config.t_c
    track_on = float(np.max(np.abs(s_on["theta_d"] - s_on["theta_t"])[free]) * RAD2DEG)
    track_off = float(np.max(np.abs(s_off["theta_d"] - s_off["theta_t"])[free]) * RAD2DEG)
    horizon = float(on.config.horizon)
    tv_on = float(np.sum(np.abs(np.diff(s_on["u"]))) / horizon)
    tv_off = float(np.sum(np.abs(np.diff(s_off["u"]))) / horizon)
    n_sw, gap = switching(s_on)
    plant = on.params.plant
    breakaway = float(plant.gamma_c) / float(plant.K)
    F_off = s_off["F_e"]
    touched = bool(np.any(F_off > 0))
    if touched:
        late = s_off["t"] >= on.config.t_p
        swing = float(np.ptp(F_off[late]))
        off_force = (
            f"F_steady = {m_off['f_steady_N']:.2f} N, peak-to-peak {swing:.2f} N over "
            f"t >= {on.config.t_p:g} s"
        )
        oscillates = swing > 0.05 * float(on.params.impedance.F_d)
    else:
        off_force = (
            f"never reaches the wall (F_e = 0): max |u| = {m_off['u_max_V']:.3f} V against "
            f"the Coulomb breakaway Gamma_c/K = {breakaway:.3f} V; tip at "
            f"{s_off['theta_t'][-1] * RAD2DEG:.2f} deg at t = {horizon:g} s"
        )
        oscillates = False
    return [
        sw.claim(
            "section 6.5: with the observer the tip follows the desired trajectory in free motion",
            track_on <= 2.0,
            f"e_p = {m_on['e_p_deg']:.3f} deg, max |theta_d - theta_t| = {track_on:.2f} deg "
            f"over t <= {on.config.t_c:g} s (criterion: <= 2 deg)",
        ),
        sw.claim(
            "section 6.5: without the observer the tip cannot track the desired trajectory",
            m_off["e_p_deg"] > 5 * m_on["e_p_deg"],
            f"e_p = {m_off['e_p_deg']:.3f} deg (with the observer {m_on['e_p_deg']:.3f} deg), "
            f"max |theta_d - theta_t| = {track_off:.2f} deg",
        ),
        sw.claim(
            "section 6.5: with the observer the force regulates to F_d without steady-state error",
            on.outcomes[0].tag == "regulates",
            on.outcomes[0].note,
        ),
        sw.claim(
            "section 6.5: without the observer the contact force oscillates around F_d",
            oscillates,
            off_force,
        ),
        sw.claim(
            "section 6.5: the observer's control voltage is smoother, with a smaller "
            "oscillation, than the conventional SMC's",
            tv_on < tv_off,
            f"total variation of u per second {tv_on:.3f} V/s with the observer, "
            f"{tv_off:.3f} V/s without; max |u| {m_on['u_max_V']:.3f} V against "
            f"{m_off['u_max_V']:.3f} V",
        ),
        sw.claim(
            "section 6.5: with the observer and sat() the sliding surface does not chatter",
            gap >= MIN_SWITCH_S,
            f"sigma changes sign {n_sw} times in {horizon:g} s, never twice within "
            f"{gap * 1e3:.0f} ms (criterion: not within {MIN_SWITCH_S * 1e3:.0f} ms)",
        ),
    ]
