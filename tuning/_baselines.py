"""Derivative-free baselines at an equal simulation budget: :func:`search` with a method,
:class:`CMAES` (the ``cma`` library) or :class:`RandomSearch` (greedy). Both search the same
unconstrained z as the gradient methods (so the same boxes, Lyapunov bounds and
dp/dsigma * T bound hold), start from the same point (Table II), and evaluate each population
in ONE batched call (``Objective.population``, over the cores where wide: tuning/_threads.py).
A population of P over n scenarios costs P n simulations; a run stops before it would exceed
the budget.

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

import contextlib
import dataclasses
import math
import os
import pickle
import time
from pathlib import Path
from typing import NamedTuple

import jax
import numpy as np

import flexjax as fj

from ._checkpoint import RESTART, charged, load_run, restore, run_fingerprint, save_checkpoint
from ._cma import import_cma
from ._objective import Objective
from ._threads import population as threaded_population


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
        values, aux = threaded_population(objective, Z)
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
        if not fj.is_integer(value) or value < low:
            raise ValueError(f"{kind}.{name} = {value!r}; allowed: an integer >= {low}")
    for name in positive:
        value = getattr(method, name)
        if not (fj.is_real(value) and math.isfinite(value) and value > 0):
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
        return import_cma().CMAEvolutionStrategy(z0, self.sigma0, opts)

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
    run = _Run(objective, z0, budget, method, checkpoint=checkpoint, resume=resume)
    with fj.Progress(run.total, method.label, enabled=progress) as bar:
        if run.restored:
            bar.update(run.restored, "(from checkpoint)")
        Z = run.start()
        while Z is not None:
            values, aux = _population(objective, Z, members_per_call, share_processes)
            Z = run.tell(values, aux)
            bar.update(1, run.note())
    return run.result()


def _check_budget(budget, method, cost: int, gradient: int, n_scenarios: int) -> None:
    """``ValueError`` naming the method, the budget and the minimum unless ``budget`` pays
    for one population (and the gradient taken before it)."""
    minimum = cost + gradient
    whole = fj.is_integer(budget)
    if whole and budget >= minimum:
        return
    parts = f"one population of {method.popsize} x {n_scenarios} scenario(s)"
    if gradient:
        parts += f" and one gradient ({gradient} simulations)"
    raise ValueError(
        f"budget = {budget!r}: {method.name} needs at least {minimum} simulations ({parts}); "
        f"allowed: an integer >= {minimum}"
    )


def check_budget(objective: Objective, z0, budget, method) -> None:
    """``ValueError`` naming the method, the budget and the minimum unless ``budget`` pays
    for ``method``'s first population (and its gradient) from ``z0``; no simulation, and
    NumPy's global generator is left as it was."""
    saved = np.random.get_state()  # noqa: NPY002 (cma seeds it)
    try:
        _Run(objective, z0, budget, method)
    finally:
        np.random.set_state(saved)  # noqa: NPY002


class _Run:
    """One search as a sequence of populations (what :func:`search` and
    :func:`search_lockstep` drive): ``start()`` and ``tell(values, aux)`` return the next
    population to evaluate, or None when the budget cannot pay for another; the method's
    gradients (``prepare``) are taken in between, the checkpoint written after each
    population."""

    def __init__(self, objective, z0, budget, method, *, checkpoint=None, resume=False):
        if checkpoint is not None:
            checkpoint = fj.process_checkpoint(checkpoint)
        self.objective, self.budget, self.method = objective, budget, method
        self.checkpoint = checkpoint
        self.z0 = z0 = np.asarray(z0, dtype=np.float64)
        self.cost = method.popsize * objective.n_scenarios
        self.gradient = hasattr(method, "prepare")  # a method that also takes gradients
        self.key = run_fingerprint(objective, z0, method)
        if checkpoint is not None:
            fj.check_checkpoint(checkpoint, what="checkpoint")
        self.rng_state = None  # NumPy's global generator as this run left it (cma draws from it)
        with self._own_rng():
            if checkpoint is not None and resume and Path(checkpoint).exists():
                restored = _resume(checkpoint, self.key, method, budget, charged(objective))
                self.state, self.best_z, self.best_J, self.history, self.n_sims, self.wall0 = (
                    restored
                )
            else:
                self.state = method.init(z0)
                self.best_z, self.best_J, self.history, self.n_sims, self.wall0 = (
                    z0, math.inf, [], 0, 0.0,
                )  # fmt: skip
        if not self.history:  # a fresh run: the budget must pay for its first population
            with self._own_rng():
                first = method.gradient_sims(self.state, objective, z0) if self.gradient else 0
            _check_budget(budget, method, self.cost, first, objective.n_scenarios)
        self.restored = len(self.history) if checkpoint is not None else 0
        self.total = max(budget // self.cost, 1)
        self.Z = None
        self.clock = time.perf_counter()
        self.attributed = None  # side by side: the seconds charged to this run (wall_s)

    @contextlib.contextmanager
    def _own_rng(self):
        """NumPy's global generator in this run's state while the method runs (runs side by
        side do not draw from each other's stream; alone, a no-op)."""
        if self.rng_state is not None:
            np.random.set_state(self.rng_state)  # noqa: NPY002 (cma)
        try:
            yield
        finally:
            self.rng_state = np.random.get_state()  # noqa: NPY002 (cma)

    def start(self):
        """The first population to evaluate (None: the budget pays for none)."""
        self.clock = time.perf_counter()
        with self._own_rng():
            return self._next()

    def _next(self):
        method, objective = self.method, self.objective
        extra = method.gradient_sims(self.state, objective, self.best_z) if self.gradient else 0
        if self.n_sims + self.cost + extra > self.budget:
            self.Z = None
            return None
        if extra:
            began = time.perf_counter()
            self.state, value = method.prepare(self.state, objective, self.best_z)
            if self.attributed is not None:
                self.attributed += time.perf_counter() - began
            self.n_sims += extra
            if value < self.best_J:
                self.best_J = value
        self.Z = method.ask(self.state, self.best_z, first=not self.history)
        return self.Z

    def tell(self, values, aux):
        """Take the population's values; the next population (None: done)."""
        with self._own_rng():
            return self._tell(values, aux)

    def _tell(self, values, aux):
        Z = self.Z
        i = int(np.argmin(values))
        improved = values[i] < self.best_J
        self.state = self.method.tell(self.state, Z, values, improved=improved)
        self.n_sims += self.cost
        if improved:
            self.best_J, self.best_z = float(values[i]), Z[i].copy()
        self.history.append(_row(self.n_sims, values, aux, self.best_J, i))
        self.history[-1]["wall_s"] = self.wall_s()
        if self.checkpoint is not None:
            save_checkpoint(
                self.checkpoint,
                {**self.method.save(self.state), "best_z": self.best_z},
                {
                    "fingerprint": self.key,
                    "charged": charged(self.objective),
                    "budget": self.budget,
                    "best_J": self.best_J,
                    "history": self.history,
                    "n_sims": self.n_sims,
                    "wall_s": self.wall_s(),
                },
            )
        return self._next()

    def wall_s(self) -> float:
        """Seconds this run has taken: alone, its elapsed time; side by side, its own
        gradients plus its share of each batched call (its rows over the live rows)."""
        if self.attributed is not None:
            return self.wall0 + self.attributed
        return self.wall0 + time.perf_counter() - self.clock

    def note(self) -> str:
        return f"best J {self.best_J:.4f} sims {self.n_sims}"

    def result(self) -> SearchResult:
        return SearchResult(
            self.best_z, self.best_J, self.history, self.n_sims, self.wall_s(), self.method.name
        )


def search_lockstep(
    objective: Objective,
    z0,
    budget: int,
    methods,
    *,
    checkpoints=None,
    resume: bool = False,
    progress: bool = True,
    label: str = "lockstep",
) -> list[SearchResult]:
    """:func:`search` of every method of ``methods`` side by side, from the same ``z0`` with
    the same ``budget``: at each round, the populations of every run not yet done are
    evaluated in ONE batched call (as wide as all the runs' populations together, the rows of
    the runs already done filled with copies, so one executable serves every round), then
    each run takes its rows. Each run is the run :func:`search` makes with that method: the
    rows of a batched call do not depend on each other, so the same points and J to rounding
    (bit for bit where XLA compiles the wider batch's rows with the same kernels, as for the
    three 16-member searches of ``flexjax tune``; up to 1 ulp measured elsewhere; tested).
    Each run keeps its own checkpoint (``checkpoints``: a path or None per method; ``resume``
    continues each).

    A run's ``wall_s`` (and its history's) is what it is charged: its own gradients plus, of
    each batched call, the share of its rows among the rows of the runs not yet done.
    """
    methods = list(methods)
    if not methods:
        raise ValueError("methods = []; allowed: one search method or more")
    for method in methods:
        if not all(hasattr(method, a) for a in ("popsize", "init", "ask", "tell", "name")):
            raise ValueError(
                f"methods: {method!r} is not a search method; allowed: tuning.GuidedSearch, "
                "RandomSearch, CMAES or GradientCMAES instances"
            )
    checkpoints = [None] * len(methods) if checkpoints is None else list(checkpoints)
    if len(checkpoints) != len(methods):
        raise ValueError(
            f"checkpoints: {len(checkpoints)} paths for {len(methods)} methods; allowed: one "
            "per method (None: none)"
        )
    given = [os.path.realpath(c) for c in checkpoints if c is not None]
    shared = sorted({c for c in given if given.count(c) > 1})
    if shared:
        raise ValueError(
            f"checkpoints: {shared[0]} is given to more than one run (each would overwrite the "
            "other's); allowed: one path per run, or None"
        )
    runs = [
        _Run(objective, z0, budget, m, checkpoint=c, resume=resume)
        for m, c in zip(methods, checkpoints)
    ]
    widths = [m.popsize for m in methods]
    offsets = np.cumsum([0, *widths])
    total = max(r.total - r.restored for r in runs)
    for run in runs:
        run.attributed = 0.0
    with fj.Progress(max(total, 1), label, enabled=progress) as bar:
        pending = [r.start() for r in runs]
        while any(Z is not None for Z in pending):
            live = sum(w for Z, w in zip(pending, widths) if Z is not None)
            filler = next(Z for Z in pending if Z is not None)[-1]
            rows = [
                Z if Z is not None else np.broadcast_to(filler, (w, filler.size))
                for Z, w in zip(pending, widths)
            ]
            began = time.perf_counter()
            values, aux = _population(objective, np.concatenate(rows))
            aux = jax.device_get(aux)
            call_s = time.perf_counter() - began
            for i, run in enumerate(runs):
                if pending[i] is None:
                    continue
                run.attributed += call_s * widths[i] / live
                part = slice(offsets[i], offsets[i + 1])
                pending[i] = run.tell(values[part], {k: v[part] for k, v in aux.items()})
            bar.update(1, " ".join(f"{r.method.name} {r.best_J:.4f}" for r in runs))
    return [r.result() for r in runs]


def _resume(path, key: str, method, budget: int, settings: dict | None = None):
    """``(state, best_z, best_J, history, n_sims, wall_s)`` of the checkpoint at ``path``,
    written by the same search (fingerprint ``key``, same ``budget``; ``settings``: what
    the run is charged, named where it differs)."""
    arrays, record = load_run(path, key, charged=settings, budget=budget)
    try:
        state = method.load(arrays)
    except Exception as exc:  # an unpickling error of any kind: the file is not usable
        raise ValueError(
            f"checkpoint {path}: the {method.name} state cannot be read ({exc!r}); {RESTART}"
        ) from None
    (best_z,) = restore(path, arrays, ["best_z"])
    best_J, history, n_sims = restore(path, record, ("best_J", "history", "n_sims"))
    return state, best_z, best_J, history, n_sims, record.get("wall_s", 0.0)
