"""The identification's Jacobian (``flexjax bench identify``): exact forward mode against a
2-point finite-difference Jacobian (the way Simulink Design Optimization and ``nlgreyest``
fit grey-box models), on one problem: the recovery study's seed (``--seed``), its
closed-loop and open-loop traces made by the NumPy reference, 8 free parameters.

Rows, each with final cost, largest relative error to truth, iterations, simulations and
wall clock (compilation apart: every program is compiled and run once before the clock):

* ``flexjax identify``: the whole fit (multiple then single shooting, the wall's search,
  LM on the exact Jacobian, the noise levels re-read, LM again);
* ``exact LM, joint`` / ``scipy 2-point, joint``: the joint descent alone, from the point
  the search ends at, on the same residual (both traces, the noise levels that the fit
  ended with): ``flexjax``'s LM on the exact Jacobian, and ``scipy.optimize.least_squares``
  (trf, the same bounds) on the same simulator with ``jac="2-point"``;
* ``scipy 2-point, from the preset``: the same least squares from the start, without the
  stages (how such a tool is used).

    python -m experiments.bench identify [--seed 3] [--json PATH]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import jax
import numpy as np

import flexjax as fj

from ..common import enable_x64
from ..options import count
from .machine import load_average, log, machine
from .tables import report
from .widths import _cpu


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seed", type=count(0, 10**6), default=3, help="the study's seed")
    parser.add_argument("--json", type=Path, metavar="PATH", help="also write the rows as JSON")
    parser.add_argument("--max-evaluations", type=count(10), default=2000,
                        help="scipy's max_nfev (simulations of each trace)")  # fmt: skip


class Residual:
    """The weighted output error of the traces at fit coordinates z, by primal simulations
    (``fj.simulate_trace``: the closed loop, or the plant replayed; jitted once), weighed as
    the fit weighs it (encoder runs, the fit's final noise levels)."""

    def __init__(self, result: fj.Identification, experiments):
        self.result, self.experiments = result, experiments
        self.free = result.free
        self.config = result.config.replace(fractional="soe")
        self.weights = []
        for e, fit in zip(experiments, result.traces):
            channels = list(fit.noise)
            w = np.ones((len(channels), e.trace.n))
            w[0] = fj.run_weights(e.trace.theta_l)  # each run of equal readings counted once
            sigma = np.array([fit.noise[c] for c in channels])
            self.weights.append((channels, np.sqrt(w) / sigma[:, None]))
        self.simulations = 0

    def params(self, z):
        params = self.result.params
        for p, v in zip(self.free, _values(self.free, z)):
            group = getattr(params, p.group)
            params = params.replace(**{p.group: group.replace(**{p.field: v})})
        return params

    def __call__(self, z) -> np.ndarray:
        params = self.params(z)
        out = []
        for e, (channels, scale) in zip(self.experiments, self.weights):
            model = fj.simulate_trace(params, e, self.config)
            self.simulations += 1
            y = np.stack([getattr(e.trace, c) for c in channels])
            out.append(((y - np.stack([model[c] for c in channels])) * scale).ravel())
        return np.concatenate(out)


def _z(free, values) -> np.ndarray:
    return np.array([np.log(v) if p.log else v / p.scale for p, v in zip(free, values)])


def _values(free, z) -> list[float]:
    return [float(np.exp(v)) if p.log else float(v * p.scale) for p, v in zip(free, z)]


def _error(values: dict, truth: fj.Params) -> float:
    worst = 0.0
    for name, v in values.items():
        group, field = name.split(".")
        true = float(getattr(getattr(truth, group), field))
        worst = max(worst, abs(v / true - 1.0))
    return worst


def run(args: argparse.Namespace) -> int:
    from scipy.optimize import least_squares

    from ..identify.truth import K_E, V_E, reference_traces, true_arm

    WALL = {"environment.k_e": K_E, "environment.v_e": V_E}  # noqa: N806

    enable_x64()
    truth = true_arm(args.seed)
    closed, opened, _ = reference_traces(truth, args.seed)
    experiments = [closed, opened]
    log(f"devices: {jax.devices()}; load average {load_average()}")
    fj.identify(experiments)  # compiles every program of the fit (not timed)
    began = time.perf_counter()
    result = fj.identify(experiments)
    whole_s = time.perf_counter() - began
    names = [p.name for p in result.free]
    rows = [dict(method="flexjax identify (all stages, exact Jacobian)", cost=result.cost,
                 error=_error({e.name: e.estimate for e in result.estimates}, truth),
                 iterations=result.stats["iterations"],
                 simulations=result.stats["simulations"], wall_s=whole_s)]  # fmt: skip
    stages = {s["stage"]: s for s in result.stats["stages"]}
    searched = stages.get("search", stages.get("plant"))["values"]
    z_search = _z(result.free, searched)
    residual = Residual(result, experiments)
    residual(z_search)  # compile the primal programs
    lower, upper = (np.array(b) for b in zip(*(p.z_bounds() for p in result.free)))
    rows[0]["cost"] = float(np.sum(residual(result.z) ** 2))
    joint = [stages[s] for s in ("joint", "noise")]
    before = stages.get("search", stages.get("plant"))["simulations_so_far"]
    rows.append(dict(method="flexjax LM, exact Jacobian, joint (from the search)",
                     cost=rows[0]["cost"], error=rows[0]["error"],
                     iterations=sum(s["iterations"] for s in joint),
                     simulations=joint[-1]["simulations_so_far"] - before,
                     wall_s=sum(s["wall_s"] for s in joint)))  # fmt: skip

    def scipy_row(label, z0):
        residual.simulations = 0
        began = time.perf_counter()
        fit = least_squares(residual, z0, jac="2-point", bounds=(lower, upper), method="trf",
                            max_nfev=args.max_evaluations, x_scale="jac")  # fmt: skip
        wall = time.perf_counter() - began
        values = dict(zip(names, _values(result.free, fit.x)))
        return dict(method=label, cost=float(np.sum(residual(fit.x) ** 2)),
                    error=_error(values, truth), iterations=int(fit.nfev),
                    simulations=residual.simulations - 1, wall_s=wall,
                    status=fit.message)  # fmt: skip

    rows.append(scipy_row("scipy least_squares 2-point, joint (from the search)", z_search))
    rows.append(scipy_row("scipy least_squares 2-point, from the preset",
                          _z(result.free, [p.start for p in result.free])))  # fmt: skip
    # the same wall clock as the whole fit, spent on 2-point fits from random starts (the
    # plant 10-30 % from the preset, the wall log-uniform over its ranges), the best kept
    rng = np.random.default_rng(args.seed)
    best, began, tries, sims = None, time.perf_counter(), 0, 0
    while time.perf_counter() - began < whole_s:
        start = [p.start * (1 + rng.choice([-1, 1]) * rng.uniform(0.1, 0.3))
                 if p.group == "plant" else
                 float(np.exp(rng.uniform(*np.log(WALL[p.name]))))
                 for p in result.free]  # fmt: skip
        row = scipy_row("", _z(result.free, start))
        tries, sims = tries + 1, sims + row["simulations"]
        best = row if best is None or row["cost"] < best["cost"] else best
    rows.append(best | dict(method=f"scipy 2-point, {tries} random starts, same wall clock",
                            simulations=sims, wall_s=time.perf_counter() - began))  # fmt: skip
    lines = [f"identification bench, seed {args.seed}: 8 free parameters, 2 traces of 10 s "
             "(compile apart)",
             f"{'method':<58} {'cost':>10} {'max rel err':>12} {'iter/nfev':>9} "
             f"{'sims':>7} {'wall s':>8}"]  # fmt: skip
    for r in rows:
        lines.append(f"{r['method']:<58} {r['cost']:>10.6g} {r['error']:>12.3g} "
                     f"{r['iterations']:>9d} {r['simulations']:>7d} "
                     f"{r['wall_s']:>8.2f}")  # fmt: skip
    out = dict(seed=args.seed, rows=rows, machine=machine() | _cpu(), dtype="float64",
               load_average=load_average())  # fmt: skip
    report("\n".join(lines), out, args.json)
    return 0
