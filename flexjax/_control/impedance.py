"""Block III: target impedance outer loop, eqs. (19)-(23), with the inverted (23).

The filter state is E = theta_d - theta_r and its rate; (20) with k_m = k_p*/100 and
k_d = k_p*/5 reads E'' = 100 F_m / k_p* - 20 E' - 100 E.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from .._plant.params import Impedance, Plant


class ImpedanceState(NamedTuple):
    offset: jnp.ndarray  # E = theta_d - theta_r, rad
    offset_rate: jnp.ndarray  # E', rad/s


class Reference(NamedTuple):
    """Reference of the inner loop and the filter's acceleration at this sample."""

    angle: jnp.ndarray  # theta_r, rad
    rate: jnp.ndarray  # theta_r', rad/s
    accel: jnp.ndarray  # theta_r'', rad/s^2
    offset_accel: jnp.ndarray  # E'', rad/s^2


def inverse_stiffness(design: Impedance, nominal: Plant, desired_angle, angle, rate, force):
    """1/k_p* from (19) and (23): theta_c* = angle + (v_e*/k_e*) rate - F_m / kappa,
    1/k_p* = (kappa (theta_d - theta_c*) - F_d) / (F_d kappa), kappa = k_e* l.

    Inverted because k_p* itself passes through infinity.
    """
    kappa = design.k_e_star * nominal.l
    contact_angle = angle + design.v_e_star / design.k_e_star * rate - force / kappa
    return (kappa * (desired_angle - contact_angle) - design.F_d) / (design.F_d * kappa)


def reference(state: ImpedanceState, desired, inv_stiffness, force) -> Reference:
    """theta_r and its derivatives from theta_d and the filter state; F_m = 0 in free motion."""
    angle_d, rate_d, accel_d = desired
    offset_accel = 100.0 * force * inv_stiffness - 20.0 * state.offset_rate - 100.0 * state.offset
    return Reference(
        angle_d - state.offset, rate_d - state.offset_rate, accel_d - offset_accel, offset_accel
    )


def impedance_step(state: ImpedanceState, offset_accel, dt) -> ImpedanceState:
    """Semi-implicit Euler: E' += T E'', then E += T E'."""
    rate = state.offset_rate + dt * offset_accel
    return ImpedanceState(state.offset + dt * rate, rate)
