"""Derivative-free baselines at an equal simulation budget: CMA-ES (the ``cma`` library)
and a greedy random search. Both search the same unconstrained z as the gradient methods
(so the same boxes, Lyapunov bounds and dp/dsigma * T bound hold), start from the same point
(Table II), and evaluate each population in ONE batched call (``Objective.population``:
simulate_vmap with the gains batched). A population of P over n scenarios costs P n
simulations; a run stops before a population would exceed the budget.

CMA-ES draws from NumPy's global generator, seeded by ``cma`` from ``seed + 1`` (cma treats
seed 0 as "random"); the checkpoint stores the pickled strategy and that generator's state.
"""

from __future__ import annotations

import dataclasses
import math
import pickle
import time
from pathlib import Path

import numpy as np

import flexjax as fj

from ._checkpoint import load_checkpoint, save_checkpoint
from ._objective import Objective


@dataclasses.dataclass(frozen=True)
class SearchResult:
    """What :func:`cmaes` and :func:`random_search` return."""

    z: np.ndarray  # best point evaluated
    J: float
    history: list  # one dict per population: n_sims, J (population best), best_J
    n_sims: int
    wall_s: float
    method: str


def _population(objective: Objective, Z: np.ndarray):
    values, aux = objective.jitted.population(np.asarray(Z, dtype=np.float64))
    values = np.asarray(values, dtype=np.float64)
    return np.where(np.isfinite(values), values, objective.penalty), aux


def _row(n_sims, values, aux, best, i):
    mean_valid = np.asarray(aux["valid"])[i]
    rmse = np.asarray(aux["rmse"])[i][mean_valid]
    rmsv = np.asarray(aux["rmsv_V"])[i][mean_valid]
    return dict(
        n_sims=n_sims,
        J=float(values[i]),
        best_J=float(best),
        rmse=float(rmse.mean()) if rmse.size else math.nan,
        rmsv_V=float(rmsv.mean()) if rmsv.size else math.nan,
    )


def cmaes(
    objective: Objective,
    z0,
    budget: int,
    *,
    popsize: int = 16,
    sigma0: float = 0.5,
    seed: int = 0,
    checkpoint: str | Path | None = None,
    resume: bool = False,
    progress: bool = True,
) -> SearchResult:
    """CMA-ES (``cma.CMAEvolutionStrategy``, ask/tell) in z from ``z0`` with step ``sigma0``,
    within ``budget`` simulations."""
    import cma

    z0 = np.asarray(z0, dtype=np.float64)
    n = objective.n_scenarios
    cost = popsize * n
    if checkpoint is not None and resume and Path(checkpoint).exists():
        arrays, record = load_checkpoint(checkpoint)
        es = pickle.loads(arrays["es"].tobytes())
        np.random.set_state(pickle.loads(arrays["rng"].tobytes()))  # noqa: NPY002 (cma)
        best_z, best_J = arrays["best_z"], record["best_J"]
        history, n_sims = record["history"], record["n_sims"]
        wall0 = record.get("wall_s", 0.0)
    else:
        opts = {
            "popsize": popsize,
            "seed": seed + 1,
            "verbose": -9,
            "verb_log": 0,
            "verb_disp": 0,
            "tolfun": 0.0,
            "tolx": 0.0,
            "tolflatfitness": 10**9,
            "tolstagnation": 10**9,
        }
        es = cma.CMAEvolutionStrategy(z0, sigma0, opts)
        best_z, best_J, history, n_sims, wall0 = z0, math.inf, [], 0, 0.0
    start = time.perf_counter()
    total = max(budget // cost, 1)
    with fj.Progress(total, "cma-es", enabled=progress) as bar:
        bar.update(len(history), "(from checkpoint)" if history else "")
        while n_sims + cost <= budget:
            Z = np.asarray(es.ask(), dtype=np.float64)
            values, aux = _population(objective, Z)
            es.tell(list(Z), values.tolist())
            n_sims += cost
            i = int(np.argmin(values))
            if values[i] < best_J:
                best_J, best_z = float(values[i]), Z[i].copy()
            history.append(_row(n_sims, values, aux, best_J, i))
            if checkpoint is not None:
                save_checkpoint(
                    checkpoint,
                    {
                        "es": np.frombuffer(pickle.dumps(es), np.uint8),
                        "rng": np.frombuffer(pickle.dumps(np.random.get_state()), np.uint8),  # noqa: NPY002
                        "best_z": best_z,
                    },
                    {
                        "best_J": best_J,
                        "history": history,
                        "n_sims": n_sims,
                        "wall_s": wall0 + time.perf_counter() - start,
                    },
                )
            bar.update(1, f"best J {best_J:.4f} sims {n_sims}")
    wall = wall0 + time.perf_counter() - start
    return SearchResult(best_z, best_J, history, n_sims, wall, "cma-es")


def random_search(
    objective: Objective,
    z0,
    budget: int,
    *,
    popsize: int = 16,
    step: float = 0.5,
    shrink: float = 0.7,
    seed: int = 0,
    progress: bool = True,
) -> SearchResult:
    """Greedy random search: populations of ``popsize`` Gaussian perturbations (std ``step``
    in z) of the best point so far; the best member replaces it when better, else the step
    shrinks by ``shrink``. The first population contains ``z0`` itself. Deterministic for a
    seed; within ``budget`` simulations."""
    z0 = np.asarray(z0, dtype=np.float64)
    rng = np.random.default_rng(seed)
    n = objective.n_scenarios
    cost = popsize * n
    best_z, best_J, history, n_sims = z0, math.inf, [], 0
    start = time.perf_counter()
    with fj.Progress(max(budget // cost, 1), "random search", enabled=progress) as bar:
        while n_sims + cost <= budget:
            Z = best_z + step * rng.standard_normal((popsize, z0.size))
            if not history:
                Z[0] = z0
            values, aux = _population(objective, Z)
            n_sims += cost
            i = int(np.argmin(values))
            if values[i] < best_J:
                best_J, best_z = float(values[i]), Z[i].copy()
            else:
                step *= shrink
            history.append(_row(n_sims, values, aux, best_J, i))
            bar.update(1, f"best J {best_J:.4f} sims {n_sims}")
    return SearchResult(best_z, best_J, history, n_sims, time.perf_counter() - start, "random")
