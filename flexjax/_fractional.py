"""Fractional operators D^alpha over a fixed-length history (Grunwald-Letnikov).

D^alpha f(t_k) ~ T^-alpha sum_{j=0}^{min(k, N_h-1)} w_j f(t_{k-j}),
w_0 = 1, w_j = w_{j-1} (1 - (alpha+1)/j); f = 0 before t = 0. alpha < 0 is an integral,
alpha = 0 the identity, alpha = 1 the backward difference. The weights are
differentiable in alpha.

One history (a ring buffer of N_h samples) serves every order applied to the same
signal: the sum is one product of the buffer with a slice of the doubled, reversed
weight matrix, so nothing of length N_h is copied per step.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def gl_weights(order, n: int, dtype=None):
    """The first ``n`` Grunwald-Letnikov weights w_j of order ``order`` (differentiable)."""
    order = jnp.asarray(order, dtype=dtype)
    j = jnp.arange(1, n, dtype=order.dtype)
    factors = 1.0 - (order + 1.0) / j
    # associative_scan (not cumprod's division rule) keeps the gradient exact at zero factors
    tail = jax.lax.associative_scan(jnp.multiply, factors) if n > 1 else factors
    return jnp.concatenate([jnp.ones((1,), order.dtype), tail])


def gl_derivative(samples, order, dt, n_history=None):
    """D^order of a whole sampled signal ``samples[k] = f(k dt)`` (reference form, O(N^2))."""
    samples = jnp.asarray(samples)
    n = samples.shape[0]
    n_history = n if n_history is None else n_history
    weights = gl_weights(order, n, samples.dtype) * (jnp.arange(n) < n_history)
    lags = jnp.arange(n)[:, None] - jnp.arange(n)[None, :]
    matrix = jnp.where(lags >= 0, weights[jnp.clip(lags, 0, n - 1)], 0.0)
    return dt ** (-jnp.asarray(order, samples.dtype)) * (matrix @ samples)


class GrunwaldLetnikov:
    """Several GL orders applied to one signal, through one ring-buffer history.

    ``init()`` gives the empty history; ``step(history, sample, k)`` stores the sample of
    step ``k`` and returns the new history and the values of all orders at t_k.
    """

    def __init__(self, orders, n_history: int, dt, dtype):
        self.n_history = n_history
        self.dtype = dtype
        cols = [gl_weights(a, n_history, dtype) * jnp.asarray(dt, dtype) ** (-a) for a in orders]
        reversed_weights = jnp.stack(cols, axis=-1)[::-1]
        self.doubled = jnp.concatenate([reversed_weights, reversed_weights], axis=0)

    def init(self):
        return jnp.zeros((self.n_history,), self.dtype)

    def step(self, history, sample, k):
        position = k % self.n_history
        history = jax.lax.dynamic_update_index_in_dim(history, sample, position, 0)
        start = self.n_history - 1 - position
        window = jax.lax.dynamic_slice_in_dim(self.doubled, start, self.n_history, 0)
        return history, history @ window
