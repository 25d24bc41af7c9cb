"""Running scenarios of the study: one batch layout per surface and Config (one compile), the
Gamma_c search that reuses it, and the crossings of a measured curve with the paper's value."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence

import jax
import numpy as np

import flexjax as fj

from ..common import metrics_dict
from .plan import BATCHED

SERIES_KEYS = ("t", "theta_d", "theta_l", "theta_t", "F_e", "u", "Gamma_l")


def _leaf(params: fj.Params, path: str):
    group, field = path.split(".")
    return getattr(getattr(params, group), field)


def preset_values(params: fj.Params) -> dict[str, float]:
    return {path: float(_leaf(params, path)) for path in BATCHED}


def scenario(params: fj.Params, factors: Mapping[str, float] | None = None, **values) -> dict:
    """A scenario: every BATCHED leaf, the preset times ``factors``, then ``values`` set
    (``gamma_c=..``, ``phi=..``: the plant's Gamma_c and the gains' phi)."""
    out = preset_values(params)
    for path, factor in (factors or {}).items():
        out[path] *= factor
    names = {"gamma_c": "plant.gamma_c", "phi": "gains.phi"}
    for name, value in values.items():
        out[names.get(name, name)] = float(value)
    return out


def batched_params(params: fj.Params, scenarios: Sequence[Mapping[str, float]]) -> fj.Params:
    """``params`` with every BATCHED leaf a 1-D array over ``scenarios``."""
    groups: dict[str, dict[str, np.ndarray]] = {}
    for path in BATCHED:
        group, field = path.split(".")
        groups.setdefault(group, {})[field] = np.array([s[path] for s in scenarios], float)
    return params.replace(**{g: getattr(params, g).replace(**f) for g, f in groups.items()})


def batch_rows(metrics: fj.Metrics, size: int) -> list[dict]:
    """The metrics dicts of the first ``size`` scenarios of a batch."""
    return [metrics_dict(jax.tree.map(lambda a, i=i: a[i], metrics)) for i in range(size)]


@dataclasses.dataclass
class Runner:
    """Runs lists of scenarios of one surface and Config, in chunks of one size (one compile)."""

    params: fj.Params
    config: fj.Config
    chunk: int
    series: bool = False
    n_runs: int = 0

    def __call__(self, scenarios: Sequence[Mapping[str, float]]):
        """Metrics dicts (and, with ``series``, dicts of the SERIES_KEYS arrays)."""
        if not scenarios:
            return [], []
        size = len(scenarios)
        # whole chunks (repeating the last scenario): every call has the same shape and
        # reuses the one compile, and n_runs counts what was simulated
        padded = -(-size // self.chunk) * self.chunk
        scenarios = list(scenarios) + [scenarios[-1]] * (padded - size)
        result = fj.simulate_batch(
            batched_params(self.params, scenarios),
            self.config,
            series=self.series,
            chunk_size=self.chunk,
        )
        self.n_runs += padded
        rows = batch_rows(result.metrics, size)
        if not self.series:
            return rows, [None] * size
        fields = result.series._asdict()
        series = [
            {k: np.asarray(fields[k][i], dtype=np.float64) for k in SERIES_KEYS}
            for i in range(size)
        ]
        return rows, series


# ---------------------------------------------------------------------------------------
# Gamma_c search: bracketed false position (Illinois), many targets at once
# ---------------------------------------------------------------------------------------
def match_gamma_c(
    runner: Runner,
    targets: Sequence[Mapping],
    *,
    tolerance: float,
    max_iterations: int,
) -> list[dict]:
    """For each target ``{"phi", "e_p_deg", "lo", "hi"}`` (optionally ``"at_lo"``, ``"at_hi"``:
    the metrics of runs at the ends, else they are run) the Gamma_c in [lo, hi] whose e_p is
    the target's within ``tolerance`` (deg), searched for all targets at once.

    Illinois false position on f(Gamma_c) = e_p(Gamma_c) - target. The answer is an evaluated
    point (its metrics are those of a run at exactly that Gamma_c): ``converged`` says it is
    within ``tolerance``; a target that [lo, hi] does not bracket is ``bracketed: False``.
    """
    params = runner.params
    n = len(targets)
    if n == 0:
        return []
    goal = np.array([t["e_p_deg"] for t in targets], float)
    a = np.array([t["lo"] for t in targets], float)
    b = np.array([t["hi"] for t in targets], float)

    def evaluate(index, x):
        rows, _ = runner(
            [scenario(params, gamma_c=x[j], phi=targets[i]["phi"]) for j, i in enumerate(index)]
        )
        return rows

    missing = [(i, end) for i in range(n) for end in ("at_lo", "at_hi") if end not in targets[i]]
    ran = evaluate([i for i, _ in missing], [a[i] if e == "at_lo" else b[i] for i, e in missing])
    known = {(i, e): row for (i, e), row in zip(missing, ran)}
    at_a = [known.get((i, "at_lo")) or targets[i]["at_lo"] for i in range(n)]
    at_b = [known.get((i, "at_hi")) or targets[i]["at_hi"] for i in range(n)]
    fa = np.array([r["e_p_deg"] for r in at_a]) - goal
    fb = np.array([r["e_p_deg"] for r in at_b]) - goal
    closer = np.abs(fa) <= np.abs(fb)
    best = [at_a[i] if closer[i] else at_b[i] for i in range(n)]
    best_x = np.where(closer, a, b)
    best_f = np.where(closer, np.abs(fa), np.abs(fb))
    bracketed = (fa * fb <= 0) & np.isfinite(fa) & np.isfinite(fb)
    iterations = np.zeros(n, int)
    for _ in range(max_iterations):
        active = np.flatnonzero(bracketed & (best_f > tolerance) & (np.abs(b - a) > 1e-12))
        if active.size == 0:
            break
        x = b[active] - fb[active] * (b[active] - a[active]) / (fb[active] - fa[active])
        x = np.clip(x, np.minimum(a[active], b[active]), np.maximum(a[active], b[active]))
        rows = evaluate(list(active), x)
        for j, i in enumerate(active):
            fx = rows[j]["e_p_deg"] - goal[i]
            iterations[i] += 1
            if abs(fx) < best_f[i]:
                best[i], best_x[i], best_f[i] = rows[j], x[j], abs(fx)
            if fx * fb[i] < 0:
                a[i], fa[i] = b[i], fb[i]
            else:
                fa[i] *= 0.5  # Illinois: halve the value kept at the stale end
            b[i], fb[i] = x[j], fx
    return [
        {
            "phi": float(target["phi"]),
            "target_e_p_deg": float(goal[i]),
            "gamma_c": float(best_x[i]),
            "bracket": [float(target["lo"]), float(target["hi"])],
            "bracketed": bool(bracketed[i]),
            "converged": bool(bracketed[i] and best_f[i] <= tolerance),
            "residual_deg": float(best[i]["e_p_deg"] - goal[i]),
            "tolerance_deg": float(tolerance),
            "iterations": int(iterations[i]),
            "metrics": best[i],
        }
        for i, target in enumerate(targets)
    ]


def grid_bracket(gammas: Sequence[float], rows: Sequence[Mapping], target: float) -> dict:
    """The first cell of a Gamma_c grid (ascending) where e_p - target changes sign, with the
    runs at its ends; the whole grid (no sign change) otherwise."""
    f = np.array([r["e_p_deg"] for r in rows]) - target
    for i in range(len(gammas) - 1):
        if np.isfinite(f[i]) and np.isfinite(f[i + 1]) and f[i] * f[i + 1] <= 0:
            return {"lo": gammas[i], "hi": gammas[i + 1], "at_lo": rows[i], "at_hi": rows[i + 1]}
    return {"lo": gammas[0], "hi": gammas[-1], "at_lo": rows[0], "at_hi": rows[-1]}


def crossings(x: Sequence[float], y: Sequence[float], level: float) -> list[float]:
    """x where the piecewise-linear (in log x) curve y(x) crosses ``level``."""
    x, y = np.log(np.asarray(x, float)), np.asarray(y, float) - level
    out = []
    for i in range(len(x) - 1):
        if not (np.isfinite(y[i]) and np.isfinite(y[i + 1])):
            continue
        if y[i] == 0:
            out.append(float(np.exp(x[i])))
        elif y[i] * y[i + 1] < 0:
            out.append(float(np.exp(x[i] - y[i] * (x[i + 1] - x[i]) / (y[i + 1] - y[i]))))
    if len(y) and y[-1] == 0:
        out.append(float(np.exp(x[-1])))
    return out
