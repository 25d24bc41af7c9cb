"""Inner loop: sliding surfaces, control law and disturbance observer, eqs. (27)-(40).

Everything is written on the load angle (26)-(28). One general control law
u = u_eq + u_n + u_s (31)-(35) serves the four surfaces; it reduces to (A.3), (A.6) and
(A.10) (with the corrected theta_r terms of (A.3)).
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from ._params import Gains, Plant
from ._plant import link_damping

# Which GL orders each surface needs, per signal: (orders of e, orders of e').
# Names index the values returned by the fractional operators.
FRACTIONAL_ORDERS = {
    "pd": ((), ()),
    "pid": ((), ()),
    "pd_mu": (("mu",), ("one_minus_mu",)),
    "pi_lambda_d_mu": (("mu", "minus_lam", "two_minus_lam_mu"), ("one_minus_mu",)),
}


def order_value(name: str, gains: Gains):
    """The fractional order named in FRACTIONAL_ORDERS."""
    return {
        "mu": gains.mu,
        "one_minus_mu": 1.0 - gains.mu,
        "minus_lam": -gains.lam,
        "two_minus_lam_mu": 2.0 - gains.lam - gains.mu,
    }[name]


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


class SurfaceTerms(NamedTuple):
    """The operator values a surface and its equivalent control need at one sample."""

    sigma: jnp.ndarray  # sliding variable (27), (A.1), (A.4), (A.7)
    rate_term: jnp.ndarray  # P: (S_p/S_d) D^(1-mu) e' (or (S_p/S_d) e')
    integral_term: jnp.ndarray  # Q: (S_i/S_d) D^(2-lam-mu) e (or (S_i/S_d) e, or 0)


def surface_terms(surface: str, gains: Gains, error, error_rate, integral, frac_e, frac_rate):
    """sigma, P and Q for ``surface``.

    ``integral`` is T sum e (PID); ``frac_e`` / ``frac_rate`` are the GL values in the order
    of FRACTIONAL_ORDERS[surface].
    """
    g = gains
    if surface == "pd":
        return SurfaceTerms(g.S_p * error + g.S_d * error_rate, g.S_p / g.S_d * error_rate, 0.0)
    if surface == "pid":
        sigma = g.S_p * error + g.S_i * integral + g.S_d * error_rate
        return SurfaceTerms(sigma, g.S_p / g.S_d * error_rate, g.S_i / g.S_d * error)
    if surface == "pd_mu":
        sigma = g.S_p * error + g.S_d * frac_e[0]
        return SurfaceTerms(sigma, g.S_p / g.S_d * frac_rate[0], 0.0)
    if surface == "pi_lambda_d_mu":
        sigma = g.S_p * error + g.S_i * frac_e[1] + g.S_d * frac_e[0]
        return SurfaceTerms(sigma, g.S_p / g.S_d * frac_rate[0], g.S_i / g.S_d * frac_e[2])
    raise ValueError(f"unknown surface {surface!r}")


def saturation(sigma, phi, smooth: bool = False):
    """sat(sigma) of (35): sigma/phi inside the boundary layer, sign(sigma) outside.

    ``smooth`` gives tanh(sigma/phi) for gradient studies.
    """
    if smooth:
        return jnp.tanh(sigma / phi)
    return jnp.clip(sigma / phi, -1.0, 1.0)


class Control(NamedTuple):
    u: jnp.ndarray  # total control (31), V
    u_eq: jnp.ndarray  # equivalent control (32)
    u_n: jnp.ndarray  # disturbance rejection (33)
    u_s: jnp.ndarray  # switching (34)
    delta_hat: jnp.ndarray  # disturbance estimate (38)
    d_hat_rate: jnp.ndarray  # observer state derivative (40)


def control_law(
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
) -> Control:
    """u = u_eq + u_n + u_s, (31)-(35), and the observer (38)-(40) with p = L sigma.

    u_eq = -(1/b)[P + Q + a cos theta_l + c theta_l' + z - theta_r'' + (k_s/S_d) sigma].
    """
    g, sigma = gains, terms.sigma
    b_sd = model.b * g.S_d
    u_eq = (
        -(
            terms.rate_term
            + terms.integral_term
            + model.a * jnp.cos(angle)
            + model.c * rate
            + z
            - ref_accel
            + g.k_s / g.S_d * sigma
        )
        / model.b
    )
    u_s = -g.k_st * saturation(sigma, g.phi, smooth_sat) / b_sd
    if observer:
        delta_hat = observer_state + observer_gain * sigma
        u_n = -delta_hat / b_sd
        d_hat_rate = -observer_gain * (-g.k_s * sigma + delta_hat + b_sd * u_n + b_sd * u_s)
    else:
        delta_hat = jnp.zeros_like(sigma)
        u_n = jnp.zeros_like(sigma)
        d_hat_rate = jnp.zeros_like(sigma)
    return Control(u_eq + u_n + u_s, u_eq, u_n, u_s, delta_hat, d_hat_rate)
