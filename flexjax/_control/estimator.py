"""Block II: tip angle, contact force and contact mode from the measurable Gamma_l, theta_l.

Eqs. (16), (17) (with m l^2; the printed m l is a typo) and the 0.1 N contact test of Fig. 6.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from .._plant.params import Plant
from .._plant.plant import PlantState, coupling_torque, link_damping


class Estimate(NamedTuple):
    """Block II outputs at one sample."""

    tip_angle: jnp.ndarray  # theta_t hat, rad (16)
    tip_rate: jnp.ndarray  # its rate, rad/s
    tip_accel: jnp.ndarray  # its acceleration, rad/s^2
    force: jnp.ndarray  # F_e hat, N (17)


def estimate(
    true_plant: Plant,
    nominal: Plant,
    state: PlantState,
    accel: PlantState,
    torque=None,
    zeros=(),
) -> Estimate:
    """theta_t hat = theta_l - Gamma_l / K1 (16) and F_e hat of (17).

    ``accel`` is the plant right-hand side at the current state and the previous held
    voltage, so the rates of the measured Gamma_l are exact (true K1, K3); everything the
    controller assumes (K1, m, l, c_d, alpha, g) is nominal. ``torque``: the measured
    Gamma_l (7) at ``state``, when already known; ``zeros``: parameters known to be zero
    ("g", "alpha"), whose terms are left out.
    """
    p = true_plant
    deflection = state.theta_l - state.theta_t
    deflection_rate = state.theta_l_rate - state.theta_t_rate
    deflection_accel = accel.theta_l_rate - accel.theta_t_rate
    if torque is None:
        torque = coupling_torque(p, deflection)
    stiffness = p.K1 + 3.0 * p.K3 * deflection**2
    torque_rate = stiffness * deflection_rate
    torque_accel = stiffness * deflection_accel + 6.0 * p.K3 * deflection * deflection_rate**2

    q = nominal
    tip_angle = state.theta_l - torque / q.K1
    tip_rate = state.theta_l_rate - torque_rate / q.K1
    tip_accel = accel.theta_l_rate - torque_accel / q.K1
    if "alpha" in zeros:
        damping = link_damping(q) * tip_rate
    else:
        damping = link_damping(q) * jnp.cos(q.alpha * (tip_angle - state.theta_l)) * tip_rate
    balance = torque - q.m * q.l**2 * tip_accel - damping
    if "g" not in zeros:
        balance = balance - q.m * q.g * q.l * jnp.cos(tip_angle)
    force = balance / q.l
    return Estimate(tip_angle, tip_rate, tip_accel, force)


def contact_gate(force_estimate, threshold, width=0.0):
    """Contact mode: 1 where F_e hat > threshold, else 0 (Fig. 6).

    ``width > 0`` (N) gives a smooth logistic gate for gradient studies.
    """
    if width > 0.0:
        return jax.nn.sigmoid((force_estimate - threshold) / width)
    return (force_estimate > threshold).astype(force_estimate.dtype)
