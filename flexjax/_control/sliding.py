"""Inner loop: sliding surfaces, control law and disturbance observer, eqs. (27)-(40).

Everything is written on the load angle (26)-(28). One general control law
u = u_eq + u_n + u_s (31)-(35) serves every surface (``_control/surfaces.py``: each gives sigma and
the terms P, Q of (32)); it reduces to (A.3), (A.6) and (A.10) (with the corrected
theta_r terms of (A.3)).
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from .._plant.params import Gains, Plant
from .._plant.plant import link_damping
from .surfaces import SurfaceTerms


class NominalModel(NamedTuple):
    """Coefficients of the nominal second-order model (26)."""

    inertia: jnp.ndarray  # M = J n^2 + m l^2
    a: jnp.ndarray  # -m g l / M
    b: jnp.ndarray  # K n / M
    c: jnp.ndarray  # -(v n^2 + c_d) / M


def nominal_model(nominal: Plant) -> NominalModel:
    """M, a, b, c of (26) from the nominal plant."""
    inertia = nominal.J * nominal.n**2 + nominal.m * nominal.l**2
    return NominalModel(
        inertia,
        -nominal.m * nominal.g * nominal.l / inertia,
        nominal.K * nominal.n / inertia,
        -(nominal.v * nominal.n**2 + link_damping(nominal)) / inertia,
    )


def saturation(sigma, phi, smooth: bool = False):
    """sat(sigma) of (35): sigma/phi inside the boundary layer, sign(sigma) outside.

    ``smooth`` gives tanh(sigma/phi) for gradient studies.
    """
    if smooth:
        return jnp.tanh(sigma / phi)
    return jnp.clip(sigma / phi, -1.0, 1.0)


class Control(NamedTuple):
    """The control law's outputs at one sample."""

    u: jnp.ndarray  # total control (31), V
    u_eq: jnp.ndarray  # equivalent control (32)
    u_n: jnp.ndarray  # disturbance rejection (33)
    u_s: jnp.ndarray  # switching (34)
    delta_hat: jnp.ndarray  # disturbance estimate (38)
    d_hat_rate: jnp.ndarray  # observer state derivative (40)


def control_law(
    *,
    gains: Gains,
    model: NominalModel,
    terms: SurfaceTerms,
    angle,
    rate,
    ref_accel,
    z,
    observer_state,
    observer_gain,
    observer: bool,
    smooth_sat: bool = False,
    gravity: bool = True,
) -> Control:
    """u = u_eq + u_n + u_s, (31)-(35), and the observer (38)-(40) with p = L sigma.

    u_eq = -(1/b)[P + Q + a cos theta_l + c theta_l' + z - theta_r'' + (k_s/S_d) sigma];
    ``terms`` (sigma, P, Q) come from the surface, ``angle``/``rate`` are theta_l and its
    rate, ``z`` = -F_m l / M, ``observer_gain`` the L of this contact mode; ``gravity=False``
    leaves out a cos theta_l (the nominal g, hence a, is known to be zero).
    """
    g, sigma = gains, terms.sigma
    b_sd = model.b * g.S_d
    known = terms.rate_term + terms.integral_term
    if gravity:
        known = known + model.a * jnp.cos(angle)
    u_eq = -(known + model.c * rate + z - ref_accel + g.k_s / g.S_d * sigma) / model.b
    u_s = -g.k_st * saturation(sigma, g.phi, smooth_sat) / b_sd
    if observer:
        delta_hat = observer_state + observer_gain * sigma
        u_n = -delta_hat / b_sd
        d_hat_rate = -observer_gain * (-g.k_s * sigma + delta_hat + b_sd * u_n + b_sd * u_s)
    else:
        delta_hat = jnp.zeros_like(sigma)
        u_n = jnp.zeros_like(sigma)
        d_hat_rate = jnp.zeros_like(sigma)
    return Control(
        u=u_eq + u_n + u_s, u_eq=u_eq, u_n=u_n, u_s=u_s, delta_hat=delta_hat, d_hat_rate=d_hat_rate
    )
