"""The closed loop of Fig. 3 as one jitted ``lax.scan`` over the samples t_k = k T.

Per sample (SPEC, "Per step, in order") the stages of ``stages.py``: estimate (Block II
estimates and the contact mode), control (Block III reference, histories, sliding surface,
control law), advance (one RK4 step of the plant with V held, then Euler steps of the
observer and the impedance filter), guard, and the metric sums.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._base.programs import StoredProgram
from .._control.impedance import ImpedanceState
from .._control.schedule import core_ndims, is_schedule, n_knots
from .._control.sliding import nominal_model
from .._control.surfaces import get_surface
from .._control.trajectory import desired_trajectory
from .._fractional.operator import BLOCK_SUMS
from .._fractional.operators import get_operator
from .._plant.hybrid import initial_modes
from .._plant.params import Params
from .._plant.plant import PlantState, plant_constants
from .._plant.zeros import known_zeros
from .config import Config
from .memory import check_fits
from .metrics import Metrics, finalize, init_sums
from .stages import (
    LoopState,
    Motion,
    Run,
    Sample,
    advance,
    control,
    current_motion,
    estimate,
    guard,
    record,
)


class Series(NamedTuple):
    """Time series of one run, one value per sample (angles in rad)."""

    t: jnp.ndarray  # s
    theta_d: jnp.ndarray  # desired angle (51)
    theta_r: jnp.ndarray  # reference of the inner loop (Block III)
    theta_l: jnp.ndarray  # load angle
    theta_t: jnp.ndarray  # true tip angle
    theta_t_hat: jnp.ndarray  # estimated tip angle (16)
    F_e: jnp.ndarray  # true contact force (10), N
    F_e_hat: jnp.ndarray  # estimated contact force (17), N
    Gamma_l: jnp.ndarray  # coupling torque (7), N m
    u: jnp.ndarray  # control (31), V
    V: jnp.ndarray  # amplifier output, V
    sigma: jnp.ndarray  # sliding variable
    delta_hat: jnp.ndarray  # disturbance estimate (38)
    contact: jnp.ndarray  # contact mode (1 in contact)
    friction: jnp.ndarray  # friction mode of (5): +1 / -1 sliding, 0 stuck (int32)


class Result(NamedTuple):
    """What ``simulate`` returns: metrics always, the series when asked for."""

    metrics: Metrics
    series: Series | None


def _setup(
    params: Params, config: Config, n_total: int, zeros: tuple[str, ...], batch_axis=None
) -> Run:
    """The surface, its operators (``Config.fractional``) and the constants of one run."""
    dtype = jnp.dtype(config.dtype)
    surface = get_surface(config.surface)
    operator = get_operator(config.fractional)
    gains = params.gains
    knots = [gains.knot(i) for i in range(gains.n_knots)] if is_schedule(gains) else [gains]

    def make(orders):
        if not orders:
            return None
        values = [surface.order_value(name, gains) for name in orders for gains in knots]
        return operator.from_config(
            values, config=config, params=params, n_total=n_total, dtype=dtype
        )

    dt = config.dt
    return Run(
        config=config,
        params=params,
        model=nominal_model(params.nominal),
        surface=surface,
        op_error=make(surface.error_orders),
        op_rate=make(surface.rate_orders),
        windows=(round(config.t_c / dt), round(config.t_p / dt), round(config.t_steady / dt)),
        zeros=zeros,
        constants=plant_constants(params.plant),
        batch_axis=batch_axis,
    )


def _step(run: Run, state: LoopState, sample: Sample, series: bool):
    """One sample: the stages in order; the new carry and this sample's Series (or None)."""
    active = sample.k < run.config.n_samples
    motion = current_motion(state)
    x = motion.plant
    sensing = estimate(run=run, plant=x, voltage=state.voltage, modes=motion.modes)
    command = control(run=run, sample=sample, state=state, motion=motion, sensing=sensing)
    proposed = advance(run=run, motion=motion, command=command)
    accepted = guard(run=run, proposed=proposed, diverged=state.diverged)
    sums = record(
        run=run,
        sums=state.sums,
        sample=sample,
        active=active,
        plant=x,
        sensing=sensing,
        command=command,
    )
    new_state = LoopState(
        proposed=proposed,
        kept=motion,
        accepted=accepted,
        voltage=command.voltage,
        integral=command.integral,
        history_error=command.history_error,
        history_rate=command.history_rate,
        sums=sums,
        diverged=state.diverged | (active & ~accepted),
    )
    if not series:
        return new_state, None
    out = Series(
        t=sample.t,
        theta_d=sample.angle_d,
        theta_r=command.reference.angle,
        theta_l=x.theta_l,
        theta_t=x.theta_t,
        theta_t_hat=sensing.estimate.tip_angle,
        F_e=sensing.force,
        F_e_hat=sensing.estimate.force,
        Gamma_l=sensing.torque,
        u=command.control.u,
        V=command.voltage,
        sigma=command.terms.sigma,
        delta_hat=command.control.delta_hat,
        contact=sensing.contact,
        friction=friction_mode(run, motion),
    )
    return new_state, out


def friction_mode(run: Run, motion: Motion):
    """The friction mode at a sample: the hybrid plant's; for the paper integration, as (5)
    reads it (stopped below ``Config.stick_threshold``, else the sign of the rate)."""
    if motion.modes is not None:
        return motion.modes.slip
    rate = run.params.plant.n * motion.plant.theta_l_rate
    moving = jnp.abs(rate) >= run.config.stick_threshold
    return jnp.where(moving, jnp.sign(rate), 0).astype(jnp.int32)


def _initial_state(run: Run, dtype) -> LoopState:
    """At rest, empty histories, zero sums."""
    zero = jnp.zeros((), dtype)
    empty = jnp.zeros((0,), dtype)
    at_rest = PlantState(zero, zero, zero, zero)
    hybrid = run.config.integration == "hybrid"
    rest = Motion(
        plant=at_rest,
        observer=zero,
        impedance=ImpedanceState(zero, zero),
        modes=initial_modes(run.params.environment, at_rest) if hybrid else None,
    )
    return LoopState(
        proposed=rest,
        kept=rest,
        accepted=jnp.ones((), bool),
        voltage=zero,
        integral=zero,
        history_error=run.op_error.init() if run.op_error is not None else empty,
        history_rate=run.op_rate.init() if run.op_rate is not None else empty,
        sums=init_sums(dtype),
        diverged=jnp.zeros((), bool),
    )


def _run(
    params: Params,
    config: Config,
    series: bool,
    zeros: tuple[str, ...] = (),
    batch_axis: str | None = None,
):
    """The scan over blocks of samples (the function ``simulate`` and the batches jit;
    ``batch_axis``: the name of the vmap axis of a batch, if any)."""
    dtype = jnp.dtype(config.dtype)
    params = jax.tree.map(lambda x: jnp.asarray(x, dtype), params)
    block = config.block_size
    n_blocks = -(-config.n_samples // block)
    n_total = n_blocks * block  # samples past n_samples are padding, masked out below
    run = _setup(params, config, n_total, zeros, batch_axis)

    operators = {"history_error": run.op_error, "history_rate": run.op_rate}
    operators = {name: op for name, op in operators.items() if op is not None}

    def run_block(state: LoopState, samples: Sample):
        """One block: each operator's block work, then the samples (what an operator keeps
        out of the per-step carry, e.g. the GL history, rejoins its state after them)."""
        start = samples.k[0]
        kept = {}
        for name, op in operators.items():
            kept[name], stepped = op.split_state(op.begin_block(getattr(state, name), start))
            state = state._replace(**{name: stepped})
        state, outputs = jax.lax.scan(lambda s, x: _step(run, s, x, series), state, samples)
        for name, op in operators.items():
            state = state._replace(**{name: op.join_state(kept[name], getattr(state, name))})
        return state, outputs

    if config.remat:
        run_block = jax.checkpoint(run_block, policy=KEEP_BLOCK_SUMS)
    ks = jnp.arange(n_total)
    times = ks.astype(dtype) * jnp.asarray(config.dt, dtype)
    angle_d, rate_d, accel_d = desired_trajectory(times)
    gains = params.gains
    timed = is_schedule(gains) and gains.by == "time"
    samples = Sample(
        k=ks,
        offset=jnp.tile(jnp.arange(block), n_blocks),
        t=times,
        angle_d=angle_d,
        rate_d=rate_d,
        accel_d=accel_d,
        knot_weights=gains.time_weights(times) if timed else None,
    )
    samples = jax.tree.map(lambda a: a.reshape(n_blocks, block, *a.shape[1:]), samples)
    groups = config.remat and config.remat_groups
    final, outputs = _scan_blocks(run_block, _initial_state(run, dtype), samples, groups)
    if series:
        outputs = jax.tree.map(
            lambda a: a.reshape(n_total, *a.shape[2:])[: config.n_samples], outputs
        )
    n_steady = config.n_samples - run.windows[2]
    metrics = finalize(final.sums, config.dt, config.horizon, n_steady, final.diverged)
    return Result(metrics, outputs)


KEEP_BLOCK_SUMS = jax.checkpoint_policies.save_only_these_names(BLOCK_SUMS)


def _scan_blocks(run_block, state, samples, groups: bool):
    """The scan over blocks; with ``groups``, checkpointed at two levels: groups of about
    sqrt(n_blocks) blocks (their input states are what reverse mode stores), each group
    recomputed block by block, so reverse mode holds ~2 sqrt(n_blocks) block states
    instead of n_blocks (the forward values are the same); the operators' block sums
    (``BLOCK_SUMS``) are kept at both levels, not recomputed."""
    n_blocks = samples.k.shape[0]
    size = max(int(round(n_blocks**0.5)), 1)
    n_groups = n_blocks // size
    if not groups or n_groups < 2:
        return jax.lax.scan(run_block, state, samples)

    @functools.partial(jax.checkpoint, policy=KEEP_BLOCK_SUMS)
    def run_group(state, group):
        return jax.lax.scan(run_block, state, group)

    cut = n_groups * size
    head = jax.tree.map(lambda a: a[:cut].reshape(n_groups, size, *a.shape[1:]), samples)
    state, outputs = jax.lax.scan(run_group, state, head)
    if cut < n_blocks:
        tail = jax.tree.map(lambda a: a[cut:], samples)
        state, rest = jax.lax.scan(run_block, state, tail)
    if outputs is not None:
        outputs = jax.tree.map(lambda a: a.reshape(cut, *a.shape[2:]), outputs)
        if cut < n_blocks:
            outputs = jax.tree.map(lambda a, b: jnp.concatenate([a, b]), outputs, rest)
    return state, outputs


# one scenario's loop, kept on disk by concrete calls (a later run loads it: nothing traced)
_run_jit = StoredProgram("simulate", _run, static_argnames=("config", "series", "zeros"))


def check_config(config: Config) -> None:
    """A ``Config``, and float64 only in x64 mode (not silently computed in float32)."""
    if not isinstance(config, Config):
        raise ValueError(f"config = {config!r} must be a flexjax.Config")
    if config.dtype == "float64" and not jax.config.jax_enable_x64:
        raise ValueError(
            "Config.dtype = 'float64' needs 64-bit JAX; allowed: call "
            "jax.config.update('jax_enable_x64', True) before simulating, or use "
            "Config(dtype='float32')"
        )


def _check_scalar_params(params: Params) -> None:
    leaves = jax.tree_util.tree_leaves_with_path(params)
    for (path, leaf), core in zip(leaves, core_ndims(params)):
        if isinstance(leaf, jax.core.Tracer):
            continue
        if np.ndim(leaf) != core:
            name = jax.tree_util.keystr(path)
            what = "scalar leaves" if core == 0 else f"knots of shape ({n_knots(params.gains)},)"
            raise ValueError(
                f"Params{name} has shape {np.shape(leaf)}; simulate() takes one scenario "
                f"({what}); allowed: one scenario here, or use flexjax.simulate_batch for batches"
            )


def simulate(params: Params, config: Config | None = None, *, series: bool = True) -> Result:
    """Simulate the closed loop of Fig. 3 for one scenario.

    Args:
        params: plant, nominal model, environment, impedance design and gains.
        config: static choices (surface, observer, T, history, dtype, SPEC switches).
        series: also return the time series (costs n_samples x 14 values of memory).

    Returns:
        ``Result(metrics, series)``; ``metrics.status`` is 0 ok, 1 saturated, 2 diverged.
        Differentiable with respect to every leaf of ``params``.

    Bad input raises ``ValueError`` naming it (``Params.plant.m``), and so does a run whose
    estimated memory (series, fractional histories) exceeds the memory available, before
    anything is allocated (``FLEXJAX_AVAILABLE_MEMORY``, in bytes, overrides the measurement).
    """
    config = Config() if config is None else config
    if not isinstance(params, Params):
        raise ValueError(f"params = {params!r} must be a flexjax.Params (see flexjax.preset)")
    check_config(config)
    _check_scalar_params(params)
    check_fits(
        "simulate",
        config,
        series_values=len(Series._fields) if series else 0,
        knots=n_knots(params.gains),
    )
    traced = any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree.leaves(params))
    compiled = config if traced else config.primal()  # concrete: never differentiated
    return _run_jit(params, config=compiled, series=series, zeros=known_zeros(params))
