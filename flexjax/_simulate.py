"""The closed loop of Fig. 3 as one jitted ``lax.scan`` over the samples t_k = k T.

Per sample (SPEC, "Per step, in order"): Block II estimates and the contact mode,
Block III reference, histories and sliding surface, control law, then one RK4 step of
the plant with V held, then Euler steps of the observer and the impedance filter.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ._config import Config
from ._estimator import contact_gate, estimate
from ._fractional import BlockedGrunwaldLetnikov
from ._impedance import ImpedanceState, impedance_step, inverse_stiffness, reference
from ._metrics import Metrics, MetricSums, accumulate, finalize, init_sums
from ._oustaloup import Oustaloup
from ._params import Params
from ._plant import PlantState, amplifier, contact_force, coupling_torque, plant_rhs, rk4_step
from ._sliding import (
    FRACTIONAL_ORDERS,
    control_law,
    nominal_model,
    order_value,
    surface_terms,
)
from ._soe import SumOfExponentials
from ._trajectory import desired_trajectory

RAD2DEG = 180.0 / np.pi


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


class Result(NamedTuple):
    """What ``simulate`` returns: metrics always, the series when asked for."""

    metrics: Metrics
    series: Series | None


class LoopState(NamedTuple):
    """The scan carry."""

    plant: PlantState
    voltage: jnp.ndarray  # V held over the previous step
    observer: jnp.ndarray  # d hat of (38)
    impedance: ImpedanceState
    integral: jnp.ndarray  # T sum e (PID surface)
    history_error: tuple  # fractional-operator state of e (empty if unused)
    history_rate: tuple  # fractional-operator state of e' (empty if unused)
    sums: MetricSums
    diverged: jnp.ndarray  # bool


def _fractional_operators(config: Config, params: Params, dtype, n_total):
    gains = params.gains
    orders_e, orders_rate = FRACTIONAL_ORDERS[config.surface]
    if config.fractional == "gl":
        method, options = BlockedGrunwaldLetnikov, {}
    elif config.fractional == "soe":
        method, options = SumOfExponentials, {}
    else:
        method = Oustaloup
        options = dict(
            omega_b=params.band.omega_b, omega_h=params.band.omega_h, order=config.oustaloup_order
        )
    make = functools.partial(
        method,
        **options,
        n_history=config.n_history,
        n_total=n_total,
        block=config.block_size,
        dt=config.dt,
        dtype=dtype,
    )
    op_e = make([order_value(n, gains) for n in orders_e]) if orders_e else None
    op_rate = make([order_value(n, gains) for n in orders_rate]) if orders_rate else None
    return op_e, op_rate


def _run(params: Params, config: Config, series: bool):
    dtype = jnp.dtype(config.dtype)
    params = jax.tree.map(lambda x: jnp.asarray(x, dtype), params)
    true, nom, env, design, gains = (
        params.plant,
        params.nominal,
        params.environment,
        params.impedance,
        params.gains,
    )
    dt = config.dt
    model = nominal_model(nom)
    block = config.block_size
    n_blocks = -(-config.n_samples // block)
    n_total = n_blocks * block  # samples past n_samples are padding, masked out below
    op_e, op_rate = _fractional_operators(config, params, dtype, n_total)
    windows = (
        round(config.t_c / dt),
        round(config.t_p / dt),
        round(config.t_steady / dt),
    )
    n_steady = config.n_samples - windows[2]

    ks = jnp.arange(n_total)
    times = ks.astype(dtype) * jnp.asarray(dt, dtype)
    desired = desired_trajectory(times)

    def body(carry: LoopState, xs):
        k, offset, t, angle_d, rate_d, accel_d = xs
        active = k < config.n_samples
        x = carry.plant
        # Block I outputs and Block II estimates
        smoothing = (config.friction_width, config.contact_width)
        accel = plant_rhs(true, env, x, carry.voltage, config.stick_threshold, *smoothing)
        torque = coupling_torque(true, x.theta_l - x.theta_t)
        est = estimate(true, nom, x, accel)
        contact = contact_gate(est.force, design.threshold, config.detection_width)
        force_m = contact * est.force
        # Block III
        if config.impedance_angle == "load":
            imp_angle, imp_rate = x.theta_l, x.theta_l_rate
        else:
            imp_angle, imp_rate = est.tip_angle, est.tip_rate
        inv_kp = inverse_stiffness(design, nom, angle_d, imp_angle, imp_rate, force_m)
        ref = reference(carry.impedance, (angle_d, rate_d, accel_d), inv_kp, force_m)
        # inner loop
        if config.surface_angle == "load":
            error, error_rate = x.theta_l - ref.angle, x.theta_l_rate - ref.rate
        else:
            error, error_rate = est.tip_angle - ref.angle, est.tip_rate - ref.rate
        integral = carry.integral + dt * error
        hist_e, frac_e = carry.history_error, ()
        hist_r, frac_r = carry.history_rate, ()
        if op_e is not None:
            hist_e, frac_e = op_e.step(hist_e, error, k, offset)
        if op_rate is not None:
            hist_r, frac_r = op_rate.step(hist_r, error_rate, k, offset)
        terms = surface_terms(config.surface, gains, error, error_rate, integral, frac_e, frac_r)
        z = -force_m * nom.l / model.inertia
        gain_l = gains.L_free + contact * (gains.L_contact - gains.L_free)
        ctl = control_law(
            gains,
            model,
            terms,
            x.theta_l,
            x.theta_l_rate,
            ref.accel,
            z,
            carry.observer,
            gain_l,
            config.observer,
            config.smooth_sat,
        )
        voltage = amplifier(true, ctl.u)
        # advance
        x_next = rk4_step(true, env, x, voltage, dt, config.stick_threshold, *smoothing)
        observer_next = carry.observer + dt * ctl.d_hat_rate
        impedance_next = impedance_step(carry.impedance, ref.offset_accel, dt)
        small_next = (x_next, observer_next, impedance_next)
        finite = jnp.all(jnp.array([jnp.all(jnp.isfinite(v)) for v in jax.tree.leaves(small_next)]))
        bounded = (jnp.abs(x_next.theta_l) < config.divergence_angle) & (
            jnp.abs(x_next.theta_t) < config.divergence_angle
        )
        ok = finite & bounded & ~carry.diverged
        x_next, observer_next, impedance_next = jax.tree.map(
            lambda new, old: jnp.where(ok, new, old),
            small_next,
            (x, carry.observer, carry.impedance),
        )
        force_true = contact_force(true, env, x.theta_t, x.theta_t_rate, config.contact_width)
        sums = accumulate(
            carry.sums,
            active,
            k,
            windows,
            (angle_d - x.theta_t) * RAD2DEG,
            design.F_d - force_true,
            ctl.u,
            force_true,
            contact,
            true.v_sat,
        )
        new_carry = LoopState(
            x_next,
            voltage,
            observer_next,
            impedance_next,
            integral,
            hist_e,
            hist_r,
            sums,
            carry.diverged | (active & ~ok),
        )
        out = None
        if series:
            out = Series(
                t,
                angle_d,
                ref.angle,
                x.theta_l,
                x.theta_t,
                est.tip_angle,
                force_true,
                est.force,
                torque,
                ctl.u,
                voltage,
                terms.sigma,
                ctl.delta_hat,
                contact,
            )
        return new_carry, out

    zero = jnp.zeros((), dtype)
    empty = jnp.zeros((0,), dtype)
    init = LoopState(
        PlantState(zero, zero, zero, zero),
        zero,
        zero,
        ImpedanceState(zero, zero),
        zero,
        op_e.init() if op_e is not None else empty,
        op_rate.init() if op_rate is not None else empty,
        init_sums(dtype),
        jnp.zeros((), bool),
    )

    def run_block(carry: LoopState, xs):
        start = xs[0][0]
        if op_e is not None:
            carry = carry._replace(history_error=op_e.begin_block(carry.history_error, start))
        if op_rate is not None:
            carry = carry._replace(history_rate=op_rate.begin_block(carry.history_rate, start))
        return jax.lax.scan(body, carry, xs)

    if config.remat:
        run_block = jax.checkpoint(run_block)
    offsets = jnp.tile(jnp.arange(block), n_blocks)
    xs = jax.tree.map(
        lambda a: a.reshape(n_blocks, block, *a.shape[1:]), (ks, offsets, times, *desired)
    )
    final, outputs = jax.lax.scan(run_block, init, xs)
    if series:
        outputs = jax.tree.map(
            lambda a: a.reshape(n_total, *a.shape[2:])[: config.n_samples], outputs
        )
    metrics = finalize(final.sums, dt, config.horizon, n_steady, final.diverged)
    return Result(metrics, outputs)


_run_jit = jax.jit(_run, static_argnames=("config", "series"))


def check_dtype(config: Config) -> None:
    """float64 needs x64 mode; say so instead of silently computing in float32."""
    if config.dtype == "float64" and not jax.config.jax_enable_x64:
        raise ValueError(
            "Config.dtype = 'float64' needs 64-bit JAX; allowed: call "
            "jax.config.update('jax_enable_x64', True) before simulating, or use "
            "Config(dtype='float32')"
        )


def _check_scalar_params(params: Params) -> None:
    for path, leaf in jax.tree_util.tree_leaves_with_path(params):
        if isinstance(leaf, jax.core.Tracer):
            continue
        if np.ndim(leaf) != 0:
            name = jax.tree_util.keystr(path)
            raise ValueError(
                f"Params{name} has shape {np.shape(leaf)}; simulate() takes one scenario "
                "(scalar leaves); allowed: scalars here, or use flexjax.simulate_batch for batches"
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
    """
    config = Config() if config is None else config
    if not isinstance(params, Params):
        raise ValueError(f"params = {params!r} must be a flexjax.Params (see flexjax.preset)")
    if not isinstance(config, Config):
        raise ValueError(f"config = {config!r} must be a flexjax.Config")
    check_dtype(config)
    _check_scalar_params(params)
    return _run_jit(params, config, series)
