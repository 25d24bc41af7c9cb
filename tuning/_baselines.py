"""Derivative-free baselines at an equal simulation budget: :func:`search` with a method,
:class:`CMAES` (the ``cma`` library) or :class:`RandomSearch` (greedy). Both search the same
unconstrained z as the gradient methods (so the same boxes, Lyapunov bounds and
dp/dsigma * T bound hold), start from the same point (Table II), and evaluate each population
in ONE batched call (``Objective.population``: simulate_vmap with the gains batched). A
population of P over n scenarios costs P n simulations; a run stops before a population would
exceed the budget.

A method is a frozen dataclass of its settings with the ask/tell interface :func:`search`
drives: ``init(z0) -> state``, ``ask(state, best_z, *, first) -> Z`` (popsize, d),
``tell(state, Z, values, *, improved) -> state``, and ``save(state)`` / ``load(arrays)`` for the
checkpoint (named arrays). The checkpoint records the fingerprint of the method's settings, the
objective and the start (``run_fingerprint``) and the budget; a resumed search refuses any
other one.

CMA-ES draws from NumPy's global generator, seeded by ``cma`` from ``seed + 1`` (cma treats
seed 0 as "random"); the checkpoint stores the pickled strategy and that generator's state.
"""

from __future__ import annotations

import dataclasses
import math
import pickle
import time
from pathlib import Path
from typing import NamedTuple

import jax
import numpy as np

import flexjax as fj

from ._checkpoint import RESTART, load_run, restore, run_fingerprint, save_checkpoint
from ._objective import Objective


@dataclasses.dataclass(frozen=True)
class SearchResult:
    """What :func:`search` returns."""

    z: np.ndarray  # best point evaluated
    J: float
    history: list  # one dict per population: n_sims, J (population best), best_J
    n_sims: int
    wall_s: float
    method: str


def _population(
    objective: Objective, Z: np.ndarray, members_per_call: int | None = None, share=False
):
    """J and aux of every member of ``Z``: in one batched call, or in calls of
    ``members_per_call`` members (the last padded with copies of the last member). With
    ``share`` and several processes (``jax.distributed``), each process makes its share of
    the calls (``flexjax.process_share``; default ``members_per_call``: ceil(P / N)) and
    every process gets every member's values (``flexjax.gather_rows``): each call is
    the one-process run's call with the same ``members_per_call``, so the values are the
    same bit for bit."""
    Z = np.asarray(Z, dtype=np.float64)
    n_proc = jax.process_count() if share else 1
    if members_per_call is None and n_proc == 1:
        values, aux = objective.jitted.population(Z)
    else:
        size = len(Z)
        per = members_per_call or -(-size // n_proc)
        calls = -(-size // per)
        parts = []
        for call in fj.process_share(calls) if n_proc > 1 else range(calls):
            index = np.minimum(np.arange(call * per, (call + 1) * per), size - 1)
            parts.append(jax.device_get(objective.jitted.population(Z[index])))
        rows = jax.tree.map(lambda *a: np.concatenate(a), *parts)
        rows = fj.gather_rows(rows) if n_proc > 1 else rows
        values, aux = jax.tree.map(lambda a: a[:size], rows)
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


def _check_method(method, *, popsize: int, positive: tuple[str, ...]) -> None:
    """``ValueError`` naming the field of a search method outside its range: ``popsize``
    an integer >= ``popsize``, ``seed`` an integer >= 0, the ``positive`` fields > 0."""
    kind = type(method).__name__
    for name, low in (("popsize", popsize), ("seed", 0)):
        value = getattr(method, name)
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
            raise ValueError(f"{kind}.{name} = {value!r}; allowed: an integer >= {low}")
    for name in positive:
        value = getattr(method, name)
        if not (isinstance(value, (int, float, np.number)) and math.isfinite(value) and value > 0):
            raise ValueError(f"{kind}.{name} = {value!r}; allowed: a finite number > 0")


@dataclasses.dataclass(frozen=True)
class CMAES:
    """CMA-ES (``cma.CMAEvolutionStrategy``, ask/tell) in z from ``z0`` with step ``sigma0``.

    Its state is the strategy object; it draws from NumPy's global generator, which the
    checkpoint stores with it.
    """

    popsize: int = 16  # points per population
    sigma0: float = 0.5  # initial step, in z
    seed: int = 0  # cma is seeded with seed + 1 (cma takes 0 as "random")
    label = "cma-es"  # progress label
    name = "cma-es"  # SearchResult.method

    def __post_init__(self):
        _check_method(self, popsize=2, positive=("sigma0",))

    def init(self, z0: np.ndarray):
        import cma

        opts = {
            "popsize": self.popsize,
            "seed": self.seed + 1,
            "verbose": -9,
            "verb_log": 0,
            "verb_disp": 0,
            "tolfun": 0.0,
            "tolx": 0.0,
            "tolflatfitness": 10**9,
            "tolstagnation": 10**9,
        }
        return cma.CMAEvolutionStrategy(z0, self.sigma0, opts)

    def ask(self, es, best_z: np.ndarray, *, first: bool) -> np.ndarray:
        return np.asarray(es.ask(), dtype=np.float64)

    def tell(self, es, Z: np.ndarray, values: np.ndarray, *, improved: bool):
        es.tell(list(Z), values.tolist())
        return es

    def save(self, es) -> dict:
        return {
            "es": np.frombuffer(pickle.dumps(es), np.uint8),
            "rng": np.frombuffer(pickle.dumps(np.random.get_state()), np.uint8),  # noqa: NPY002 (cma)
        }

    def load(self, arrays: dict):
        np.random.set_state(pickle.loads(arrays["rng"].tobytes()))  # noqa: NPY002 (cma)
        return pickle.loads(arrays["es"].tobytes())


class _Greedy(NamedTuple):
    """State of :class:`RandomSearch`."""

    rng: np.random.Generator  # draws the perturbations
    step: float  # their standard deviation, in z


@dataclasses.dataclass(frozen=True)
class RandomSearch:
    """Greedy random search: populations of ``popsize`` Gaussian perturbations (std ``step``
    in z) of the best point so far; the best member replaces it when better, else the step
    shrinks by ``shrink``. The first population contains ``z0`` itself. Deterministic for a
    seed."""

    popsize: int = 16  # points per population
    step: float = 0.5  # initial standard deviation of the perturbations, in z
    shrink: float = 0.7  # step factor after a population without improvement
    seed: int = 0  # seed of the perturbations' generator
    label = "random search"  # progress label
    name = "random"  # SearchResult.method

    def __post_init__(self):
        _check_method(self, popsize=1, positive=("step", "shrink"))

    def init(self, z0: np.ndarray) -> _Greedy:
        return _Greedy(rng=np.random.default_rng(self.seed), step=self.step)

    def ask(self, state: _Greedy, best_z: np.ndarray, *, first: bool) -> np.ndarray:
        Z = best_z + state.step * state.rng.standard_normal((self.popsize, best_z.size))
        if first:
            Z[0] = best_z  # z0
        return Z

    def tell(self, state: _Greedy, Z: np.ndarray, values: np.ndarray, *, improved: bool) -> _Greedy:
        return state if improved else state._replace(step=state.step * self.shrink)

    def save(self, state: _Greedy) -> dict:
        rng = np.frombuffer(pickle.dumps(state.rng.bit_generator.state), np.uint8)
        return {"rng": rng, "step": np.asarray(state.step, np.float64)}

    def load(self, arrays: dict) -> _Greedy:
        rng = np.random.default_rng(self.seed)
        rng.bit_generator.state = pickle.loads(arrays["rng"].tobytes())
        return _Greedy(rng=rng, step=float(arrays["step"]))


def search(
    objective: Objective,
    z0,
    budget: int,
    method: CMAES | RandomSearch,
    *,
    checkpoint: str | Path | None = None,
    resume: bool = False,
    progress: bool = True,
    members_per_call: int | None = None,
    share_processes: bool = False,
) -> SearchResult:
    """Minimise J from ``z0`` with ``method`` within ``budget`` simulations.

    Args:
        objective: J, evaluated one population per batched call.
        z0: start, shape (d,) (e.g. Table II: ``space.from_params(fj.preset())``).
        budget: simulations allowed; the run stops before a population would exceed it.
        method: :class:`CMAES`, :class:`RandomSearch` or ``GuidedSearch`` (its settings); a
            method with ``prepare`` also takes gradients, charged ``gradient_sims``.
        checkpoint: NPZ path written atomically after every population.
        resume: continue from ``checkpoint`` if it exists; a corrupt file or another
            search's (other method settings, objective, start or budget) raises ``ValueError``
            naming it.
        progress: print a progress line to stderr.
        members_per_call: evaluate each population in calls of this many members (default:
            all in one call).
        share_processes: with ``jax.distributed`` started, every process calls ``search``
            with the same arguments and the processes share the calls of every population
            (default ``members_per_call``: one share each); every process takes the same
            steps, and a run over N processes equals a one-process run with the same
            ``members_per_call`` bit for bit. Default False: each process runs a search of
            its own (as ``flexjax tune-study`` shares out its runs). With several processes
            each keeps its own checkpoint (``flexjax.process_checkpoint``).
    """
    if members_per_call is not None and not (
        isinstance(members_per_call, (int, np.integer))
        and not isinstance(members_per_call, bool)
        and members_per_call >= 1
    ):
        raise ValueError(
            f"members_per_call = {members_per_call!r}; allowed: None or an integer >= 1"
        )
    if checkpoint is not None:
        checkpoint = fj.process_checkpoint(checkpoint)
    z0 = np.asarray(z0, dtype=np.float64)
    cost = method.popsize * objective.n_scenarios
    gradient = hasattr(method, "prepare")  # a method that also takes gradients
    key = run_fingerprint(objective, z0, method)
    if checkpoint is not None:
        fj.check_checkpoint(checkpoint, what="checkpoint")
    if checkpoint is not None and resume and Path(checkpoint).exists():
        state, best_z, best_J, history, n_sims, wall0 = _resume(checkpoint, key, method, budget)
    else:
        state = method.init(z0)
        best_z, best_J, history, n_sims, wall0 = z0, math.inf, [], 0, 0.0
    start = time.perf_counter()
    with fj.Progress(max(budget // cost, 1), method.label, enabled=progress) as bar:
        if checkpoint is not None:
            bar.update(len(history), "(from checkpoint)" if history else "")
        while True:
            extra = method.gradient_sims(state, objective, best_z) if gradient else 0
            if n_sims + cost + extra > budget:
                break
            if extra:
                state, value = method.prepare(state, objective, best_z)
                n_sims += extra
                if value < best_J:
                    best_J = value
            Z = method.ask(state, best_z, first=not history)
            values, aux = _population(objective, Z, members_per_call, share_processes)
            i = int(np.argmin(values))
            improved = values[i] < best_J
            state = method.tell(state, Z, values, improved=improved)
            n_sims += cost
            if improved:
                best_J, best_z = float(values[i]), Z[i].copy()
            history.append(_row(n_sims, values, aux, best_J, i))
            history[-1]["wall_s"] = wall0 + time.perf_counter() - start
            if checkpoint is not None:
                save_checkpoint(
                    checkpoint,
                    {**method.save(state), "best_z": best_z},
                    {
                        "fingerprint": key,
                        "budget": budget,
                        "best_J": best_J,
                        "history": history,
                        "n_sims": n_sims,
                        "wall_s": wall0 + time.perf_counter() - start,
                    },
                )
            bar.update(1, f"best J {best_J:.4f} sims {n_sims}")
    wall = wall0 + time.perf_counter() - start
    return SearchResult(best_z, best_J, history, n_sims, wall, method.name)


def _resume(path, key: str, method, budget: int):
    """``(state, best_z, best_J, history, n_sims, wall_s)`` of the checkpoint at ``path``,
    written by the same search (fingerprint ``key``, same ``budget``)."""
    arrays, record = load_run(path, key, budget=budget)
    try:
        state = method.load(arrays)
    except Exception as exc:  # an unpickling error of any kind: the file is not usable
        raise ValueError(
            f"checkpoint {path}: the {method.name} state cannot be read ({exc!r}); {RESTART}"
        ) from None
    (best_z,) = restore(path, arrays, ["best_z"])
    best_J, history, n_sims = restore(path, record, ("best_J", "history", "n_sims"))
    return state, best_z, best_J, history, n_sims, record.get("wall_s", 0.0)
