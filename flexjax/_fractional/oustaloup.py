"""Oustaloup's recursive approximation of s^alpha (CRONE), discretised for the loop.

(jw)^alpha is approximated over the band [w_b, w_h] by
G(s) = w_h^alpha prod_{k=-N}^{N} (s + w'_k)/(s + w_k), with zeros
w'_k = w_b (w_h/w_b)^((k + N + (1 - alpha)/2)/(2N + 1)) and poles
w_k = w_b (w_h/w_b)^((k + N + (1 + alpha)/2)/(2N + 1)) (2N + 1 of each), valid for
alpha in [-1, 1]. Orders in (1, 2) are a backward difference of the filter of order
alpha - 1. The filter is held in modal form, G = w_h^alpha (1 + sum_k c_k / (s + w_k)),
each mode discretised with Tustin's rule at the loop's step T; the state is 2N + 1 numbers
per order, and everything is differentiable in alpha and in the band.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .operator import FractionalOperator


def oustaloup_zpk(alpha, omega_b, omega_h, order: int):
    """Zeros w'_k, poles w_k (rad/s, as positive numbers: s = -w) and gain w_h^alpha."""
    k = jnp.arange(-order, order + 1)
    ratio = omega_h / omega_b
    span = 2 * order + 1
    zeros = omega_b * ratio ** ((k + order + 0.5 * (1.0 - alpha)) / span)
    poles = omega_b * ratio ** ((k + order + 0.5 * (1.0 + alpha)) / span)
    return zeros, poles, omega_h**alpha


def modal_form(alpha, omega_b, omega_h, order: int):
    """Poles w_k, residues c_k and gain of G(s) = gain (1 + sum_k c_k / (s + w_k))."""
    zeros, poles, gain = oustaloup_zpk(alpha, omega_b, omega_h, order)
    # c_k = prod_j (w'_j - w_k) / prod_{j != k} (w_j - w_k), evaluated in log-magnitude and
    # sign to stay finite over a band of many decades
    num = zeros[None, :] - poles[:, None]
    den = poles[None, :] - poles[:, None]
    den = jnp.where(jnp.eye(poles.size, dtype=bool), 1.0, den)
    residues = jnp.prod(num / den, axis=1)
    return poles, residues, gain


def oustaloup_response(alpha, omega_b, omega_h, order: int, omega, dt=None):
    """G(jw) of the continuous filter, or of its Tustin discretisation when ``dt`` is given."""
    poles, residues, gain = modal_form(alpha, omega_b, omega_h, order)
    if dt is None:
        s = 1j * omega
    else:
        z = jnp.exp(1j * omega * dt)
        s = 2.0 / dt * (z - 1.0) / (z + 1.0)
    return gain * (1.0 + jnp.sum(residues[None, :] / (s[:, None] + poles[None, :]), axis=1))


class Oustaloup(FractionalOperator):
    """Oustaloup filters for several orders of one signal (``Config(fractional="oustaloup")``).

    A ``FractionalOperator`` with the options ``omega_b``, ``omega_h`` (the band, rad/s)
    and ``order`` (N); in the loop they are ``Params.band`` and ``Config.oustaloup_order``.
    ``step(state, sample, k, offset)`` returns the approximations of D^alpha f(t_k).
    """

    def __init__(self, orders, n_history, n_total, block, dt, dtype, *, omega_b, omega_h, order):
        del n_history, n_total, block  # a filter has no history window
        self.dt, self.dtype = dt, dtype
        alphas = jnp.stack([jnp.asarray(a, dtype) for a in orders])
        self.shifted = alphas > 1.0  # orders in (1, 2): backward difference of alpha - 1
        base = jnp.where(self.shifted, alphas - 1.0, alphas)
        poles, residues, gain = jax.vmap(lambda a: modal_form(a, omega_b, omega_h, order))(base)
        # Tustin: x[n] = a x[n-1] + b (u[n] + u[n-1]) for each mode of 1/(s + w)
        denom = 2.0 + poles * dt
        self.decay = (2.0 - poles * dt) / denom
        self.input_gain = dt / denom
        self.residues, self.gain = residues, gain
        self.n_modes = 2 * order + 1

    @classmethod
    def from_config(cls, orders, *, config, params, n_total, dtype, **options):
        """The filters of band ``params.band`` and order ``config.oustaloup_order``."""
        return super().from_config(
            orders,
            config=config,
            params=params,
            n_total=n_total,
            dtype=dtype,
            omega_b=params.band.omega_b,
            omega_h=params.band.omega_h,
            order=config.oustaloup_order,
            **options,
        )

    def init(self):
        """Zero modes, zero previous sample and output."""
        n_ops = self.gain.shape[0]
        zeros = jnp.zeros((n_ops, self.n_modes), self.dtype)
        return zeros, jnp.zeros((), self.dtype), jnp.zeros((n_ops,), self.dtype)

    def step(self, state, sample, k, offset):
        """One Tustin step of every mode; D^alpha f(t_k) for every order."""
        modes, previous_sample, previous_output = state
        modes = self.decay * modes + self.input_gain * (sample + previous_sample)
        output = self.gain * (sample + jnp.sum(self.residues * modes, axis=1))
        values = jnp.where(self.shifted, (output - previous_output) / self.dt, output)
        return (modes, sample, output), values
