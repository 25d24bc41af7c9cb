"""What ``flexjax tune`` shows: the comparison table, the convergence figure (best J against
simulations) and the Fig. 7-like transients of the tuned gains."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

import flexjax as fj
import tuning as tu

from ..style import RAD2DEG, STYLE, save_figure

METHODS = ("paper", "tuned", "cmaes", "random")
METHOD_TEXT = {
    "paper": "Table II",
    "tuned": "tuned",
    "cmaes": "CMA-ES",
    "random": "random search",
}
METHOD_COLOR = {"tuned": "#009E73", "cmaes": "#0072B2", "random": "#E69F00"}


def _f(value, width=7, digits=4) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-".rjust(width)
    return f"{value:{width}.{digits}f}"


def _priced(run: dict) -> str:
    if run.get("gradient_price", {}).get("source") == "measured":
        return "its wall clock measured on this machine"
    return "the fixed cost model's charge"


def _flag(results: dict, method: str) -> str:
    """'!' where the set chatters (more than CHATTER_FLAG x Table II's), else ' '."""
    return "!" if results.get("chattering", {}).get(method) else " "


def format_table(results: dict) -> str:
    """The comparison table (nominal scenario, held-out batch, budget, wall time)."""
    run = results["run"]
    n_held = results["held_out"]["paper"]["n"]
    lines = [
        f"flexjax tune: {run['mode']}, {fj.get_surface(run['surface']).label}, "
        f"{results['tuned_run']['label']} ({results['tuned_run']['steps']} steps, "
        f"{results['tuned_run']['gradients']} gradients, {run['budget']} sims), tuned on "
        f"{run['n_scenarios_tuning']} scenario(s)"
        f"{', smoothed model' if run['smoothing'] else ''}, GL history "
        f"{run['tuning_history_length'] or 'full'}; evaluated on the {run['evaluation']}",
        "J = RMSE + RMSV; e_p in deg, e_f in N, RMSE = e_p + e_f, RMSV in V",
        "",
        f"{'':19} {'nominal scenario':^39} | {f'held-out ({n_held}): mean / worst':^41} |",
        f"{'method':19} {'J':>7} {'RMSE':>7} {'RMSV':>7} {'e_p':>7} {'e_f':>7} | "
        f"{'J':>13} {'RMSE':>13} {'RMSV':>13} | {'div':>3} {'reg':>4} "
        f"{'dJ(h/2)':>7} {'J(T/2)':>7} {'chat':>5} {'sims':>6} {'wall':>6}",
    ]
    text = {**METHOD_TEXT, "tuned": results["tuned_run"]["label"]}
    for m in METHODS:
        r, h, s = results[m], results["held_out"][m], results["step_check"][m]
        wall = results["wall_s"].get(m)
        lines.append(
            f"{text[m]:19} {_f(r['J'])} {_f(r['rmse'])} {_f(r['rmsv_V'])} "
            f"{_f(r['e_p_deg'])} {_f(r['e_f_N'])} | "
            f"{_f(h['J'], 6, 3)}/{_f(h['J_worst'], 6, 3)} "
            f"{_f(h['rmse'], 6, 3)}/{_f(h['rmse_worst'], 6, 3)} "
            f"{_f(h['rmsv_V'], 6, 3)}/{_f(h['rmsv_V_worst'], 6, 3)} | "
            f"{h['n_diverged']:>3} {h['fraction_regulating']:>4.0%} "
            f"{s['plant']['rel_change']:>7.0e} {_f(s['controller']['J'])} "
            f"{_f(r.get('chatter_V_per_s'), 5, 2)}{_flag(results, m)}"
            f"{results['n_sims'][m]:>6} {'-' if wall is None else f'{wall:.0f}s':>6}"
        )
    lines.append(
        "div: diverged held-out scenarios; reg: held-out share regulating within 2 % of F_d; "
        "dJ(h/2): relative change of nominal J with the plant step halved (must stay <= "
        f"{tu.PLANT_STEP_TOLERANCE:.0e}); J(T/2): nominal J of the controller at period T/2 "
        f"(another controller, reported); chat: total variation of u per second, V/s "
        f"(chattering; ! above {tu.CHATTER_FLAG:g}x Table II's); chatter weight "
        f"{run.get('chatter_weight', 0.0):g} s in the search's J; sims: simulations charged "
        f"(a {run['gradient_mode']}-mode "
        f"gradient = {results['run']['gradient_sims']} sims, {_priced(run)}); wall: "
        "search time, compile included, summed over resumed runs"
    )
    if "training" in results:
        lines.append(
            "training batch, mean J: "
            + ", ".join(f"{text[m]} {results['training'][m]['J']:.4f}" for m in METHODS)
        )
    lines.append(robustness_verdict(results))
    tuned = results["tuned"]["params"]
    lines.append("tuned: " + ", ".join(f"{k} = {v:.4g}" for k, v in tuned.items()))
    return "\n".join(lines)


def robustness_verdict(results: dict) -> str:
    """One line: the tuned gains against Table II's on the held-out batch (mean and worst J,
    divergences, share regulating), and where the tuned gains are worse."""
    tuned, paper = results["held_out"]["tuned"], results["held_out"]["paper"]
    checks = (
        ("mean J", tuned["J"], paper["J"], tuned["J"] <= paper["J"]),
        ("worst J", tuned["J_worst"], paper["J_worst"], tuned["J_worst"] <= paper["J_worst"]),
        ("diverged", tuned["n_diverged"], paper["n_diverged"],
         tuned["n_diverged"] <= paper["n_diverged"]),
        ("regulating", tuned["fraction_regulating"], paper["fraction_regulating"],
         tuned["fraction_regulating"] >= paper["fraction_regulating"]),
    )  # fmt: skip
    worse = [name for name, _, _, ok in checks if not ok]

    def fmt(name, value):
        return f"{value:.0%}" if name == "regulating" else f"{value:.4g}"

    parts = ", ".join(f"{name} {fmt(name, a)} vs {fmt(name, b)}" for name, a, b, _ in checks)
    verdict = (
        "as robust as Table II or more"
        if not worse
        else "worse than Table II in " + (", ".join(worse))
    )
    return f"held-out ({tuned['n']}), tuned vs Table II: {parts}: {verdict}"


def plot_convergence(results: dict, out: Path) -> Path:
    """Best J (tuning objective) against simulations for the three methods."""
    import matplotlib.pyplot as plt

    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(figsize=(5.0, 3.4), layout="constrained")
        for method, points in results["convergence"].items():
            if not points:
                continue
            sims, best = np.asarray(points, dtype=float).T
            label = results["tuned_run"]["label"] if method == "tuned" else METHOD_TEXT[method]
            ax.step(sims, best, where="post", color=METHOD_COLOR[method], label=label)
        ax.axhline(
            results["tuning_objective_J"]["paper"], color="0.5", ls=":", lw=1.0, label="Table II"
        )
        ax.set_xlabel("simulations (cost model of tuning/_cost.py)")
        ax.set_ylabel("best J so far (tuning objective)")
        ax.legend(frameon=False)
        ax.set_title(f"{results['run']['mode']} tuning, {results['run']['surface']}", loc="left")
    return save_figure(fig, out)


def plot_transients(space, points: dict, *, base, config, out: Path) -> Path:
    """Fig. 7-like panels on the nominal scenario: Table II, the gradient-tuned gains and the
    CMA-ES gains (exact model, full memory)."""
    from ..transients import plot_panels

    shown = ("paper", "tuned", "cmaes")
    runs = {METHOD_TEXT[m]: tu.series_of(space, points[m], base, config) for m in shown}
    fig = plot_panels(
        runs,
        float(base.impedance.F_d),
        theta_c_deg=float(base.environment.theta_c) * RAD2DEG,
        labels={k: k for k in runs},
        title="Table II, gradient-tuned and CMA-ES gains (nominal scenario)",
    )
    return save_figure(fig, out)
