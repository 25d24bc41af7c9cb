"""Statistics over a batch of runs that count diverged scenarios and leave them out."""

from __future__ import annotations

import numpy as np

from .metrics import DIVERGED, SATURATED, Metrics

STAT_FIELDS = ("e_p_deg", "e_f_N", "rmse", "rmsv_V", "u_max_V", "force_error_N")


def summarize(metrics: Metrics, F_d=20.0, band: float = 0.02) -> dict:
    """Mean, 95th percentile and worst of each metric over the non-diverged scenarios.

    ``force_error_N`` is |f_steady - F_d|. A scenario *regulates* when it did not diverge and
    its steady force is within ``band`` (relative) of F_d. Diverged scenarios are counted
    (``n_diverged``) and excluded from every statistic, never averaged in as NaN.
    """
    status = np.asarray(metrics.status)
    n = int(status.size)
    if n == 0:
        raise ValueError("summarize needs at least one scenario")
    valid = status != DIVERGED
    F_d = np.broadcast_to(np.asarray(F_d, dtype=float), status.shape)
    force_error = np.abs(np.asarray(metrics.f_steady_N, dtype=float) - F_d)
    regulates = valid & (force_error <= band * F_d)
    out = {
        "n": n,
        "n_diverged": int(np.sum(~valid)),
        "n_saturated": int(np.sum(status == SATURATED)),
        "fraction_diverged": float(np.mean(~valid)),
        "fraction_regulating": float(np.mean(regulates)),
        "band": band,
        "note": "statistics over non-diverged scenarios only",
    }
    for name in STAT_FIELDS:
        values = force_error if name == "force_error_N" else np.asarray(getattr(metrics, name))
        values = np.asarray(values, dtype=float)[valid]
        if values.size == 0:
            out[name] = {"mean": None, "p95": None, "worst": None}
        else:
            out[name] = {
                "mean": float(np.mean(values)),
                "p95": float(np.percentile(values, 95)),
                "worst": float(np.max(values)),
            }
    return out
