"""Fractional operators D^alpha over a fixed-length history (Grunwald-Letnikov).

D^alpha f(t_k) ~ T^-alpha sum_{j=0}^{min(k, N_h-1)} w_j f(t_{k-j}),
w_0 = 1, w_j = w_{j-1} (1 - (alpha+1)/j); f = 0 before t = 0. alpha < 0 is an integral,
alpha = 0 the identity, alpha = 1 the backward difference. The weights are
differentiable in alpha.

One history serves every order applied to the same signal; ``GrunwaldLetnikov`` (the
``FractionalOperator`` of ``Config(fractional="gl")``) computes the sums a block of
samples at a time.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.ad_checkpoint import checkpoint_name

from .operator import BLOCK_SUMS, FractionalOperator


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


class GrunwaldLetnikov(FractionalOperator):
    """Several GL orders of one signal, a block of B samples at a time (exact, fast).

    For the samples of a block starting at s, the part of the sum over samples older than
    s is known when the block starts: it is one product of a constant (B x (N_h - 1))
    Toeplitz slab of weights with the reversed history, done once per block (a matrix
    product under ``vmap``). The part inside the block is a (B x B) triangular sum per
    step. Per step nothing of length N_h is read, written or carried: the steps of a
    block see only (old part, block samples); the block's samples enter the history when
    the next block begins.

    State: (reversed full history, values of the old part for this block, block samples).
    """

    def __init__(self, orders, n_history: int, n_total: int, block: int, dt, dtype):
        self.n_history, self.n_total, self.block, self.dtype = n_history, n_total, block, dtype
        self.n_ops = len(orders)
        n_w = max(n_history, block + 1)
        weights = jnp.stack(
            [gl_weights(a, n_w, dtype) * jnp.asarray(dt, dtype) ** (-a) for a in orders], axis=-1
        )
        weights = weights * (jnp.arange(n_w) < n_history)[:, None]  # short memory
        r = jnp.arange(block)
        # slab[r, m] = w_{r+1+m}: weight of the sample m+1 places before the block start
        self.n_old = max(n_history - 1, 1)
        lag = r[:, None] + 1 + jnp.arange(self.n_old)[None, :]
        slab = jnp.where((lag < n_history)[None], weights.T[:, jnp.clip(lag, 0, n_w - 1)], 0.0)
        self.slab = slab.reshape(self.n_ops * block, self.n_old)  # rows (order, r), contiguous
        # tri[r, q] = w_{r-q} for q <= r: weights of the samples inside the block
        lag_in = r[:, None] - r[None, :]
        self.tri = jnp.where(
            (lag_in >= 0)[..., None], weights[jnp.clip(lag_in, 0, n_w - 1)], 0.0
        )  # (B, B, n_ops)

    @classmethod
    def memory_bytes(cls, n_orders, *, config, n_total, itemsize):
        """Per scenario: the reversed history, the block's sums and samples (the state), and
        the zero-padded history that ``begin_block`` reads (a temporary as long as the
        history plus N_h - 1); shared: the weights, the slab n_orders x B x (N_h - 1)."""
        n_history, block = config.n_history, config.block_size
        n_old = max(n_history - 1, 1)
        padded = n_total + n_old
        state = (n_total + block + block * (n_orders + 1) + padded) * itemsize
        weights = block * n_old + block * block + max(n_history, block + 1)
        return state, n_orders * weights * itemsize

    def init(self):
        """Zero history, zero old part, empty block."""
        # reversed (sample k at n_total - 1 - k), one block of room past the first sample
        history = jnp.zeros((self.n_total + self.block,), self.dtype)
        return (
            history,
            jnp.zeros((self.block, self.n_ops), self.dtype),
            jnp.zeros((self.block,), self.dtype),
        )

    def begin_block(self, state, start):
        """The samples of the block before (start - B, ..., start - 1) into the history,
        then the part of every sum of this block over the samples before ``start``."""
        history, _, previous = state
        # at start = 0 the (zero) block lands in the room past the first sample
        history = jax.lax.dynamic_update_slice_in_dim(
            history, previous[::-1], self.n_total - start, 0
        )
        # zeros before t = 0, padded here only (the carried history stays n_total + B long)
        padded = jnp.concatenate([history[: self.n_total], jnp.zeros((self.n_old,), self.dtype)])
        recent_first = jax.lax.dynamic_slice_in_dim(padded, self.n_total - start, self.n_old)
        old = (self.slab @ recent_first).reshape(self.n_ops, self.block).T
        old = checkpoint_name(old, BLOCK_SUMS)  # kept by reverse mode, not recomputed
        return history, old, jnp.zeros((self.block,), self.dtype)

    def split_state(self, state):
        """The history stays out of the steps' carry."""
        history, old, in_block = state
        return history, (old, in_block)

    def join_state(self, kept, stepped):
        """The history and the steps' (old part, block samples)."""
        return (kept, *stepped)

    def step(self, state, sample, k, offset):
        """Store the sample of step ``k`` (offset ``offset`` in its block); values at t_k.
        ``state``: the (old part, block samples) of :meth:`split_state`."""
        old, in_block = state
        in_block = jax.lax.dynamic_update_index_in_dim(in_block, sample, offset, 0)
        row = jax.lax.dynamic_index_in_dim(self.tri, offset, 0, keepdims=False)  # (B, n_ops)
        values = jax.lax.dynamic_index_in_dim(old, offset, 0, keepdims=False) + in_block @ row
        return (old, in_block), values
