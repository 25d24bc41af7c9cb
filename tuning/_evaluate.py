"""Evaluation of tuned gains for reports: J, RMSE, RMSV, e_p, e_f on one scenario or a batch
(mean and worst over the non-diverged scenarios, divergences counted), and the step checks
(the plant step halved: must not move J; the controller period halved: reported)."""

from __future__ import annotations

import math

import numpy as np

import flexjax as fj

from ._objective import _batched
from ._space import Space

REPORT_METRICS = ("rmse", "rmsv_V", "e_p_deg", "e_f_N", "f_steady_N", "u_max_V", "chatter_V_per_s")
REGULATED_FROM_S = 5.0  # the regulated phase of friction_regime: contact settled


def _metrics_numpy(result: fj.Result) -> dict:
    return {
        k: np.atleast_1d(np.asarray(v, dtype=float)) for k, v in result.metrics._asdict().items()
    }


def evaluate(
    space: Space, z, params: fj.Params, config: fj.Config, weight: float = 1.0, band: float = 0.02
) -> dict:
    """Metrics of the gains ``z`` on ``params`` (one scenario, or a batch: 1-D leaves).

    One scenario: ``{J, rmse, rmsv_V, e_p_deg, e_f_N, f_steady_N, u_max_V,
    chatter_V_per_s, status}``.
    A batch: the same keys for the mean over non-diverged scenarios, ``<key>_worst`` for the
    worst, plus ``n``, ``n_diverged`` and ``fraction_regulating`` (steady force within
    ``band`` of F_d, flexjax.summarize).
    """
    tuned = space.apply(np.asarray(z, dtype=np.float64), params)
    batched = _batched(tuned)
    if batched:
        result = fj.simulate_batch(tuned, config, chunk_size=fj.batch_size(tuned))
    else:
        result = fj.simulate(tuned, config, series=False)
    m = _metrics_numpy(result)
    cost = m["rmse"] + weight * m["rmsv_V"]
    valid = m["status"] != fj.DIVERGED
    if not batched:
        out = {"J": float(cost[0]), **{k: float(m[k][0]) for k in REPORT_METRICS}}
        out["status"] = fj.status_name(m["status"][0])
        return out
    stats = fj.summarize(result.metrics, F_d=np.asarray(tuned.impedance.F_d), band=band)
    out = {
        "n": int(cost.size),
        "n_diverged": stats["n_diverged"],
        "fraction_regulating": stats["fraction_regulating"],
    }
    for key, values in (("J", cost), *((k, m[k]) for k in REPORT_METRICS)):
        v = values[valid]
        out[key] = float(np.mean(v)) if v.size else math.nan
        out[f"{key}_worst"] = float(np.max(v)) if v.size else math.nan
    return out


PLANT_STEP_TOLERANCE = 1e-4  # relative change of J allowed when the plant step is halved


def step_check(
    space: Space,
    z,
    params: fj.Params,
    config: fj.Config,
    weight: float = 1.0,
    tolerance: float = PLANT_STEP_TOLERANCE,
) -> dict:
    """Two checks of J of the gains ``z`` (tuning must not exploit the discretisation):

    - ``plant``: the plant step halved (``Config.substeps`` doubled), the controller
      unchanged: the same arm, so J must not move by more than ``tolerance`` (relative);
    - ``controller``: the controller period halved too (``dt / 2``, the history scaled to
      the same time span): a different digital controller, reported, not required.

    Returns ``{"J", "plant": {"J", "rel_change"}, "controller": {"J", "rel_change"},
    "max_rel_change" (the plant check's), "tolerance", "passed"}``.
    """
    J = evaluate(space, z, params, config, weight)["J"]
    plant = evaluate(space, z, params, config.replace(substeps=2 * config.substeps), weight)["J"]
    hist = None if config.history_length is None else config.history_length * 2
    faster = config.replace(dt=config.dt / 2, history_length=hist)
    controller = evaluate(space, z, params, faster, weight)["J"]

    def change(value):
        return abs(value - J) / abs(J)

    return {
        "J": J,
        "plant": {"J": plant, "rel_change": change(plant)},
        "controller": {"J": controller, "rel_change": change(controller)},
        "max_rel_change": change(plant),
        "tolerance": tolerance,
        "passed": bool(change(plant) <= tolerance),
    }


def friction_regime(series: dict, dt: float, start_s: float = REGULATED_FROM_S) -> dict:
    """What the motor's friction does in the regulated phase (t >= ``start_s``) of one run's
    series (:func:`series_of`): ``stuck_fraction`` (samples with the motor stuck), ``mode_changes``
    (changes of the friction mode between samples), ``V_mean`` and ``V_std`` (applied voltage).
    Resting: stuck ~1, few changes; hunting between stick and slip: many changes."""
    first = int(round(start_s / dt))
    mode = np.asarray(series["friction"])[first:]
    V = np.asarray(series["V"])[first:]
    return {
        "stuck_fraction": float(np.mean(mode == 0)),
        "mode_changes": int(np.count_nonzero(np.diff(mode))),
        "V_mean": float(np.mean(V)),
        "V_std": float(np.std(V)),
    }


def series_of(space: Space, z, params: fj.Params, config: fj.Config) -> dict:
    """Time series (NumPy float64) of one scenario with the gains ``z``."""
    result = fj.simulate(space.apply(np.asarray(z, dtype=np.float64), params), config)
    return {k: np.asarray(v, dtype=np.float64) for k, v in result.series._asdict().items()}
