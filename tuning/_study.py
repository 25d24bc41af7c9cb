"""The tuning study: every method on every problem from the same start (Table II), with the
same simulation budget, over several seeds (``run_study``; ``flexjax tune-study``).

Problems (:func:`problem`):

- ``nominal_pd_mu``: the six default gains of PD^mu (d = 6) on the nominal scenario;
- ``scheduled_pd_mu``: the same six gains scheduled over the 10 s run with K = 8 knots
  (``flexjax.Schedule``, d = 48), every knot in the same Lyapunov-safe box;
- ``robust_pd_mu``: d = 6 on 8 seeded training scenarios (mean J), the disjoint held-out
  batch of 64 reported too;
- ``scheduled_d<d>``: the scheduled problem with d / 6 knots (the dimension sweep, d = 6,
  12, 24, 48, 96; ``"sweep"`` names all five).

Every problem tunes on the exact model with full memory (``fractional="soe"``: the GL sums of
full memory to ~1e-11, in O(1) work per step) and every reported J is re-evaluated with the
direct full-memory GL sums (``fractional="gl"``). Gradients use the cheaper mode of the
measured cost model (``choose_mode``). Budgets are counted in simulations of that model
(``tuning/_cost.py``: a gradient is charged its measured wall clock), and every run records
its wall clock and its trace of best J against simulations and seconds.

Methods (:data:`METHODS`): ``adam`` (the plain gradient, :func:`optimize`), ``guided``
(:class:`GuidedSearch`), ``gradient-cma-es`` (:class:`GradientCMAES`) use gradients;
``random`` (:class:`RandomSearch`, which is ``guided`` with the gradient switched off, bit for
bit) and ``cma-es`` (:class:`CMAES`, ``gradient-cma-es`` without the gradient) do not.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

import flexjax as fj

from ._baselines import CMAES, RandomSearch, search
from ._cost import choose_mode
from ._evaluate import evaluate, friction_regime, series_of, step_check
from ._gradient_cma import GradientCMAES
from ._guided import GuidedSearch
from ._objective import Objective
from ._optimize import Settings, optimize
from ._price import priced
from ._scenarios import held_out_batch, training_batch
from ._space import Space

PROBLEMS = ("nominal_pd_mu", "scheduled_pd_mu", "robust_pd_mu")
SWEEP = tuple(f"scheduled_d{d}" for d in (6, 12, 24, 48, 96))
DEFAULT_BUDGET = {"nominal_pd_mu": 1024, "scheduled_pd_mu": 1024, "robust_pd_mu": 4096}
SWEEP_BUDGET = 1024
METHODS = ("adam", "guided", "quasi-newton", "gradient-cma-es", "random", "cma-es")
STUDY_METHODS = ("adam", "quasi-newton", "random", "cma-es")  # the study's default
USES_GRADIENT = {"adam": True, "guided": True, "gradient-cma-es": True, "random": False}
USES_GRADIENT["quasi-newton"] = True
QUASI_NEWTON_MEMORY = 10  # pairs of the quasi-Newton line (GuidedSearch.memory)
USES_GRADIENT["cma-es"] = False
TUNING_CONFIG = fj.Config(fractional="soe")  # exact switches, full memory
REPORT_CONFIG = fj.Config(fractional="gl")  # the direct GL sums, full memory
# Plant substeps per 1 ms sample where one is not converged within 1e-4: the robust
# problem's training batch holds a stiff, lightly damped wall (k_e ~ 800 N/m, v_e ~ 0.1)
# on which the tip bounces, and its tuned sets moved J by up to 4.4e-4 from K = 1 to 2
# (4.7e-5 from 2 to 4; flexjax convergence).
PLANT_SUBSTEPS = {"robust_pd_mu": 2}
# A tuned set "chatters" when the total variation of its voltage per second exceeds this
# multiple of Table II's on the same scenarios (Table II: 0.23 V/s on the nominal scenario; a
# smooth tuned transient adds a little, a command switching at high frequency adds V/s).
CHATTER_FLAG = 2.0


@dataclasses.dataclass(frozen=True, eq=False)
class Problem:
    """One tuning problem: its space, objective, start and budget (simulations)."""

    name: str
    space: Space
    objective: Objective
    budget: int
    held_out: fj.Params | None = None  # scenarios reported beside the training J

    @property
    def z0(self) -> np.ndarray:
        return self.space.from_params(fj.preset("paper"))

    @property
    def dimension(self) -> int:
        return self.space.dim


def problem_names(names) -> list[str]:
    """``names`` with ``"sweep"`` expanded; ``ValueError`` for an unknown name."""
    out = []
    for name in names:
        expanded = SWEEP if name == "sweep" else (name,)
        for item in expanded:
            if item not in PROBLEMS + SWEEP:
                raise ValueError(
                    f"unknown problem {item!r}; allowed: {list(PROBLEMS)}, 'sweep' or {list(SWEEP)}"
                )
            if item not in out:
                out.append(item)
    return out


def problem(name: str, budget: int | None = None) -> Problem:
    """The problem ``name`` (see the module docstring) with its default budget or ``budget``."""
    (name,) = problem_names([name])
    base = fj.preset("paper")
    held_out = None
    if name == "nominal_pd_mu":
        space, params = Space.create(), base
    elif name == "robust_pd_mu":
        space, params = Space.create(), training_batch(base, 8, seed=1).params
        held_out = held_out_batch(base).params
    else:
        d = 48 if name == "scheduled_pd_mu" else int(name.removeprefix("scheduled_d"))
        space, params = Space.create(knots=d // 6), base
    n = 8 if name == "robust_pd_mu" else 1
    config = TUNING_CONFIG.replace(substeps=PLANT_SUBSTEPS.get(name, 1))
    objective = Objective(space, config, params, mode=choose_mode(n, space.dim))
    default = DEFAULT_BUDGET.get(name, SWEEP_BUDGET)
    return Problem(name, space, objective, int(budget or default), held_out)


def with_objective(prob: Problem, **changes) -> Problem:
    """``prob`` with its objective's fields changed (e.g. ``chatter_weight=1e-3``)."""
    return dataclasses.replace(prob, objective=prob.objective.replace(**changes))


def priced_problem(prob: Problem, cache=True) -> tuple[Problem, dict]:
    """``prob`` with its gradient's price measured on this machine (:func:`tuning.priced`,
    cached per machine), and the price's record."""
    objective, record = priced(prob.objective, prob.z0, cache=cache)
    return dataclasses.replace(prob, objective=objective), record


def _method(name: str, seed: int):
    if name == "guided":
        return GuidedSearch(seed=seed)
    if name == "quasi-newton":
        return GuidedSearch(seed=seed, memory=QUASI_NEWTON_MEMORY)
    if name == "gradient-cma-es":
        return GradientCMAES(seed=seed)
    if name == "random":
        return RandomSearch(seed=seed)
    if name == "cma-es":
        return CMAES(seed=seed)
    raise ValueError(f"unknown method {name!r}; allowed: {list(METHODS)}")


def _trace_of_search(result) -> list:
    return [[row["n_sims"], row["wall_s"], row["best_J"]] for row in result.history]


def _trace_of_optimize(result) -> list:
    best, trace = math.inf, []
    for row in result.history:
        best = min(best, row["J"])
        trace.append([row["n_sims"], row["wall_s"], best])
    return trace


def run_method(prob: Problem, method: str, seed: int, budget: int | None = None) -> dict:
    """One run: ``{"seed", "J", "rmse", "rmsv_V", "sims", "wall_s", "trace", "gains", ...}``;
    J, RMSE and RMSV on the exact model with the direct full-memory GL sums."""
    budget = prob.budget if budget is None else int(budget)
    start = time.perf_counter()
    if method == "adam":
        per = prob.objective.gradient_sims
        settings = Settings(iters=max(budget // per, 1), patience=None, budget=budget)
        result = optimize(prob.objective, prob.z0, settings, progress=False)
        z, sims, trace = result.z, result.n_sims, _trace_of_optimize(result)
        extra = {"n_gradients": result.n_iters}
    else:
        result = search(prob.objective, prob.z0, budget, _method(method, seed), progress=False)
        z, sims, trace = result.z, result.n_sims, _trace_of_search(result)
        extra = {}
    wall = time.perf_counter() - start
    params = fj.preset("paper") if prob.held_out is None else prob.objective.params
    substeps = prob.objective.config.substeps
    report = evaluate(prob.space, z, params, REPORT_CONFIG.replace(substeps=substeps))
    run = {
        "seed": int(seed),
        "J": report["J"],
        "rmse": report["rmse"],
        "rmsv_V": report["rmsv_V"],
        "chatter_V_per_s": report["chatter_V_per_s"],
        "sims": int(sims),
        "wall_s": wall,
        "J_tuning": float(trace[-1][2]) if trace else math.nan,
        "trace": trace,
        "gains": prob.space.values_float(z),
        **extra,
    }
    if prob.held_out is None:
        series = series_of(prob.space, z, params, REPORT_CONFIG.replace(substeps=substeps))
        run["regime"] = friction_regime(series, REPORT_CONFIG.dt)
    steps = step_check(prob.space, z, params, prob.objective.config)
    run["step_check"] = {k: v for k, v in steps.items() if k != "J"}
    try:
        fj.check_lyapunov(prob.space.apply(np.asarray(z, np.float64), params).gains)
        run["lyapunov"] = True
    except ValueError:
        run["lyapunov"] = False
    if prob.held_out is not None:
        held = evaluate(prob.space, z, prob.held_out, REPORT_CONFIG.replace(substeps=substeps))
        run["held_out"] = {"J_mean": held["J"], "J_worst": held["J_worst"], "n": held["n"]}
    return run


def table_ii(prob: Problem) -> dict:
    """J, RMSE, RMSV and the chattering measure of the start (Table II) on ``prob``'s
    scenarios (the reference every tuned set's chattering is flagged against)."""
    params = prob.objective.params
    config = REPORT_CONFIG.replace(substeps=prob.objective.config.substeps)
    report = evaluate(prob.space, prob.z0, params, config)
    keys = ("J", "rmse", "rmsv_V", "chatter_V_per_s")
    return {k: report[k] for k in keys}


def best_at(trace: list, wall_s: float) -> float:
    """The best J a run had reached within ``wall_s`` seconds (inf before its first point)."""
    reached = [j for _, t, j in trace if t <= wall_s]
    return min(reached) if reached else math.inf


def summarize_problem(entry: dict) -> dict:
    """Median J, regret (median J - J*) at the end and at equal wall clock, per method."""
    methods = entry["methods"]
    walls = [np.median([r["wall_s"] for r in m["runs"]]) for m in methods.values() if m["runs"]]
    equal = float(min(walls)) if walls else math.nan
    best = entry.get("reference_J", math.inf)
    out = {"equal_wall_s": equal, "methods": {}}
    for name, m in methods.items():
        if not m["runs"]:
            continue
        J = np.array([r["J"] for r in m["runs"]])
        at_equal = np.array([best_at(r["trace"], equal) for r in m["runs"]])
        out["methods"][name] = {
            "median_J": float(np.median(J)),
            "min_J": float(J.min()),
            "max_J": float(J.max()),
            "regret": float(np.median(J) - best),
            "median_tuning_J_at_equal_wall": float(np.median(at_equal)),
            "median_wall_s": float(np.median([r["wall_s"] for r in m["runs"]])),
        }
        chatter = [r["chatter_V_per_s"] for r in m["runs"] if "chatter_V_per_s" in r]
        if chatter:
            limit = CHATTER_FLAG * entry.get("table_ii", {}).get("chatter_V_per_s", math.inf)
            out["methods"][name].update(
                median_chatter_V_per_s=float(np.median(chatter)),
                n_chattering=int(sum(c > limit for c in chatter)),
            )
    return out
