"""Block I alone, driven by a voltage sequence: the plant of the closed loop replayed open
loop (one jitted ``lax.scan``, batchable, differentiable).

Sample k holds the state at t_k = k T; the command u_k is clipped by the amplifier and held
over [t_k, t_k+1), exactly as the closed loop holds its V (``stages.advance``): the same
hybrid step (friction and wall as modes, events located), the same per-run constants, so
fed the closed loop's own V it gives the closed loop's plant trajectory to rounding.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._plant.hybrid import hybrid_step, initial_modes
from .._plant.params import Params
from .._plant.plant import (
    PlantModes,
    PlantState,
    amplifier,
    coupling_torque,
    plant_constants,
    rk4_step,
    wall_force,
)
from .config import Config
from .metrics import DIVERGED, OK, SATURATED


class PlantSeries(NamedTuple):
    """The plant's trajectory, one value per sample (angles in rad)."""

    t: jnp.ndarray  # s
    V: jnp.ndarray  # amplifier output held over [t_k, t_k+1), V
    theta_l: jnp.ndarray  # load angle
    theta_l_rate: jnp.ndarray  # its rate, rad/s
    theta_t: jnp.ndarray  # tip angle
    theta_t_rate: jnp.ndarray  # its rate, rad/s
    Gamma_l: jnp.ndarray  # coupling torque (7), N m
    F_e: jnp.ndarray  # contact force (10), N
    friction: jnp.ndarray  # friction mode: +1 / -1 sliding, 0 stuck (int32; hybrid plant)
    wall: jnp.ndarray  # 1 while the tip is in the wall (int32)


class PlantResult(NamedTuple):
    """What :func:`simulate_plant` returns: the series and a status (0 ok, 1 the command
    was clipped by the amplifier somewhere, 2 diverged: the state kept from then on)."""

    series: PlantSeries
    status: jnp.ndarray


def at_rest(theta_l, dtype=None) -> PlantState:
    """The arm at rest at load angle ``theta_l``: no deflection, no motion."""
    angle = jnp.asarray(theta_l, dtype)
    zero = jnp.zeros_like(angle)
    return PlantState(angle, zero, angle, zero)


def plant_scan(params: Params, voltage, config: Config, start, modes, zeros, batch_axis=None):
    """The scan behind :func:`simulate_plant` (``start``: the PlantState at t_0, ``modes``
    its PlantModes or None for the paper integration). Returns ``PlantResult``."""
    dtype = jnp.dtype(config.dtype)
    params = jax.tree.map(lambda x: jnp.asarray(x, dtype), params)
    plant, env = params.plant, params.environment
    constants = plant_constants(plant)
    volts = amplifier(plant, jnp.asarray(voltage, dtype))
    hybrid = config.integration == "hybrid"
    limit = config.divergence_angle

    def advance(x, m, v):
        if hybrid:
            return hybrid_step(
                plant, env, x, m, v, config.dt, substeps=config.substeps,
                friction_width=config.friction_width, contact_width=config.contact_width,
                zeros=zeros, constants=constants, batch_axis=batch_axis,
            )  # fmt: skip
        h = config.dt / config.substeps

        def paper(_, y):
            return rk4_step(
                plant, env, y, v, h, config.stick_threshold, config.friction_width,
                config.contact_width, zeros=zeros, constants=constants,
            )  # fmt: skip

        return jax.lax.fori_loop(0, config.substeps, paper, x), m

    def step(carry, v):
        x, m, diverged = carry
        torque = coupling_torque(plant, x.theta_l - x.theta_t)
        if hybrid:
            in_wall = m.wall
        else:
            in_wall = (x.theta_t >= env.theta_c).astype(jnp.int32)
        force = in_wall.astype(dtype) * wall_force(plant, env, x.theta_t, x.theta_t_rate)
        friction = m.slip if hybrid else jnp.sign(x.theta_l_rate).astype(jnp.int32)
        out = (x, v, torque, force, friction, in_wall)
        new, new_modes = advance(x, m, v)
        ok = jnp.all(jnp.array([jnp.all(jnp.isfinite(a)) for a in new]))
        ok = ok & (jnp.abs(new.theta_l) < limit) & (jnp.abs(new.theta_t) < limit) & ~diverged
        x = jax.tree.map(lambda a, b: jnp.where(ok, a, b), new, x)
        if hybrid:
            m = jax.tree.map(lambda a, b: jnp.where(ok, a, b), new_modes, m)
        return (x, m, diverged | ~ok), out

    dummy = PlantModes(jnp.zeros((), jnp.int32), jnp.zeros((), jnp.int32))
    carry = (start, modes if hybrid else dummy, jnp.zeros((), bool))
    (_, _, diverged), (x, v, torque, force, friction, wall) = jax.lax.scan(step, carry, volts)
    n = volts.shape[0]
    t = jnp.arange(n, dtype=dtype) * jnp.asarray(config.dt, dtype)
    series = PlantSeries(
        t=t, V=v, theta_l=x.theta_l, theta_l_rate=x.theta_l_rate, theta_t=x.theta_t,
        theta_t_rate=x.theta_t_rate, Gamma_l=torque, F_e=force, friction=friction, wall=wall,
    )  # fmt: skip
    clipped = jnp.any(jnp.abs(jnp.asarray(voltage, dtype)[: n - 1]) > plant.v_sat)
    status = jnp.where(diverged, DIVERGED, jnp.where(clipped, SATURATED, OK))
    return PlantResult(series, status.astype(jnp.int32))


def _scan_from_rest(params, voltage, config, theta_l0, zeros, batch_axis=None):
    start = at_rest(theta_l0, config.dtype)
    start = jax.tree.map(lambda a: jnp.asarray(a, config.dtype), start)
    modes = initial_modes(params.environment, start)
    return plant_scan(params, voltage, config, start, modes, zeros, batch_axis)


def check_voltage(voltage, what: str = "voltage") -> np.ndarray:
    """``voltage`` as a finite 1-D float array of at least two samples, or ``ValueError``."""
    arr = np.asarray(voltage)
    if arr.dtype.kind not in "fiu" or arr.ndim != 1 or arr.shape[0] < 2:
        raise ValueError(
            f"{what} has shape {arr.shape} and dtype {arr.dtype}; allowed: a 1-D sequence of "
            "at least 2 numbers (the command u_k of each sample, V)"
        )
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        raise ValueError(f"{what}[{bad[0]}] = {arr[bad[0]]!r}; allowed: finite numbers (V)")
    return arr.astype(float)
