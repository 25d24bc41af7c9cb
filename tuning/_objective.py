"""The tuning objective J = RMSE + w RMSV on one scenario or a batch, and its gradient.

Per scenario i: ``J_i = rmse_i + w * rmsv_i`` (eqs. (49), (50); w = 1 by default), plus, when
``rmsv_cap`` is set, ``cap_weight * max(0, rmsv_i - rmsv_cap)^2`` (a penalised form of
"less RMSE at no more RMSV"), and ``chatter_weight * chatter_i`` (chatter_i the total
variation of the control voltage per second, ``flexjax.Metrics.chatter_V_per_s``: a penalty
on chattering, which J itself does not see; off by default). Over a batch the J_i are aggregated:

- ``"mean"``: the mean;
- ``"smoothmax"``: ``tau * log(mean(exp(J_i / tau)))``, between the mean (tau -> inf) and the
  worst case (tau -> 0); smooth, so its gradient weights every scenario by a softmax;
- ``"cvar"``: CVaR_alpha, the mean of the worst ceil(alpha n) scenarios (piecewise smooth: the
  gradient is that of the currently worst set).

Diverged scenarios never poison J silently: a scenario whose status is ``diverged`` or whose
J_i is not finite counts as ``J_i = penalty`` (default 100, ~50x Table II's J) with a zero
gradient row, and the count is returned (``n_invalid``) and reported.

What the gradient is. The closed loop is a composition of smooth maps and a few switches:
stick-slip friction (5), the wall (10), the contact test F_e hat > 0.1 N and sat() (35).
Autodiff differentiates the branch each switch takes, at every sample; so on the exact model
the gradient is the exact gradient of the local smooth piece of J (the piece on which no
switch changes its decision at any of the 10,001 samples). Between pieces J jumps (by ~1e-4:
FINDINGS), so central differences agree with it only at relative steps ~1e-6, below the jump
spacing, and the gradient cannot see a better piece: on the nominal scenario the steady force
is held with ~0.065 V less when the motor creeps backward (Coulomb friction then helps), a
jump of ~0.035 V in RMSV that only derivative-free search finds (docs/tuning.md).
``Config(friction_width=0.5, contact_width=1e-3, detection_width=0.02, smooth_sat=True)``
(:data:`SMOOTHING`) replaces every switch by a smooth one: then J is smooth and the gradient is
its gradient (central differences agree to ~7 digits, tests/test_tuning.py).

Gradient modes. ``"forward"`` (default) is ``jax.jacfwd``: one pass carrying d tangents, per
scenario; ``"reverse"`` is ``jax.grad`` through the scan, each block of 100 samples
checkpointed by flexjax (``Config.remat=True``), so memory stays bounded. Both are computed
per scenario (vmap over the batch), so an invalid scenario's row can be dropped exactly.
Forward mode was measured 2-3x the primal on one scenario and ~9x on a batch of 16; reverse
6-12x and ~60x (tuning/_cost.py): forward is the default.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

import flexjax as fj

from . import _cost
from ._space import Space

AGGREGATIONS = ("mean", "smoothmax", "cvar")
MODES = ("forward", "reverse")

# The smoothed model used with --smoothing. Widths: friction 0.5 rad/s (motor side), well
# above RK4's ~0.08 rad/s stability limit at T = 1 ms; wall 1e-3 rad of tip angle: the tip
# meets the wall at ~0.17 rad/s, so the gate takes ~6 steps (a 1e-4 rad gate is crossed
# inside one 1 ms step and finite differences then disagree with autodiff by 5e-4: measured);
# contact detection 0.02 N.
SMOOTHING = dict(friction_width=0.5, contact_width=1e-3, detection_width=0.02, smooth_sat=True)

METRIC_NAMES = (
    "rmse",
    "rmsv_V",
    "e_p_deg",
    "e_f_N",
    "f_steady_N",
    "u_max_V",
    "t_contact_s",
    "chatter_V_per_s",
)


def smoothed(config: fj.Config) -> fj.Config:
    """``config`` with every switch of the model smoothed (:data:`SMOOTHING`)."""
    return config.replace(**SMOOTHING)


def exact(config: fj.Config) -> fj.Config:
    """``config`` with the exact switches (no smoothing)."""
    return config.replace(
        friction_width=0.0, contact_width=0.0, detection_width=0.0, smooth_sat=False
    )


def aggregate(costs, kind: str = "mean", tau: float = 0.05, alpha: float = 0.25):
    """Aggregate per-scenario costs (1-D array) into one value (differentiable)."""
    costs = jnp.asarray(costs)
    n = costs.shape[0]
    if kind == "mean":
        return jnp.mean(costs)
    if kind == "smoothmax":
        return tau * (jax.scipy.special.logsumexp(costs / tau) - math.log(n))
    if kind == "cvar":
        k = max(1, math.ceil(alpha * n))
        return jnp.mean(jax.lax.top_k(costs, k)[0])
    raise ValueError(f"aggregation {kind!r}; allowed: {list(AGGREGATIONS)}")


MAX_CHATTER_WEIGHT = 1e3  # s: Table II chatters 0.23 V/s; J is ~1.5


@dataclasses.dataclass(frozen=True, eq=False)
class Objective:
    """J(z) for a space, a config and one scenario or a batch of scenarios.

    Attributes:
        space: the tunables and their boxes (``z -> Params``).
        config: the static choices of the simulation (e.g. short memory, smoothing).
        params: base parameters: scalar leaves (one scenario) or the ``params`` of a
            ``flexjax.Batch`` (1-D leaves, a batch of scenarios). The tunables are overwritten.
        weight: w of J = RMSE + w RMSV.
        aggregation: "mean", "smoothmax" or "cvar" over the batch.
        tau: temperature of "smoothmax" (in units of J).
        alpha: tail fraction of "cvar".
        penalty: J of a diverged or non-finite scenario.
        rmsv_cap: if set (V), add ``cap_weight * max(0, rmsv - rmsv_cap)^2`` per scenario.
        cap_weight: weight of that penalty (1/V^2).
        mode: "forward" (jax.jacfwd) or "reverse" (jax.grad) gradients.
        chatter_weight: weight (s) of the chattering penalty ``chatter_V_per_s`` per scenario.
        gradient_price: simulations one gradient is charged (None: the cost model's
            :func:`tuning.gradient_sims`; :func:`tuning.priced` measures it on this machine).
    """

    space: Space
    config: fj.Config
    params: fj.Params
    weight: float = 1.0
    aggregation: str = "mean"
    tau: float = 0.05
    alpha: float = 0.25
    penalty: float = 100.0
    rmsv_cap: float | None = None
    cap_weight: float = 1000.0
    mode: str = "forward"
    chatter_weight: float = 0.0
    gradient_price: int | None = None

    def __post_init__(self):
        if not isinstance(self.space, Space):
            raise TypeError(f"Objective.space = {self.space!r}; allowed: a tuning.Space "
                            "(tuning.Space.create())")  # fmt: skip
        if not isinstance(self.config, fj.Config):
            raise TypeError(f"Objective.config = {self.config!r}; allowed: a flexjax.Config")
        if isinstance(self.params, fj.Batch):
            raise TypeError("Objective.params is a flexjax.Batch; allowed: its .params (the "
                            "batched flexjax.Params), or one scenario's Params")  # fmt: skip
        if not isinstance(self.params, fj.Params):
            raise TypeError(f"Objective.params = {self.params!r}; allowed: a flexjax.Params")
        if self.aggregation not in AGGREGATIONS:
            raise ValueError(f"aggregation {self.aggregation!r}; allowed: {list(AGGREGATIONS)}")
        if self.mode not in MODES:
            raise ValueError(f"mode {self.mode!r}; allowed: {list(MODES)}")
        for name in ("weight", "tau", "penalty", "cap_weight", "chatter_weight", "alpha"):
            value = getattr(self, name)
            try:
                finite = fj.is_real(value) and math.isfinite(value)
            except OverflowError:  # an int beyond float's range
                finite = False
            if not finite:
                shown = repr(value) if len(repr(value)) <= 40 else f"{repr(value)[:12]}... " \
                    f"({len(repr(value))} digits)"  # fmt: skip
                raise ValueError(
                    f"Objective.{name} = {shown}; allowed: a finite real number"
                    + (" in (0, 1]" if name == "alpha" else " > 0" if name == "tau" else " >= 0")
                )
            if value < 0 or (name == "tau" and value == 0):
                allowed = "> 0" if name == "tau" else ">= 0"
                raise ValueError(f"Objective.{name} = {value!r}; allowed: a finite value {allowed}")
        if self.chatter_weight > MAX_CHATTER_WEIGHT:
            raise ValueError(
                f"Objective.chatter_weight = {self.chatter_weight!r} s; allowed: a value in "
                f"[0, {MAX_CHATTER_WEIGHT:g}] (above it the chattering outweighs J = RMSE + "
                "RMSV a thousandfold and more: the search would only quiet u)"
            )
        if not 0 < self.alpha <= 1:
            raise ValueError(f"Objective.alpha = {self.alpha!r}; allowed: 0 < alpha <= 1")
        price = self.gradient_price
        if price is not None and (not fj.is_integer(price) or price < 1):
            raise ValueError(
                f"Objective.gradient_price = {price!r}; allowed: an integer >= 1 or None"
            )
        if self.rmsv_cap is not None and not (fj.is_real(self.rmsv_cap) and self.rmsv_cap > 0):
            raise ValueError(f"Objective.rmsv_cap = {self.rmsv_cap!r}; allowed: > 0 or None")
        if _batched(self.params):
            fj.batch_axes(self.params)  # one common batch length (raises otherwise)

    # -- structure ------------------------------------------------------------------------
    @property
    def n_scenarios(self) -> int:
        return _n_scenarios(self.params)

    @property
    def batched(self) -> bool:
        return _batched(self.params)

    def replace(self, **changes) -> Objective:
        return dataclasses.replace(self, **changes)

    # -- one scenario ---------------------------------------------------------------------
    def scenario_cost(self, z, params: fj.Params, config: fj.Config | None = None):
        """J_i and the metrics of one scenario (scalar leaves) at ``z`` (``config``: default
        the objective's)."""
        config = self.config if config is None else config
        m = fj.simulate(self.space.apply(z, params), config, series=False).metrics
        return self._cost(m), m

    @property
    def primal_config(self) -> fj.Config:
        """The config of the programs that reverse mode never runs through (values,
        populations, forward-mode gradients): without block checkpoints (``Config.primal``)."""
        return self.config.primal()

    def _cost(self, m):
        cost = m.rmse + self.weight * m.rmsv_V
        if self.rmsv_cap is not None:
            cost = cost + self.cap_weight * jnp.maximum(m.rmsv_V - self.rmsv_cap, 0.0) ** 2
        if self.chatter_weight:
            cost = cost + self.chatter_weight * m.chatter_V_per_s
        return cost

    def _per_scenario(self, fn, z, params):
        """``fn(z, scenario)`` for every scenario (vmap over the batch axis)."""
        if not _batched(params):
            return jax.tree.map(lambda a: a[None], fn(z, params))
        axes = fj.batch_axes(params)[0]
        return jax.vmap(fn, in_axes=(None, axes))(z, params)

    def _finish(self, costs, metrics, rows=None):
        """Mask invalid scenarios, aggregate; returns (J, grad or None, aux)."""
        valid = jnp.isfinite(costs) & (metrics.status != fj.DIVERGED)
        if rows is not None:
            valid = valid & jnp.all(jnp.isfinite(rows), axis=-1)
        safe = jnp.where(valid, costs, self.penalty)
        value, weights = jax.value_and_grad(
            functools.partial(aggregate, kind=self.aggregation, tau=self.tau, alpha=self.alpha)
        )(safe)
        grad = None
        if rows is not None:
            grad = weights @ jnp.where(valid[:, None], rows, 0.0)
        aux = dict(costs=safe, valid=valid, n_invalid=jnp.sum(~valid), status=metrics.status)
        aux.update({k: getattr(metrics, k) for k in METRIC_NAMES})
        return value, grad, aux

    # -- J and its gradient (traceable; the compiled versions are in .jitted) ---------------
    def value(self, z, params: fj.Params | None = None):
        """(J, aux) at ``z`` of shape (d,), on ``params`` (default: the objective's)."""
        params = self.params if params is None else params
        cost = functools.partial(self.scenario_cost, config=self.primal_config)
        costs, metrics = self._per_scenario(cost, z, params)
        value, _, aux = self._finish(costs, metrics)
        return value, aux

    def value_and_grad(self, z, params: fj.Params | None = None):
        """(J, dJ/dz, aux) at ``z``, by forward or reverse mode (see the module doc)."""
        params = self.params if params is None else params
        if self.mode == "forward":

            def fn(z, p):
                cost, m = self.scenario_cost(z, p, self.primal_config)
                return cost, (cost, m)

            def per(z, p):
                return jax.jacfwd(fn, has_aux=True)(z, p)
        else:

            def per(z, p):
                (cost, m), row = jax.value_and_grad(self.scenario_cost, has_aux=True)(z, p)
                return row, (cost, m)

        rows, (costs, metrics) = self._per_scenario(per, z, params)
        return self._finish(costs, metrics, rows)

    def population(self, Z, params: fj.Params | None = None):
        """J of each row of ``Z`` (shape (P, d)): all P x n scenarios in ONE batched call of
        ``flexjax.simulate_vmap`` (gains batched). Returns (J (P,), aux with (P, n) leaves)."""
        params = self.params if params is None else params
        Z = jnp.asarray(Z)
        P, n = Z.shape[0], _n_scenarios(params)
        leaves, treedef = jax.tree_util.tree_flatten(params)
        axes_key = fj.batch_axes(params)[1] if _batched(params) else (None,) * len(leaves)
        tiled = [
            jnp.tile(leaf, (P,) + (1,) * (jnp.ndim(leaf) - 1)) if ax == 0 else leaf
            for leaf, ax in zip(leaves, axes_key)
        ]
        tuned = self.space.apply(
            jnp.repeat(Z, n, axis=0), jax.tree_util.tree_unflatten(treedef, tiled)
        )
        m = fj.simulate_vmap(tuned, self.primal_config).metrics
        costs = self._cost(m)
        m = jax.tree.map(lambda a: a.reshape(P, n), m)
        return jax.vmap(self._finish)(costs.reshape(P, n), m)[0::2]

    def gradients(self, Z, params: fj.Params | None = None):
        """(J (P,), dJ/dz (P, d)) at every row of ``Z`` (P, d), in ONE call (vmap of
        :meth:`value_and_grad`: the scan's per-step latency is paid once for all P)."""
        params = self.params if params is None else params

        def one(z):
            value, grad, _ = self.value_and_grad(z, params)
            return value, grad

        return jax.vmap(one)(jnp.asarray(Z))

    # -- compiled entry points --------------------------------------------------------------
    def static_key(self) -> tuple:
        """Everything but ``params``: objectives that share it share compiled code."""
        return (
            self.space,
            self.config,
            self.weight,
            self.aggregation,
            self.tau,
            self.alpha,
            self.penalty,
            self.rmsv_cap,
            self.cap_weight,
            self.mode,
            self.chatter_weight,
        )

    @functools.cached_property
    def jitted(self) -> BoundJitted:
        """Compiled ``value(z)``, ``value_and_grad(z)`` and ``population(Z)`` on this
        objective's scenarios. The compiled functions take the scenarios as an argument and
        are shared by every objective with the same :meth:`static_key` (e.g. a training and a
        held-out batch of the same size compile once); ``jitted.builds`` counts the programs
        built (traced or loaded)."""
        return BoundJitted(_shared_jitted(self), self.params)

    @property
    def gradient_sims(self) -> int:
        """Simulations one gradient of J is charged: ``gradient_price`` if set, else the
        cost model's (:func:`tuning.gradient_sims`)."""
        if self.gradient_price is not None:
            return int(self.gradient_price)
        return _cost.gradient_sims(self.mode, self.n_scenarios, self.space.dim)

    @property
    def sims_per_value(self) -> int:
        """Simulations one evaluation of J costs (one per scenario)."""
        return self.n_scenarios


def _batched(params) -> bool:
    """True if ``params`` is a batch of scenarios (flexjax.batch_size)."""
    return fj.batch_size(params) is not None


def _n_scenarios(params) -> int:
    return fj.batch_size(params) or 1


class Jitted:
    """``jax.jit`` of an objective's entry points as functions of (z, params), kept on disk
    (``flexjax`` stored programs: a later run loads them, nothing traced), with a count per
    entry point of the programs built (traced, or loaded from disk)."""

    NAMES = ("value", "value_and_grad", "population", "gradients")

    def __init__(self, objective: Objective):
        self._traces = dict.fromkeys(self.NAMES, 0)
        self._programs = {}

        def counted(name):
            fn = getattr(objective, name)

            def traced(z, params, zeros=()):
                self._traces[name] += 1
                return fn(z, fj.pin_zeros(params, zeros))

            self._programs[name] = program = fj.StoredProgram(
                f"tune-{name}", traced, objective.static_key(), static_argnames=("zeros",),
                packages=("flexjax", "tuning"),
            )  # fmt: skip
            return program

        self.value = counted("value")
        self.value_and_grad = counted("value_and_grad")
        self.population = counted("population")
        self.gradients = counted("gradients")

    @property
    def builds(self) -> dict:
        """Programs built per entry point: traces plus executables loaded from disk."""
        return {n: self._traces[n] + self._programs[n].loads for n in self.NAMES}


_SHARED: dict = {}


def _shared_jitted(objective: Objective) -> Jitted:
    key = objective.static_key()
    if key not in _SHARED:
        if len(_SHARED) >= 32:
            _SHARED.pop(next(iter(_SHARED)))
        _SHARED[key] = Jitted(objective)
    return _SHARED[key]


class BoundJitted:
    """The shared compiled functions with an objective's scenarios bound."""

    def __init__(self, shared: Jitted, params: fj.Params):
        self.shared, self.params = shared, params
        # the terms known to vanish (g = alpha = 0 with the preset), found from the concrete
        # scenarios here and pinned inside the trace, so the compiled loop leaves them out as
        # flexjax.simulate does (the tuner never tunes g or alpha)
        self.zeros = fj.known_zeros(params)
        bound = dict(params=params, zeros=self.zeros)
        self.value = functools.partial(shared.value, **bound)
        self.value_and_grad = functools.partial(shared.value_and_grad, **bound)
        self.population = functools.partial(shared.population, **bound)
        self.gradients = functools.partial(shared.gradients, **bound)

    @property
    def builds(self) -> dict:
        return self.shared.builds


def summary(aux: dict) -> dict:
    """Host-side floats from an aux dict: J, rmse, rmsv_V, ... (mean over valid scenarios)
    and n_invalid."""
    valid = np.asarray(aux["valid"])
    out = {"n_invalid": int(np.asarray(aux["n_invalid"]))}
    for key in ("costs", *METRIC_NAMES):
        vals = np.asarray(aux[key], dtype=float)
        out["J" if key == "costs" else key] = (
            float(np.mean(vals[valid])) if valid.any() else float("nan")
        )
    return out
