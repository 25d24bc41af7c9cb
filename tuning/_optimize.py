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
import hashlib
import json
import math
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax

import flexjax as fj

from ._checkpoint import load_checkpoint, save_checkpoint
from ._cost import gradient_sims, value_sims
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
    n_traces: int  # traces of the step's jitted parts so far (Adam: gradient + update)


class _Step:
    """One optimisation step, jitted once (``traces`` counts the traces of its parts).

    Adam: the objective's compiled ``value_and_grad`` (shared with every other use of the
    objective, so it compiles once) then a small jitted optax update. L-BFGS: one jitted
    function (the line search calls J inside a ``while_loop``).
    """

    def __init__(self, objective: Objective, transform, optimizer: str):
        self._traces = 0
        self.objective = objective
        if optimizer == "adam":
            grad_fn = objective.jitted.value_and_grad

            def update(grad, state, z, scale):
                self._traces += 1
                updates, state = transform.update(grad, state, z)
                return z + scale * updates, state

            self.grad_fn = grad_fn
            self.update = jax.jit(update)
            self._grad_traces = lambda: objective.jitted.traces["value_and_grad"]
        else:
            f = _value_with_gradient_rule(objective)

            def step(z, state):
                self._traces += 1
                first = ~jnp.isfinite(optax.tree.get(state, "value"))
                value, grad = optax.value_and_grad_from_state(f)(z, state=state)
                updates, state = transform.update(
                    grad, state, z, value=value, grad=grad, value_fn=f
                )
                n_grads = optax.tree.get(state, "num_linesearch_steps") + first.astype(int)
                return optax.apply_updates(z, updates), state, value, grad, None, n_grads

            self.fn = jax.jit(step)
            self._grad_traces = lambda: 0

    def adam(self, z, state, loop, settings, transform):
        """Adam: gradient at z, then the update (from z, or from the best point when a
        monotone run rejects z). Returns (z_new, state, value, grad, aux, n_grads, accepted)."""
        value, grad, aux = self.grad_fn(z)
        worse = settings.monotone and float(value) > loop["best_J"]
        invalid = settings.guard and int(aux["n_invalid"]) > loop["best_invalid"]
        accepted = not (worse or invalid)
        if accepted:
            base_z, base_grad = z, grad
        else:
            loop["scale"] *= settings.backtrack
            base_z, base_grad = jnp.asarray(loop["best_z"]), jnp.asarray(loop["best_grad"])
            state = jax.tree.map(lambda a: jnp.asarray(np.asarray(a)), transform.init(base_z))
        z_new, state = self.update(base_grad, state, base_z, np.asarray(loop["scale"], np.float64))
        return z_new, state, value, grad, aux, 1, accepted

    @property
    def traces(self) -> int:
        """Traces of the step's own jit (and of the objective's gradient, for Adam)."""
        return self._traces + self._grad_traces()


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


def fingerprint(objective: Objective, settings: Settings, z0) -> str:
    """A hash of everything that determines a run (refuses resuming a different one)."""
    o = objective
    desc = dict(
        settings=dataclasses.asdict(settings),
        space=o.space.describe(),
        config=repr(o.config),
        objective=dict(
            weight=o.weight,
            aggregation=o.aggregation,
            tau=o.tau,
            alpha=o.alpha,
            penalty=o.penalty,
            rmsv_cap=o.rmsv_cap,
            cap_weight=o.cap_weight,
            mode=o.mode,
        ),
        z0=[float(v).hex() for v in np.asarray(z0, dtype=float)],
    )
    h = hashlib.sha256(json.dumps(desc, sort_keys=True).encode())
    for leaf in jax.tree.leaves(o.params):
        h.update(np.ascontiguousarray(np.asarray(leaf, dtype=np.float64)).tobytes())
    return h.hexdigest()[:16]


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
        checkpoint: NPZ path written atomically after every iteration.
        resume: continue from ``checkpoint`` if it exists (it must belong to the same run).
        progress: print a progress line (J, RMSE, RMSV per iteration) to stderr.
        label: progress label.
        on_iteration: called as ``on_iteration(row)`` after each checkpoint (e.g. to write the
            history files).
    """
    settings = Settings() if settings is None else settings
    z0 = np.asarray(z0, dtype=np.float64)
    if z0.shape != (objective.space.dim,):
        raise ValueError(f"z0 has shape {z0.shape}; allowed: ({objective.space.dim},)")
    transform = settings.optimizer_transform()
    step = _Step(objective, transform, settings.optimizer)
    traces_before = step.traces
    aux_value = objective.jitted.value if settings.optimizer == "lbfgs" else None
    n = objective.n_scenarios
    grad_cost = gradient_sims(objective.mode, n)
    key = fingerprint(objective, settings, z0)

    state0 = transform.init(jnp.asarray(z0))
    state_leaves, state_def = jax.tree_util.tree_flatten(state0)
    loop = dict(
        z=z0,
        state=state_leaves,
        best_z=z0,
        best_grad=np.zeros_like(z0),
        best_J=math.inf,
        scale=1.0,
        best_invalid=objective.n_scenarios,
        wall_s=0.0,
        sig_J=math.inf,
        since=0,
        it=0,
        n_sims=0,
        history=[],
        stopped=None,
    )
    if resume and checkpoint is not None and Path(checkpoint).exists():
        loop = _restore(checkpoint, key, state_leaves)

    z = jnp.asarray(loop["z"])
    # NumPy-backed leaves at every call: no weak types, so a fresh, a resumed and a continuing
    # run all call the same compiled step (one trace) on the same bits.
    state = _strong(state_def, loop["state"])
    history = list(loop["history"])
    start = time.perf_counter()
    label = label or f"tune {settings.optimizer}"
    with fj.Progress(settings.iters, label, enabled=progress) as bar:
        if loop["it"]:
            bar.update(loop["it"], "(from checkpoint)")
        while loop["stopped"] is None:
            if loop["it"] >= settings.iters:
                loop["stopped"] = "iterations"
                break
            worst_cost = grad_cost * (
                1 + settings.max_linesearch_steps if settings.optimizer == "lbfgs" else 1
            ) + (value_sims(n) if aux_value else 0)
            if settings.budget is not None and loop["n_sims"] + worst_cost > settings.budget:
                loop["stopped"] = "budget"
                break
            if settings.optimizer == "adam":
                z_new, state, value, grad, aux, n_grads, accepted = step.adam(
                    z, state, loop, settings, transform
                )
            else:
                z_new, state, value, grad, aux, n_grads = step.fn(z, state)
                accepted = True
            cost = grad_cost * int(n_grads)
            if aux_value is not None:
                _, aux = aux_value(z)
                cost += value_sims(n)
            value = float(value)
            loop["n_sims"] += cost
            row = dict(
                iter=loop["it"],
                n_sims=loop["n_sims"],
                J=value,
                **_row_metrics(aux),
                grad_norm=float(jnp.linalg.norm(grad)),
                n_gradients=int(n_grads),
                accepted=accepted,
                step_scale=loop["scale"],
                z=[float(v) for v in np.asarray(z)],
            )
            if value < loop["best_J"]:
                loop.update(
                    best_J=value,
                    best_z=np.asarray(z),
                    best_grad=np.asarray(grad),
                    best_invalid=row["n_invalid"],
                )
            if value < loop["sig_J"] * (1 - settings.min_delta) or not math.isfinite(loop["sig_J"]):
                loop["sig_J"], loop["since"] = value, 0
            else:
                loop["since"] += 1
            row["best_J"] = loop["best_J"]
            row["wall_s"] = loop["wall_s"] + time.perf_counter() - start
            history.append(row)
            z = z_new
            state = _strong(state_def, jax.tree.leaves(state))
            loop["it"] += 1
            if settings.patience is not None and loop["since"] >= settings.patience:
                loop["stopped"] = "early stopping"
            if settings.optimizer == "lbfgs" and not np.all(np.isfinite(np.asarray(z))):
                loop["stopped"] = "line search"
            loop.update(
                z=np.asarray(z),
                state=[np.asarray(a) for a in jax.tree.leaves(state)],
                history=history,
            )
            if checkpoint is not None:
                _save(checkpoint, key, {**loop, "wall_s": row["wall_s"]})
            if on_iteration is not None:
                on_iteration(row)
            bar.update(
                1,
                f"J {value:.4f} RMSE {row['rmse']:.4f} RMSV {row['rmsv_V']:.4f} "
                f"best {loop['best_J']:.4f} sims {loop['n_sims']}",
            )
    if checkpoint is not None:
        loop.update(
            z=np.asarray(z), state=[np.asarray(a) for a in jax.tree.leaves(state)], history=history
        )
        _save(checkpoint, key, loop)
    return TuneResult(
        z=np.asarray(loop["best_z"]),
        J=float(loop["best_J"]),
        z_last=np.asarray(z),
        history=history,
        n_sims=int(loop["n_sims"]),
        n_iters=int(loop["it"]),
        stopped=loop["stopped"],
        wall_s=history[-1]["wall_s"] if history else 0.0,
        n_traces=step.traces - traces_before,
    )


def _strong(treedef, leaves):
    return jax.tree_util.tree_unflatten(treedef, [jnp.asarray(np.asarray(a)) for a in leaves])


def _row_metrics(aux) -> dict:
    s = summary(aux)
    return {k: s[k] for k in ("rmse", "rmsv_V", "e_p_deg", "e_f_N", "n_invalid")}


# Loop state kept in the checkpoint's JSON record (the arrays go into the NPZ).
_RECORD_KEYS = (
    "best_J", "sig_J", "since", "it", "n_sims", "history", "stopped", "scale", "best_invalid",
    "wall_s",
)  # fmt: skip


def _save(path, key, loop):
    arrays = {"z": loop["z"], "best_z": loop["best_z"], "best_grad": loop["best_grad"]}
    arrays.update({f"state_{i}": a for i, a in enumerate(loop["state"])})
    record = dict(
        fingerprint=key,
        n_state=len(loop["state"]),
        **{k: loop[k] for k in _RECORD_KEYS},
    )
    save_checkpoint(path, arrays, record)


def _restore(path, key, state_template) -> dict:
    arrays, record = load_checkpoint(path)
    if record.get("fingerprint") != key:
        raise ValueError(
            f"checkpoint {path} belongs to another run (fingerprint {record.get('fingerprint')}"
            f" != {key}); allowed: resume with the same objective, settings and start, or "
            "start afresh without --resume"
        )
    state = [arrays[f"state_{i}"] for i in range(record["n_state"])]
    for got, want in zip(state, state_template):
        if got.shape != np.shape(want) or got.dtype != np.asarray(want).dtype:
            raise ValueError(f"checkpoint {path}: optimiser state does not match this run")
    return dict(
        z=arrays["z"],
        state=state,
        best_z=arrays["best_z"],
        best_grad=arrays["best_grad"],
        **{k: record[k] for k in _RECORD_KEYS},
    )
