"""Block I as a hybrid system: stick-slip friction (5) and the wall (10) as modes whose
switching events are located inside each plant substep (SPEC, "Integration").

Evaluating (5) inside every RK4 stage does not converge: friction alone moves the motor
rate by T Gamma_c / J ~ 0.22 rad/s per 1 ms step, so the stopped branch is almost never hit,
and its torque balances the drive, not the coupling torque. Here friction is Karnopp's
model with a mode (``PlantModes.slip``): sliding, Gamma_c sign(motor rate); stuck,
theta_l' = theta_l'' = 0 with the friction equal to the holding torque K V - Gamma_l / n
while that is within +-Gamma_c. The wall of (10) is a mode too (``PlantModes.wall``).

A substep of length h with V held (``substep``):

1. *settle*: the modes are brought in line with the state: a stuck motor whose holding
   torque has left +-Gamma_c (V changed at the sample) slides towards it;
2. one RK4 step in the current modes; the event functions are checked at its end;
3. where one changed sign (only then: a ``lax.cond``, see ``substep``), on that step's
   cubic Hermite dense output (values and right-hand sides at both ends: fourth-order
   accurate): the motor rate reaching zero (sliding), the
   holding torque leaving +-Gamma_c (stuck), the tip crossing theta_c. Where one changes
   sign, its time is found by a fixed number of safeguarded Newton iterations (jit- and
   vmap-friendly; the last iterate is a Newton step, so the gradient carries the event
   time's sensitivity, -(d phi / d p) / (d phi / d t)); the earliest event is taken, the
   state interpolated there and its mode switched: a stop sticks when the holding torque is
   within +-Gamma_c, else the motor slides the other way; a breakaway slides towards the
   holding torque; the wall is entered or left;
4. the rest of the substep in the new modes: one RK4 step (with ``EVENTS_PER_SUBSTEP`` > 1,
   a substep of its own, locating one event fewer).

One event per substep is located; a second inside the same substep (rare: a few events
per run happen at all) is caught by the next substep's settle, to first order.
``Config.substeps`` > 1 shrinks that too.
Values that many later kernels read (the RK4 stages, the event work's operands) are
computed once (``materialize``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .params import Environment, Plant
from .plant import (
    PlantConstants,
    PlantModes,
    PlantState,
    coupling_torque,
    holding_torque,
    materialize,
    plant_rhs,
    rk4,
)

# Events located in one substep; the next one is caught by the next substep's settle. 2
# changed no measured J (the stiff-wall case of tuning.PLANT_SUBSTEPS included) and made
# reverse-mode compiles ~1.4x longer.
EVENTS_PER_SUBSTEP = 1
# Newton iterations from the secant start: J converged to roundoff at 2 (the same digits
# at 3 and 4, measured on the tuning study's gain sets).
NEWTON_ITERATIONS = 2


def initial_modes(env: Environment, state: PlantState) -> PlantModes:
    """At rest: stuck; in the wall where theta_t >= theta_c."""
    slip = jnp.zeros(jnp.shape(state.theta_l), jnp.int32)
    return PlantModes(slip=slip, wall=(state.theta_t >= env.theta_c).astype(jnp.int32))


def _sign(x):
    return jnp.where(x >= 0, 1, -1).astype(jnp.int32)


def _cubic(y0, d0, y1, d1, h):
    """Coefficients (c0, c1, c2, c3) in s = t / h of the cubic Hermite interpolant on [0, h]
    with values y and derivatives d at both ends."""
    a, b = h * d0, h * d1
    return y0, a, 3.0 * (y1 - y0) - 2.0 * a - b, 2.0 * (y0 - y1) + a + b


def _at(c, s):
    """The cubic ``c`` and its s-derivative at s (Horner)."""
    c0, c1, c2, c3 = c
    return c0 + s * (c1 + s * (c2 + s * c3)), c1 + s * (2.0 * c2 + s * 3.0 * c3)


def _root(phi, start, end, triggered):
    """The s in [0, 1] where ``phi`` (s -> (value, d value / ds); phi(0) = ``start`` >= 0,
    phi(1) = ``end`` < 0 where ``triggered``) crosses zero: safeguarded Newton from the
    secant, a fixed number of iterations."""
    one = jnp.ones_like(start)
    gap = jnp.where(triggered, start - end, one)
    s = jnp.where(triggered, start / gap, one)
    lo, hi = jnp.zeros_like(start), one
    for _ in range(NEWTON_ITERATIONS):
        value, slope = phi(s)
        lo = jnp.where(value >= 0, s, lo)
        hi = jnp.where(value < 0, s, hi)
        newton = s - value / jnp.where(slope != 0, slope, -one)
        inside = (newton >= lo) & (newton <= hi)
        s = jnp.where(inside, newton, 0.5 * (lo + hi))
    return s


def settle(plant: Plant, env: Environment, state: PlantState, modes: PlantModes, voltage):
    """Modes in line with the state at the start of a substep (step 1 of the module doc):
    a stuck motor whose holding torque left +-Gamma_c slides towards it; a sliding motor
    whose rate already crossed zero (a second event of a substep) stops there and sticks or
    reverses; the wall mode follows theta_t across theta_c."""
    torque = coupling_torque(plant, state.theta_l - state.theta_t)
    hold = holding_torque(plant, voltage, torque)
    free = jnp.abs(hold) > plant.gamma_c
    after_stop = jnp.where(free, _sign(hold), 0)
    missed = modes.slip * jnp.sign(state.theta_l_rate).astype(jnp.int32) < 0
    slip = jnp.where((modes.slip == 0) | missed, after_stop, modes.slip)
    rate = jnp.where(missed, jnp.zeros_like(state.theta_l_rate), state.theta_l_rate)
    wall = jnp.where(
        (modes.wall == 0) & (state.theta_t > env.theta_c),
        1,
        jnp.where((modes.wall == 1) & (state.theta_t < env.theta_c), 0, modes.wall),
    )
    return state._replace(theta_l_rate=rate), PlantModes(slip=slip, wall=wall.astype(jnp.int32))


def substep(
    plant: Plant,
    env: Environment,
    state: PlantState,
    modes: PlantModes,
    voltage,
    h,
    *,
    friction_width=0.0,
    contact_width=0.0,
    zeros=(),
    constants: PlantConstants | None = None,
    batch_axis: str | None = None,
    events: int | None = None,
) -> tuple[PlantState, PlantModes]:
    """One substep of length h with V held, up to ``events`` events located (default
    ``EVENTS_PER_SUBSTEP``; module doc): after the first, the rest of the substep is itself
    a substep locating one event fewer.

    The event work (step 3's location and step 4) runs under a ``lax.cond``: for one
    scenario only where an event happened; inside a batch vmapped with ``batch_axis``, only
    at samples where one happened in some scenario of the batch (a scenario without an
    event keeps its plain step either way)."""
    friction_events = friction_width == 0.0
    wall_events = contact_width == 0.0
    events = EVENTS_PER_SUBSTEP if events is None else events

    def f(x, m):
        return plant_rhs(
            plant, env, x, voltage, 0.0, friction_width, contact_width,
            zeros=zeros, constants=constants, modes=m,
        )  # fmt: skip

    def once(tree):
        return materialize(tree, constants)

    state, modes = settle(plant, env, state, modes, voltage)
    k0 = f(state, modes)
    # each stage computed once for the four state outputs (not recomputed in each output's
    # kernel): 516 -> 362 multiply/add ops per scenario-sample, PD x 1,024 0.81 -> 0.71 s
    end = rk4(lambda x: f(x, modes), state, h, k0, once=once)
    if not (friction_events or wall_events):
        return end, modes
    stuck = modes.slip == 0
    one = jnp.ones_like(state.theta_l)

    def hold_at(tip_angle):
        return holding_torque(plant, voltage, coupling_torque(plant, state.theta_l - tip_angle))

    # event functions: >= 0 at the start of the step, < 0 where the event happened in it
    exit_side = jnp.where(hold_at(end.theta_t) >= 0, one, -one)
    slip = modes.slip.astype(one.dtype)
    side = jnp.where(modes.wall == 1, one, -one)
    f_start = jnp.where(
        stuck, plant.gamma_c - exit_side * hold_at(state.theta_t), slip * state.theta_l_rate
    )
    f_end = jnp.where(
        stuck, plant.gamma_c - exit_side * hold_at(end.theta_t), slip * end.theta_l_rate
    )
    w_start = side * (state.theta_t - env.theta_c)
    w_end = side * (end.theta_t - env.theta_c)
    f_hit = (f_end < 0) if friction_events else jnp.zeros(jnp.shape(stuck), bool)
    w_hit = (w_end < 0) if wall_events else jnp.zeros(jnp.shape(stuck), bool)
    event = f_hit | w_hit

    def located(_):
        # computed once for the event work below (where the lax.cond is real, its operands
        # are anyway; under a vmap of simulate it is a select, and XLA would re-derive them)
        state_, k0_, end_ = once((state, k0, end))
        return _located(state_, k0_, end_)

    def _located(state, k0, end):
        k1 = once(f(end, modes))
        tip = _cubic(state.theta_t, state.theta_t_rate, end.theta_t, end.theta_t_rate, h)
        # sliding: the motor rate's cubic; stuck: the holding torque along the tip's cubic
        rate = _cubic(state.theta_l_rate, k0.theta_l_rate, end.theta_l_rate, k1.theta_l_rate, h)
        signal = tuple(jnp.where(stuck, a, b) for a, b in zip(tip, rate))

        def friction_phi(s):
            y, dy = _at(signal, s)
            stiffness = plant.K1 + 3.0 * plant.K3 * (state.theta_l - y) ** 2
            stuck_phi = plant.gamma_c - exit_side * hold_at(y)
            stuck_slope = -exit_side * stiffness * dy / plant.n
            return jnp.where(stuck, stuck_phi, slip * y), jnp.where(stuck, stuck_slope, slip * dy)

        def wall_phi(s):
            tip_s, tip_ds = _at(tip, s)
            return side * (tip_s - env.theta_c), side * tip_ds

        never = 2.0 * one
        s_f = jnp.where(f_hit, _root(friction_phi, f_start, f_end, f_hit), never)
        s_w = jnp.where(w_hit, _root(wall_phi, w_start, w_end, w_hit), never)
        s_f, s_w = once((s_f, s_w))
        friction_first = f_hit & (s_f <= s_w)
        wall_first = event & ~friction_first
        s = jnp.where(event, jnp.minimum(s_f, s_w), one)

        at = PlantState(
            *(_at(_cubic(a, b, c, d, h), s)[0] for a, b, c, d in zip(state, k0, end, k1))
        )
        at = at._replace(
            theta_l=jnp.where(stuck, state.theta_l, at.theta_l),
            theta_l_rate=jnp.where(friction_first | stuck, 0.0, at.theta_l_rate),
            theta_t=jnp.where(wall_first, env.theta_c, at.theta_t),
        )
        hold = hold_at(at.theta_t)
        stopped = jnp.where(jnp.abs(hold) > plant.gamma_c, _sign(hold), 0)
        breakaway = exit_side.astype(jnp.int32)
        new_slip = jnp.where(friction_first, jnp.where(stuck, breakaway, stopped), modes.slip)
        new_wall = jnp.where(wall_first, 1 - modes.wall, modes.wall)
        switched = PlantModes(slip=new_slip.astype(jnp.int32), wall=new_wall.astype(jnp.int32))
        at, s = once((at, s))
        if events > 1:
            rest, switched = substep(
                plant, env, at, switched, voltage, (1.0 - s) * h,
                friction_width=friction_width, contact_width=contact_width, zeros=zeros,
                constants=constants, batch_axis=batch_axis, events=events - 1,
            )  # fmt: skip
        else:
            rest = rk4(lambda x: f(x, switched), at, (1.0 - s) * h, once=once)
        final = jax.tree.map(lambda a, b: jnp.where(event, a, b), rest, end)
        final_modes = jax.tree.map(lambda a, b: jnp.where(event, a, b), switched, modes)
        return final, final_modes

    def plain(_):
        return end, modes

    anywhere = (
        event if batch_axis is None else jax.lax.psum(event.astype(jnp.int32), batch_axis) > 0
    )
    # reverse mode recomputes the event work instead of storing its intermediates (the same
    # values; gradients to rounding, 6e-15 relative at most on the scheduled d = 48 one):
    # one 10 s PD^mu gradient, medians of three on 2 cores, 10.4 -> 8.9 s of compile,
    # 11.2 -> 8.5 ms a run; forward mode and the primal are unchanged
    located = jax.checkpoint(located, prevent_cse=False)
    return jax.lax.cond(anywhere, located, plain, None)


def hybrid_step(
    plant: Plant,
    env: Environment,
    state: PlantState,
    modes: PlantModes,
    voltage,
    dt,
    *,
    substeps: int = 1,
    friction_width=0.0,
    contact_width=0.0,
    zeros=(),
    constants: PlantConstants | None = None,
    batch_axis: str | None = None,
) -> tuple[PlantState, PlantModes]:
    """The plant over one controller sample dt, V held: ``substeps`` substeps of dt / K
    (``batch_axis``: the vmap axis name of a batch, see ``substep``)."""
    h = dt / substeps

    def one(carry):
        x, m = carry
        return substep(
            plant, env, x, m, voltage, h, friction_width=friction_width,
            contact_width=contact_width, zeros=zeros, constants=constants,
            batch_axis=batch_axis,
        )  # fmt: skip

    if substeps == 1:
        return one((state, modes))
    return jax.lax.fori_loop(0, substeps, lambda _, c: one(c), (state, modes))
