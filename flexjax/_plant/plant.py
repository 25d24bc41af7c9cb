"""Block I: DC motor + gear, flexible link, environment, amplifier; eqs. (4)-(10).

State ``PlantState`` (rad, rad/s); ``plant_rhs`` gives its time derivative at a held
voltage; ``rk4_step`` advances it by one step T.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from .params import Environment, Plant


class PlantState(NamedTuple):
    """theta_l: load angle (motor after gear); theta_t: tip angle; *_rate: their rates."""

    theta_l: jnp.ndarray
    theta_l_rate: jnp.ndarray
    theta_t: jnp.ndarray
    theta_t_rate: jnp.ndarray


class PlantModes(NamedTuple):
    """The discrete state of the hybrid plant (``hybrid``), int32.

    slip: friction mode of (5): +1 / -1 sliding with the sign of the motor rate (friction
        Gamma_c slip), 0 stuck (theta_l' = theta_l'' = 0, the friction holding the motor);
    wall: 1 while the tip is in the wall of (10) (F_e acts), else 0.
    """

    slip: jnp.ndarray
    wall: jnp.ndarray


class PlantConstants(NamedTuple):
    """What (4) and (6) divide by or derive from the parameters alone: computed once per
    run, before the scan (``plant_constants``), so the loop body multiplies."""

    load_inertia_inv: jnp.ndarray  # 1 / (J n^2)
    tip_inertia_inv: jnp.ndarray  # 1 / (m l^2)
    damping: jnp.ndarray  # c_d of (6)
    viscous: jnp.ndarray  # v n^2
    unit: jnp.ndarray | None = None  # 1.0, known only at run time (see ``materialize``)


def plant_constants(plant: Plant) -> PlantConstants:
    """The per-run constants of ``plant``."""
    return PlantConstants(
        load_inertia_inv=1.0 / (plant.J * plant.n**2),
        tip_inertia_inv=1.0 / (plant.m * plant.l**2),
        damping=link_damping(plant),
        viscous=plant.v * plant.n**2,
        unit=jax.lax.stop_gradient(plant.n / plant.n),
    )


def materialize(tree, constants: PlantConstants):
    """``tree`` unchanged (each float leaf divided by a run-time 1.0), computed once.

    XLA's CPU fusion duplicates cheap elementwise producers into each of their consumers,
    so a value read by many later kernels (an RK4 stage, an event time) is recomputed in
    each; a division is an expensive op it does not duplicate, so its result is stored
    and read. (``jax.lax.optimization_barrier`` is removed before fusion on CPU.)"""
    if constants is None or constants.unit is None:
        return tree
    leaves, treedef = jax.tree.flatten(tree)
    floats = [i for i, x in enumerate(leaves) if jnp.issubdtype(x.dtype, jnp.floating)]
    if not floats:
        return tree
    # one stacked array: one kernel writes all of them (not one kernel per leaf)
    stacked = jnp.stack([leaves[i] for i in floats]) / constants.unit
    for j, i in enumerate(floats):
        leaves[i] = stacked[j]
    return jax.tree.unflatten(treedef, leaves)


def link_damping(plant: Plant):
    """c_d = 2 xi l sqrt(m K1), the damping coefficient of (6)."""
    return 2.0 * plant.xi * plant.l * jnp.sqrt(plant.m * plant.K1)


def coupling_torque(plant: Plant, deflection):
    """Gamma_l = K1 delta + K3 delta^3, eq. (7), with delta = theta_l - theta_t."""
    return plant.K1 * deflection + plant.K3 * deflection**3


def coulomb_torque(plant: Plant, motor_rate, voltage, stick_threshold, width=0.0):
    """Motor-side Coulomb friction, eq. (5).

    Moving (|n theta_l'| >= threshold): Gamma_c sign(n theta_l'); stopped:
    sign(V) min(K|V|, Gamma_c). ``width > 0`` replaces both by Gamma_c tanh(rate / width).
    """
    if width > 0.0:
        return plant.gamma_c * jnp.tanh(motor_rate / width)
    moving = jnp.abs(motor_rate) >= stick_threshold
    stuck = jnp.sign(voltage) * jnp.minimum(plant.K * jnp.abs(voltage), plant.gamma_c)
    return jnp.where(moving, plant.gamma_c * jnp.sign(motor_rate), stuck)


def motor_drive(plant: Plant, motor_rate, voltage, stick_threshold, width=0.0):
    """Net motor torque at the load, K n V - n Gamma_coul of (4).

    Stopped below breakaway it is exactly zero: written as n sign(V) max(K|V| - Gamma_c, 0)
    rather than as a difference that roundoff would leave slightly non-zero.
    """
    applied = plant.K * plant.n * voltage
    if width > 0.0:
        return applied - plant.n * coulomb_torque(plant, motor_rate, voltage, 0.0, width)
    moving = jnp.abs(motor_rate) >= stick_threshold
    sliding = applied - plant.n * plant.gamma_c * jnp.sign(motor_rate)
    stuck = (
        plant.n * jnp.sign(voltage) * jnp.maximum(plant.K * jnp.abs(voltage) - plant.gamma_c, 0.0)
    )
    return jnp.where(moving, sliding, stuck)


def wall_force(plant: Plant, env: Environment, theta_t, theta_t_rate):
    """k_e l (theta_t - theta_c) + v_e l theta_t', the force of (10) while in the wall."""
    return env.k_e * plant.l * (theta_t - env.theta_c) + env.v_e * plant.l * theta_t_rate


def holding_torque(plant: Plant, voltage, torque):
    """K V - Gamma_l / n: the motor-side friction that holds a stuck motor (theta_l'' = 0
    in (4)); the motor stays stuck while it is within +-Gamma_c."""
    return plant.K * voltage - torque / plant.n


def contact_force(plant: Plant, env: Environment, theta_t, theta_t_rate, width=0.0):
    """F_e = k_e l (theta_t - theta_c) + v_e l theta_t', eq. (10), while theta_t >= theta_c.

    ``width > 0`` (rad) replaces the contact switch by a smooth gate of that width.
    """
    force = wall_force(plant, env, theta_t, theta_t_rate)
    if width > 0.0:
        return force * 0.5 * (1.0 + jnp.tanh((theta_t - env.theta_c) / width))
    return jnp.where(theta_t >= env.theta_c, force, 0.0)


def plant_rhs(
    plant: Plant,
    env: Environment,
    state: PlantState,
    voltage,
    stick_threshold,
    friction_width=0.0,
    contact_width=0.0,
    *,
    torque=None,
    force=None,
    zeros=(),
    constants: PlantConstants | None = None,
    modes: PlantModes | None = None,
):
    """Time derivative of the plant state at held voltage V, eqs. (4), (6) (SPEC reading).

    J n^2 theta_l'' = K n V - v n^2 theta_l' - n Gamma_coul - Gamma_l;
    m l^2 theta_t'' = Gamma_l - c_d cos(alpha delta) theta_t' - m g l cos theta_t - F_e l.
    ``torque`` (Gamma_l, (7)) and ``force`` (F_e, (10)) at ``state``, when already known;
    ``zeros``: parameters known to be zero ("g", "alpha"), whose terms are left out;
    ``constants``: ``plant_constants(plant)``, when already known.
    ``modes``: the hybrid plant's modes (``PlantModes``): then friction and wall follow the
    modes, not the state (stuck: theta_l'' = 0; sliding: Gamma_c slip; F_e while ``wall``),
    except where ``friction_width`` or ``contact_width`` smooths them.
    """
    c = plant_constants(plant) if constants is None else constants
    deflection = state.theta_l - state.theta_t
    if torque is None:
        torque = coupling_torque(plant, deflection)
    if modes is None or friction_width > 0.0:
        motor_rate = plant.n * state.theta_l_rate
        drive = motor_drive(plant, motor_rate, voltage, stick_threshold, friction_width)
        load_accel = (drive - c.viscous * state.theta_l_rate - torque) * c.load_inertia_inv
    else:
        slip = modes.slip.astype(state.theta_l.dtype)
        drive = plant.n * (plant.K * voltage - plant.gamma_c * slip)
        load_accel = (
            jnp.abs(slip) * (drive - c.viscous * state.theta_l_rate - torque) * c.load_inertia_inv
        )
    if force is None:
        if modes is None or contact_width > 0.0:
            force = contact_force(plant, env, state.theta_t, state.theta_t_rate, contact_width)
        else:
            force = modes.wall.astype(state.theta_t.dtype) * wall_force(
                plant, env, state.theta_t, state.theta_t_rate
            )
    if "alpha" in zeros:
        damping = c.damping * state.theta_t_rate
    else:
        damping = c.damping * jnp.cos(plant.alpha * deflection) * state.theta_t_rate
    tip_torque = torque - damping
    if "g" not in zeros:
        tip_torque = tip_torque - plant.m * plant.g * plant.l * jnp.cos(state.theta_t)
    tip_accel = (tip_torque - force * plant.l) * c.tip_inertia_inv
    return PlantState(state.theta_l_rate, load_accel, state.theta_t_rate, tip_accel)


def rk4_step(
    plant: Plant,
    env: Environment,
    state: PlantState,
    voltage,
    dt,
    stick_threshold,
    friction_width=0.0,
    contact_width=0.0,
    zeros=(),
    constants: PlantConstants | None = None,
) -> PlantState:
    """One classical RK4 step of length dt with V held over the step."""
    constants = plant_constants(plant) if constants is None else constants

    def f(x):
        return plant_rhs(
            plant, env, x, voltage, stick_threshold, friction_width, contact_width,
            zeros=zeros, constants=constants,
        )  # fmt: skip

    return rk4(f, state, dt)


def rk4(f, state: PlantState, dt, first: PlantState | None = None, *, once=None) -> PlantState:
    """One classical RK4 step of x' = f(x) of length dt (``first``: f(state), if known).

    ``once``: applied to each stage (``materialize``: each stage computed once for all four
    state outputs, not fused into, and so recomputed in, each output's kernel)."""

    def add(x, k, h):
        return PlantState(*(xi + h * ki for xi, ki in zip(x, k)))

    once = (lambda k: k) if once is None else once

    k1 = once(f(state) if first is None else first)
    k2 = once(f(add(state, k1, 0.5 * dt)))
    k3 = once(f(add(state, k2, 0.5 * dt)))
    k4 = once(f(add(state, k3, dt)))
    return PlantState(
        *(
            x + dt / 6.0 * (a + 2.0 * b + 2.0 * c + d)
            for x, a, b, c, d in zip(state, k1, k2, k3, k4)
        )
    )


def amplifier(plant: Plant, u):
    """V = clip(u, -V_sat, V_sat)."""
    return jnp.clip(u, -plant.v_sat, plant.v_sat)
