"""Gradient-based tuning: an optax loop over the unconstrained z, with a progress line,
early stopping, an atomic checkpoint per iteration and bitwise-identical resume.

- ``"adam"`` (default): ``clip_by_global_norm(clip)`` then Adam, learning rate constant or
  cosine-decayed to ``lr_final_fraction * learning_rate``. Each iteration costs one gradient.
- ``"lbfgs"``: ``optax.lbfgs`` with its zoom line search. The line search differentiates J with
  ``jax.value_and_grad``; J is wrapped in a ``custom_vjp`` whose rule is the objective's own
  gradient (forward mode by default), so it does not fall back to reverse mode. Every
  line-search step is a gradient and is counted (``info.num_linesearch_steps``); reporting
  RMSE/RMSV at each iterate costs one more primal, counted too.

The loop keeps the best iterate (Adam is not monotone). An Adam iterate on which more scenarios
diverge than on the best point is rejected: the run restarts from the best point with half the
step (``Settings.guard``; ``Settings.monotone`` rejects every increase of J the same way).
One jitted step serves every iteration (traced once: ``TuneResult.n_traces``). After each
iteration the whole loop state (z, optimiser state, best point, counters, history) is written
atomically; ``resume=True`` restores it and continues with bitwise identical numbers (same
machine and software), because the step is a pure function of that state. A run interrupted
at any instant leaves the last checkpoint valid.
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

import flexjax as fj

from ._checkpoint import RESTART, load_run, restore, run_fingerprint, save_checkpoint
from ._cost import value_sims
from ._objective import Objective, summary

OPTIMIZERS = ("adam", "lbfgs")
SCHEDULES = ("constant", "cosine")


@dataclasses.dataclass(frozen=True)
class Settings:
    """Static choices of a gradient-tuning run.

    Attributes:
        optimizer: "adam" or "lbfgs".
        iters: maximum number of iterations.
        learning_rate: Adam's step (in z, the logit of the position in each box).
        schedule: "constant" or "cosine" (decays to ``lr_final_fraction`` of it at ``iters``).
        lr_final_fraction: final learning rate of the cosine schedule, relative.
        clip: global-norm clipping of the gradient before Adam (None: off).
        patience: stop when the best J has not improved by a relative ``min_delta`` for this
            many iterations (None: never).
        min_delta: relative improvement that counts as progress.
        budget: stop before the simulation count would exceed this (None: no budget).
        lbfgs_memory: L-BFGS history size.
        max_linesearch_steps: at most this many line-search steps (gradients) per iteration.
        monotone: Adam only: an iterate whose J is above the best so far is rejected; the
            run restarts Adam from the best point (fresh moments) with its step scaled by
            ``backtrack`` (cumulative). Keeps Adam from jumping across the exact model's
            discontinuities into a worse piece.
        guard: Adam only: an iterate with more invalid (diverged or non-finite) scenarios than
            the best point is rejected the same way. Invalid scenarios have a zero gradient
            (their J is the constant penalty), so without the guard a step into a region where
            every scenario diverges would leave Adam stranded there.
        backtrack: step factor of each rejection.
    """

    optimizer: str = "adam"
    iters: int = 100
    learning_rate: float = 0.2
    schedule: str = "cosine"
    lr_final_fraction: float = 0.1
    clip: float | None = 1.0
    patience: int | None = 30
    min_delta: float = 1e-4
    budget: int | None = None
    lbfgs_memory: int = 10
    max_linesearch_steps: int = 10
    monotone: bool = False
    guard: bool = True
    backtrack: float = 0.5

    def __post_init__(self):
        if self.optimizer not in OPTIMIZERS:
            raise ValueError(f"optimizer {self.optimizer!r}; allowed: {list(OPTIMIZERS)}")
        if self.schedule not in SCHEDULES:
            raise ValueError(f"schedule {self.schedule!r}; allowed: {list(SCHEDULES)}")
        if isinstance(self.iters, bool) or not isinstance(self.iters, int) or self.iters < 1:
            raise ValueError(f"iters = {self.iters!r}; allowed: an integer >= 1")
        if not (self.learning_rate > 0 and math.isfinite(self.learning_rate)):
            raise ValueError(f"learning_rate = {self.learning_rate!r}; allowed: > 0")
        if self.budget is not None and self.budget < 1:
            raise ValueError(f"budget = {self.budget!r}; allowed: >= 1 or None")

    def optimizer_transform(self) -> optax.GradientTransformation:
        if self.optimizer == "lbfgs":
            return optax.lbfgs(
                memory_size=self.lbfgs_memory,
                linesearch=optax.scale_by_zoom_linesearch(
                    max_linesearch_steps=self.max_linesearch_steps, initial_guess_strategy="one"
                ),
            )
        lr = self.learning_rate
        if self.schedule == "cosine":
            lr = optax.cosine_decay_schedule(lr, self.iters, alpha=self.lr_final_fraction)
        parts = [optax.clip_by_global_norm(self.clip)] if self.clip else []
        return optax.chain(*parts, optax.adam(lr))


@dataclasses.dataclass(frozen=True)
class TuneResult:
    """What :func:`optimize` returns."""

    z: np.ndarray  # best iterate found
    J: float  # its J (on the tuning objective)
    z_last: np.ndarray  # the last iterate
    history: list  # one dict per iteration
    n_sims: int  # simulations charged (cost model of tuning/_cost.py)
    n_iters: int
    stopped: str  # "iterations", "early stopping", "budget", "line search"
    wall_s: float  # wall time of all iterations, summed over resumed runs (compile included)
    n_traces: int  # programs built for the step so far, traced or loaded (Adam: gradient + update)


class LoopState(NamedTuple):
    """What the loop carries from one iteration to the next, all of it in the checkpoint
    (the arrays in its NPZ, the rest in its JSON record); NumPy values, so a fresh, a resumed
    and a continuing run call the same compiled step on the same bits."""

    z: np.ndarray  # (d,) the next iterate
    state: list  # the optimiser state's leaves (NumPy, in optax's tree order)
    best_z: np.ndarray  # (d,) the best iterate so far
    best_grad: np.ndarray  # (d,) its gradient (Adam restarts from it after a rejection)
    best_J: float  # its J
    best_invalid: int  # its invalid scenarios (the guard rejects an iterate with more)
    scale: float  # Adam's step factor: the product of the rejections' backtracks
    sig_J: float  # the last J that counted as progress (early stopping)
    since: int  # iterations since that J
    it: int  # iterations done
    n_sims: int  # simulations charged so far
    history: list  # one row (dict) per iteration
    stopped: str | None  # why the loop ended (None while it runs)
    wall_s: float  # wall time of the runs this one resumed, s

    @classmethod
    def start(cls, z0: np.ndarray, state: list, n_scenarios: int) -> LoopState:
        """The state before the first iteration."""
        return cls(
            z=z0, state=state, best_z=z0, best_grad=np.zeros_like(z0), best_J=math.inf,
            best_invalid=n_scenarios, scale=1.0, sig_J=math.inf, since=0, it=0, n_sims=0,
            history=[], stopped=None, wall_s=0.0,
        )  # fmt: skip


class _Outcome(NamedTuple):
    """One step from the iterate z: the objective at z and the next iterate."""

    z: jax.Array  # (d,) the next iterate
    state: object  # the optimiser state after the step (an optax pytree)
    value: jax.Array  # () J(z)
    grad: jax.Array  # (d,) its gradient
    aux: dict  # the objective's per-scenario metrics at z
    n_grads: int  # gradients evaluated (L-BFGS: the line search's steps)
    cost: int  # simulations charged for the step
    accepted: bool  # False: Adam rejected z and stepped from the best point instead
    scale: float  # the step factor after the step


class _AdamStep:
    """Adam: the objective's compiled ``value_and_grad`` (shared with every other use of the
    objective, so it compiles once) then a small jitted optax update, from z or, when z is
    rejected (``Settings.monotone``, ``Settings.guard``), from the best point with a fresh
    state and the step scaled by ``Settings.backtrack``."""

    def __init__(self, objective: Objective, settings: Settings):
        self.settings = settings
        self.transform = transform = settings.optimizer_transform()
        self.objective = objective
        self.grad_sims = objective.gradient_sims
        self.worst_cost = self.grad_sims  # the most one step may charge
        self._traces = 0

        def update(grad, state, z, scale):
            self._traces += 1
            updates, state = transform.update(grad, state, z)
            return z + scale * updates, state

        self.update = jax.jit(update)

    @property
    def traces(self) -> int:
        """Programs built for the update and the objective's gradient (traced or loaded)."""
        return self._traces + self.objective.jitted.builds["value_and_grad"]

    def __call__(self, z, state, loop: LoopState) -> _Outcome:
        settings = self.settings
        value, grad, aux = self.objective.jitted.value_and_grad(z)
        worse = settings.monotone and float(value) > loop.best_J
        invalid = settings.guard and int(aux["n_invalid"]) > loop.best_invalid
        accepted = not (worse or invalid)
        scale, base_z, base_grad = loop.scale, z, grad
        if not accepted:
            scale *= settings.backtrack
            base_z, base_grad = jnp.asarray(loop.best_z), jnp.asarray(loop.best_grad)
            state = jax.tree.map(_strong, self.transform.init(base_z))
        z_new, state = self.update(base_grad, state, base_z, np.asarray(scale, np.float64))
        return _Outcome(
            z=z_new, state=state, value=value, grad=grad, aux=aux, n_grads=1,
            cost=self.grad_sims, accepted=accepted, scale=scale,
        )  # fmt: skip


class _LbfgsStep:
    """L-BFGS: one jitted function (the zoom line search calls J inside a ``while_loop``),
    then the objective's metrics at z (one more primal, charged)."""

    def __init__(self, objective: Objective, settings: Settings):
        self.transform = transform = settings.optimizer_transform()
        self.objective = objective
        self.grad_sims = objective.gradient_sims
        self.value_sims = value_sims(objective.n_scenarios)
        self.worst_cost = self.grad_sims * (1 + settings.max_linesearch_steps) + self.value_sims
        self._traces = 0
        f = _value_with_gradient_rule(objective)

        def step(z, state):
            self._traces += 1
            first = ~jnp.isfinite(optax.tree.get(state, "value"))
            value, grad = optax.value_and_grad_from_state(f)(z, state=state)
            updates, state = transform.update(grad, state, z, value=value, grad=grad, value_fn=f)
            n_grads = optax.tree.get(state, "num_linesearch_steps") + first.astype(int)
            return optax.apply_updates(z, updates), state, value, grad, n_grads

        self.fn = jax.jit(step)

    @property
    def traces(self) -> int:
        """Traces of the jitted step."""
        return self._traces

    def __call__(self, z, state, loop: LoopState) -> _Outcome:
        z_new, state, value, grad, n_grads = self.fn(z, state)
        _, aux = self.objective.jitted.value(z)
        cost = self.grad_sims * int(n_grads) + self.value_sims
        return _Outcome(
            z=z_new, state=state, value=value, grad=grad, aux=aux, n_grads=int(n_grads),
            cost=cost, accepted=True, scale=loop.scale,
        )  # fmt: skip


def _value_with_gradient_rule(objective: Objective):
    """J(z) whose reverse-mode derivative is the objective's own gradient (any mode)."""

    @jax.custom_vjp
    def f(z):
        return objective.value(z)[0]

    def f_fwd(z):
        value, grad, _ = objective.value_and_grad(z)
        return value, grad

    def f_bwd(grad, cotangent):
        return (cotangent * grad,)

    f.defvjp(f_fwd, f_bwd)
    return f


def optimize(
    objective: Objective,
    z0,
    settings: Settings | None = None,
    *,
    checkpoint: str | Path | None = None,
    resume: bool = False,
    progress: bool = True,
    label: str | None = None,
    on_iteration=None,
) -> TuneResult:
    """Minimise J from ``z0`` (e.g. ``space.from_params(fj.preset())``, Table II).

    Args:
        objective: J and its gradient.
        z0: start, shape (d,).
        settings: optimiser, iterations, early stopping, budget.
        checkpoint: NPZ path written atomically after every iteration (checked first).
        resume: continue from ``checkpoint`` if it exists; a corrupt file or another run's
            (:func:`~tuning.run_fingerprint`) raises ``ValueError`` naming it.
        progress: print a progress line (J, RMSE, RMSV per iteration) to stderr.
        label: progress label.
        on_iteration: called as ``on_iteration(row)`` after each checkpoint (e.g. to write the
            history files).
    """
    settings = Settings() if settings is None else settings
    z0 = np.asarray(z0, dtype=np.float64)
    if z0.shape != (objective.space.dim,):
        raise ValueError(f"z0 has shape {z0.shape}; allowed: ({objective.space.dim},)")
    if checkpoint is not None:
        fj.check_checkpoint(checkpoint, what="checkpoint")
    step = (_LbfgsStep if settings.optimizer == "lbfgs" else _AdamStep)(objective, settings)
    traces_before = step.traces
    key = run_fingerprint(objective, z0, settings)
    state_leaves, treedef = jax.tree_util.tree_flatten(step.transform.init(jnp.asarray(z0)))
    loop = LoopState.start(z0, [np.asarray(a) for a in state_leaves], objective.n_scenarios)
    if resume and checkpoint is not None and Path(checkpoint).exists():
        loop = _restore(checkpoint, key, state_leaves)

    label = label or f"tune {settings.optimizer}"
    start = time.perf_counter()
    with fj.Progress(settings.iters, label, enabled=progress) as bar:
        if loop.it:
            bar.update(loop.it, "(from checkpoint)")
        while loop.stopped is None:
            loop = loop._replace(stopped=_stop_before(loop, settings, step.worst_cost))
            if loop.stopped is not None:
                break
            loop, row = _iterate(step, loop, treedef=treedef, settings=settings, start=start)
            if checkpoint is not None:
                _save(checkpoint, key, loop._replace(wall_s=row["wall_s"]))
            if on_iteration is not None:
                on_iteration(row)
            bar.update(
                1,
                f"J {row['J']:.4f} RMSE {row['rmse']:.4f} RMSV {row['rmsv_V']:.4f} "
                f"best {loop.best_J:.4f} sims {loop.n_sims}",
            )
    if checkpoint is not None:
        _save(checkpoint, key, loop)
    return TuneResult(
        z=np.asarray(loop.best_z),
        J=float(loop.best_J),
        z_last=np.asarray(loop.z),
        history=loop.history,
        n_sims=int(loop.n_sims),
        n_iters=int(loop.it),
        stopped=loop.stopped,
        wall_s=loop.history[-1]["wall_s"] if loop.history else 0.0,
        n_traces=step.traces - traces_before,
    )


def _stop_before(loop: LoopState, settings: Settings, worst_cost: int) -> str | None:
    """Why no further iteration may start: all done, or its cost could pass the budget."""
    if loop.it >= settings.iters:
        return "iterations"
    if settings.budget is not None and loop.n_sims + worst_cost > settings.budget:
        return "budget"
    return None


def _iterate(step, loop: LoopState, *, treedef, settings: Settings, start: float):
    """One iteration: the step from ``loop.z``, its history row, the best point, the next
    iterate. Returns ``(loop, row)``; ``start``: this run's ``time.perf_counter()`` at start."""
    out = step(jnp.asarray(loop.z), _unflatten(treedef, loop.state), loop)
    row = _row(loop, out)
    loop = _track_best(loop, row, grad=out.grad, min_delta=settings.min_delta)
    row.update(best_J=loop.best_J, wall_s=loop.wall_s + time.perf_counter() - start)
    return _advance(loop, out, row=row, settings=settings), row


def _row(loop: LoopState, out: _Outcome) -> dict:
    """The history row of the iterate the step started from (best J and wall time follow)."""
    metrics = summary(out.aux)
    return dict(
        iter=loop.it,
        n_sims=loop.n_sims + out.cost,
        J=float(out.value),
        **{k: metrics[k] for k in ("rmse", "rmsv_V", "e_p_deg", "e_f_N", "n_invalid")},
        grad_norm=float(jnp.linalg.norm(out.grad)),
        n_gradients=out.n_grads,
        accepted=out.accepted,
        step_scale=out.scale,
        z=[float(v) for v in loop.z],
    )


def _track_best(loop: LoopState, row: dict, *, grad, min_delta: float) -> LoopState:
    """The best point (the iterate of ``row``, its gradient ``grad``), and the last J that
    counted as progress: one below the previous by a relative ``min_delta`` (early stopping)."""
    J = row["J"]
    if J < loop.best_J:
        loop = loop._replace(
            best_J=J, best_z=loop.z, best_grad=np.asarray(grad), best_invalid=row["n_invalid"]
        )
    if J < loop.sig_J * (1 - min_delta) or not math.isfinite(loop.sig_J):
        return loop._replace(sig_J=J, since=0)
    return loop._replace(since=loop.since + 1)


def _advance(loop: LoopState, out: _Outcome, *, row: dict, settings: Settings) -> LoopState:
    """On to the next iterate: counters, history, and whether the run stops here."""
    z = np.asarray(out.z)
    stopped = None
    if settings.patience is not None and loop.since >= settings.patience:
        stopped = "early stopping"
    if settings.optimizer == "lbfgs" and not np.all(np.isfinite(z)):
        stopped = "line search"
    return loop._replace(
        z=z,
        state=[np.asarray(a) for a in jax.tree.leaves(out.state)],
        scale=out.scale,
        it=loop.it + 1,
        n_sims=row["n_sims"],
        history=[*loop.history, row],
        stopped=stopped,
    )


def _strong(a) -> jax.Array:
    """A JAX array of ``a``'s bits, never weakly typed (one trace for every call)."""
    return jnp.asarray(np.asarray(a))


def _unflatten(treedef, leaves):
    return jax.tree_util.tree_unflatten(treedef, [_strong(a) for a in leaves])


# Loop state kept in the checkpoint's JSON record (the arrays go into the NPZ).
_RECORD_KEYS = (
    "best_J", "sig_J", "since", "it", "n_sims", "history", "stopped", "scale", "best_invalid",
    "wall_s",
)  # fmt: skip


def _save(path, key: str, loop: LoopState) -> None:
    arrays = {"z": loop.z, "best_z": loop.best_z, "best_grad": loop.best_grad}
    arrays.update({f"state_{i}": a for i, a in enumerate(loop.state)})
    record = dict(
        fingerprint=key,
        n_state=len(loop.state),
        **{k: getattr(loop, k) for k in _RECORD_KEYS},
    )
    save_checkpoint(path, arrays, record)


def _restore(path, key: str, state_template: list) -> LoopState:
    arrays, record = load_run(path, key)
    names = ["z", "best_z", "best_grad", *(f"state_{i}" for i in range(len(state_template)))]
    z, best_z, best_grad, *state = restore(path, arrays, names)
    if record.get("n_state") != len(state_template) or any(
        got.shape != np.shape(want) or got.dtype != np.asarray(want).dtype
        for got, want in zip(state, state_template)
    ):
        raise ValueError(f"checkpoint {path}: optimiser state does not match this run; {RESTART}")
    values = restore(path, record, _RECORD_KEYS)
    return LoopState(
        z=z, state=state, best_z=best_z, best_grad=best_grad, **dict(zip(_RECORD_KEYS, values))
    )
