"""One sample of the closed loop of Fig. 3 as named stages (SPEC, "Per step, in order").

* ``estimate``: Block I outputs (Gamma_l (7), F_e (10)) and Block II estimates (16), (17)
  with the contact mode, at the current state and the previous held voltage;
* ``control``: Block III reference (19)-(23), errors (26)-(28), fractional operators,
  the sliding surface and the control law (31)-(40);
* ``advance``: the plant over the sample with V held (``_plant/hybrid.py``, or the paper's RK4 with
  (5) in every stage), Euler steps of the observer (40) and
  the impedance filter (20);
* ``guard``: once a scenario leaves the finite, bounded region it keeps its last state
  (the check is made on the proposed motion; the choice between it and the kept one is
  made where the next sample reads it, so the check is computed once per sample);
* ``record``: the section-5 metric sums (49), (50).

Each stage is a pure function of keyword arguments; what it returns is a NamedTuple.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from .._control.estimator import Estimate, contact_gate
from .._control.estimator import estimate as block_ii
from .._control.impedance import (
    ImpedanceState,
    Reference,
    impedance_step,
    inverse_stiffness,
    reference,
)
from .._control.schedule import Schedule
from .._control.sliding import Control, NominalModel, control_law
from .._control.surfaces import Surface, SurfaceTerms
from .._fractional.operator import FractionalOperator
from .._plant.hybrid import hybrid_step
from .._plant.params import Params
from .._plant.plant import (
    PlantConstants,
    PlantModes,
    PlantState,
    amplifier,
    contact_force,
    coupling_torque,
    plant_rhs,
    rk4_step,
    wall_force,
)
from .config import Config
from .metrics import MetricSums, accumulate

RAD2DEG = 180.0 / jnp.pi


class Run(NamedTuple):
    """What every sample of one run reads (built once per run, before the scan)."""

    config: Config
    params: Params  # leaves cast to the run's dtype
    model: NominalModel  # (26) from the nominal plant
    surface: Surface
    op_error: FractionalOperator | None  # orders of e (None: the surface needs none)
    op_rate: FractionalOperator | None  # orders of e'
    windows: tuple[int, int, int]  # last sample of e_p, first of e_f, first of the steady F_e
    zeros: tuple[str, ...] = ()  # parameters known to be zero ("g", "alpha"): terms left out
    constants: PlantConstants | None = None  # plant_constants(params.plant), before the scan
    batch_axis: str | None = None  # the vmap axis name of a batch (hybrid plant's events)


class Sample(NamedTuple):
    """The scan input of one sample t_k."""

    k: jnp.ndarray  # sample index
    offset: jnp.ndarray  # index inside its block
    t: jnp.ndarray  # t_k, s
    angle_d: jnp.ndarray  # theta_d (51), rad
    rate_d: jnp.ndarray  # its rate, rad/s
    accel_d: jnp.ndarray  # its acceleration, rad/s^2
    knot_weights: jnp.ndarray | None = None  # hat weights (K,) of a time Schedule's knots


class Motion(NamedTuple):
    """The states advanced by ``advance`` (and kept by ``guard``)."""

    plant: PlantState
    observer: jnp.ndarray  # d hat of (38)
    impedance: ImpedanceState
    modes: PlantModes | None = None  # friction and wall modes (integration="hybrid")


class LoopState(NamedTuple):
    """The scan carry."""

    proposed: Motion  # advanced by the last sample, not yet accepted
    kept: Motion  # the motion of the last sample (accepted, or kept from before)
    accepted: jnp.ndarray  # bool: whether ``proposed`` passed the guard
    voltage: jnp.ndarray  # V held over the previous step
    integral: jnp.ndarray  # T sum e (PID surface)
    history_error: object  # fractional-operator state of e (empty if unused)
    history_rate: object  # fractional-operator state of e' (empty if unused)
    sums: MetricSums
    diverged: jnp.ndarray  # bool


class Sensing(NamedTuple):
    """Block I outputs and Block II estimates at one sample."""

    torque: jnp.ndarray  # Gamma_l (7) at the state, N m
    force: jnp.ndarray  # true F_e (10) at the state, N
    estimate: Estimate  # theta_t hat, its rates and F_e hat (16), (17)
    contact: jnp.ndarray  # contact mode, 1 in contact (Fig. 6)
    force_m: jnp.ndarray  # F_m = contact F_e hat, N


class Command(NamedTuple):
    """What ``control`` decides at one sample."""

    reference: Reference  # theta_r and its rates (Block III)
    terms: SurfaceTerms  # sigma, P, Q
    control: Control  # u and its parts (31)-(40)
    voltage: jnp.ndarray  # V = clip(u), held over the next step
    integral: jnp.ndarray  # T sum e including this sample
    history_error: object  # operator states after this sample
    history_rate: object


def estimate(*, run: Run, plant: PlantState, voltage, modes: PlantModes | None = None) -> Sensing:
    """Gamma_l and F_e at the state (once), then Block II and the contact mode (with the
    hybrid plant's ``modes``, the accelerations and F_e are those of its modes)."""
    cfg, p = run.config, run.params
    torque = coupling_torque(p.plant, plant.theta_l - plant.theta_t)
    if modes is None or cfg.contact_width > 0.0:
        force = contact_force(
            p.plant, p.environment, plant.theta_t, plant.theta_t_rate, cfg.contact_width
        )
    else:
        force = modes.wall.astype(plant.theta_t.dtype) * wall_force(
            p.plant, p.environment, plant.theta_t, plant.theta_t_rate
        )
    accel = plant_rhs(
        p.plant,
        p.environment,
        plant,
        voltage,
        cfg.stick_threshold,
        cfg.friction_width,
        cfg.contact_width,
        torque=torque,
        force=force,
        zeros=run.zeros,
        constants=run.constants,
        modes=modes,
    )
    est = block_ii(p.plant, p.nominal, plant, accel, torque, zeros=run.zeros)
    contact = contact_gate(est.force, p.impedance.threshold, cfg.detection_width)
    return Sensing(
        torque=torque, force=force, estimate=est, contact=contact, force_m=contact * est.force
    )


def _fractional(op: FractionalOperator | None, names, history, signal, sample: Sample, weights):
    """One step of an operator: its new state and its values by order name (with scheduled
    gains: the operator holds every order at every knot, blended by the knot ``weights``)."""
    if op is None:
        return history, {}
    history, values = op.step(history, signal, sample.k, sample.offset)
    if weights is not None:
        values = values.reshape(len(names), weights.shape[-1]) @ weights
    return history, {name: values[i] for i, name in enumerate(names)}


def gains_at(gains, sample: Sample, contact):
    """The gains of this sample and the knot weights (None for constant ``Gains``)."""
    if not isinstance(gains, Schedule):
        return gains, None
    if gains.by == "time":
        weights = sample.knot_weights
    else:
        weights = jnp.stack([1.0 - contact, contact])
    return gains.at(weights), weights


def control(
    *, run: Run, sample: Sample, state: LoopState, motion: Motion, sensing: Sensing
) -> Command:
    """Block III reference, errors, operators, surface and control law at one sample
    (``motion``: the states it starts from, ``state``: the carry's memories)."""
    cfg, p, model, surface = run.config, run.params, run.model, run.surface
    x, est = motion.plant, sensing.estimate
    gains, weights = gains_at(p.gains, sample, sensing.contact)
    if cfg.impedance_angle == "load":
        imp_angle, imp_rate = x.theta_l, x.theta_l_rate
    else:
        imp_angle, imp_rate = est.tip_angle, est.tip_rate
    inv_kp = inverse_stiffness(
        p.impedance, p.nominal, sample.angle_d, imp_angle, imp_rate, sensing.force_m
    )
    desired = (sample.angle_d, sample.rate_d, sample.accel_d)
    ref = reference(motion.impedance, desired, inv_kp, sensing.force_m)
    if cfg.surface_angle == "load":
        error, error_rate = x.theta_l - ref.angle, x.theta_l_rate - ref.rate
    else:
        error, error_rate = est.tip_angle - ref.angle, est.tip_rate - ref.rate
    integral = state.integral + cfg.dt * error
    hist_e, frac_error = _fractional(
        run.op_error, surface.error_orders, state.history_error, error, sample, weights
    )
    hist_r, frac_rate = _fractional(
        run.op_rate, surface.rate_orders, state.history_rate, error_rate, sample, weights
    )
    terms = surface.terms(
        gains=gains,
        error=error,
        error_rate=error_rate,
        integral=integral,
        frac_error=frac_error,
        frac_rate=frac_rate,
    )
    contact = sensing.contact
    ctl = control_law(
        gains=gains,
        model=model,
        terms=terms,
        angle=x.theta_l,
        rate=x.theta_l_rate,
        ref_accel=ref.accel,
        z=-sensing.force_m * p.nominal.l / model.inertia,
        observer_state=motion.observer,
        observer_gain=gains.L_free + contact * (gains.L_contact - gains.L_free),
        observer=cfg.observer,
        smooth_sat=cfg.smooth_sat,
        gravity="g" not in run.zeros,
    )
    return Command(
        reference=ref,
        terms=terms,
        control=ctl,
        voltage=amplifier(p.plant, ctl.u),
        integral=integral,
        history_error=hist_e,
        history_rate=hist_r,
    )


def advance(*, run: Run, motion: Motion, command: Command) -> Motion:
    """RK4 of the plant with V held; Euler steps of the observer and the impedance filter.

    (RK4 evaluates Gamma_l and F_e at its own stages: reusing ``Sensing`` for the first would
    change the order in which reverse mode sums their cotangents, hence the gradients' last bits.)
    """
    cfg, p, dt = run.config, run.params, run.config.dt
    modes = motion.modes
    if cfg.integration == "hybrid":
        plant, modes = hybrid_step(
            p.plant,
            p.environment,
            motion.plant,
            motion.modes,
            command.voltage,
            dt,
            substeps=cfg.substeps,
            friction_width=cfg.friction_width,
            contact_width=cfg.contact_width,
            zeros=run.zeros,
            constants=run.constants,
            batch_axis=run.batch_axis,
        )
    else:

        def paper_step(x, h):
            return rk4_step(
                p.plant,
                p.environment,
                x,
                command.voltage,
                h,
                cfg.stick_threshold,
                cfg.friction_width,
                cfg.contact_width,
                zeros=run.zeros,
                constants=run.constants,
            )

        if cfg.substeps == 1:
            plant = paper_step(motion.plant, dt)
        else:
            h = dt / cfg.substeps
            plant = jax.lax.fori_loop(0, cfg.substeps, lambda _, x: paper_step(x, h), motion.plant)
    return Motion(
        plant=plant,
        observer=motion.observer + dt * command.control.d_hat_rate,
        impedance=impedance_step(motion.impedance, command.reference.offset_accel, dt),
        modes=modes,
    )


def guard(*, run: Run, proposed: Motion, diverged) -> jnp.ndarray:
    """Whether the proposed motion is accepted: finite, within ``divergence_angle``, and
    the scenario has not diverged before."""
    limit = run.config.divergence_angle
    finite = jnp.all(jnp.array([jnp.all(jnp.isfinite(v)) for v in jax.tree.leaves(proposed)]))
    bounded = (jnp.abs(proposed.plant.theta_l) < limit) & (jnp.abs(proposed.plant.theta_t) < limit)
    return finite & bounded & ~diverged


def current_motion(state: LoopState) -> Motion:
    """The motion this sample starts from: the proposed one if accepted, else the kept one."""
    return jax.tree.map(
        lambda new, old: jnp.where(state.accepted, new, old), state.proposed, state.kept
    )


def record(
    *, run: Run, sums: MetricSums, sample: Sample, active, plant: PlantState, sensing: Sensing,
    command: Command,
) -> MetricSums:  # fmt: skip
    """Add this sample to the section-5 sums (if ``active``: not a padding sample)."""
    p = run.params
    return accumulate(
        sums,
        active=active,
        k=sample.k,
        windows=run.windows,
        position_error_deg=(sample.angle_d - plant.theta_t) * RAD2DEG,
        force_error=p.impedance.F_d - sensing.force,
        u=command.control.u,
        force=sensing.force,
        contact=sensing.contact,
        v_sat=p.plant.v_sat,
    )
