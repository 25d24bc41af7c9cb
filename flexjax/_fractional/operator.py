"""The interface of a fractional operator D^alpha inside the scan of ``simulate``.

An operator holds several orders alpha_i applied to one sampled signal f (the error e,
or its rate e'), and is advanced sample by sample in blocks, as an optax
``(init, update)`` pair or a diffrax ``AbstractSolver`` is: pure functions of an explicit
state, traced under ``jit``, ``vmap`` and ``grad`` (the orders may be traced).
"""

from __future__ import annotations

import abc
from collections.abc import Sequence

import jax.numpy as jnp

BLOCK_SUMS = "flexjax_block_sums"
"""The name (``jax.ad_checkpoint.checkpoint_name``) an operator gives to what its
``begin_block`` computes for the whole block: reverse mode keeps these values instead of
recomputing them when it replays a checkpointed block (the GL slab products are the bulk of
a full-memory run's work, and their results are small)."""


class FractionalOperator(abc.ABC):
    """Several fractional orders D^alpha_i of one signal, advanced inside the scan.

    Construction: ``Operator(orders, n_history, n_total, block, dt, dtype, **options)``:
    ``orders`` the alpha_i (scalars, possibly traced), ``n_history`` the history length
    N_h in samples, ``n_total`` the number of samples of the run padded to whole blocks,
    ``block`` the samples per block, ``dt`` the step T, ``dtype`` the float dtype.
    ``simulate`` builds it through :meth:`from_config`.

    Use, as the scan of ``simulate`` does::

        state = op.init()
        for start in range(0, n_total, block):          # one block
            state = op.begin_block(state, start)
            kept, state = op.split_state(state)
            for offset in range(block):                 # one sample t_k, k = start + offset
                state, values = op.step(state, f_k, k, offset)
            state = op.join_state(kept, state)

    ``values[i]`` approximates D^alpha_i f(t_k) with f = 0 before t = 0. The state is any
    pytree of arrays whose shapes and dtypes never change.

    Attributes:
        full_memory_only: True when the operator cannot honour a history shorter than the
            run; ``Config`` then refuses ``history_length`` < ``n_samples`` for it.
    """

    full_memory_only: bool = False

    @classmethod
    def from_config(
        cls,
        orders: Sequence,
        *,
        config,
        params,
        n_total: int,
        dtype,
        **options,
    ) -> FractionalOperator:
        """The operator for a run: N_h, block and T from ``config`` (a ``flexjax.Config``);
        ``params`` (the run's ``flexjax.Params``) is there for operators with parameters of
        their own (e.g. the Oustaloup band)."""
        del params
        return cls(
            orders, config.n_history, n_total, config.block_size, config.dt, dtype, **options
        )

    @classmethod
    def memory_bytes(cls, n_orders: int, *, config, n_total: int, itemsize: int):
        """Estimated bytes of one operator of a run, from shapes only (nothing is traced).

        Returns ``(state, constants)``: the state one scenario carries through the scan, and
        the constants made from the orders (one copy per scenario when the orders are
        batched). ``simulate`` compares the sum over a run with the free memory before it
        starts. The default, ``(0, 0)``, suits operators of O(1) memory per signal.
        """
        del n_orders, config, n_total, itemsize
        return 0, 0

    @abc.abstractmethod
    def init(self):
        """The state before the first sample (an empty history)."""

    def begin_block(self, state, start):
        """The state at the start of the block whose first sample is ``start`` (traced).

        Work that serves every sample of the block goes here; the default does nothing.
        """
        del start
        return state

    def split_state(self, state) -> tuple[object, object]:
        """``(kept, stepped)``: the part of the state the steps of a block leave alone and
        the part they advance. ``kept`` stays out of the per-step carry of the scan (so a
        long history is not carried, nor its cotangent in reverse mode, sample by sample);
        the default keeps nothing out."""
        return None, state

    def join_state(self, kept, stepped):
        """The state of :meth:`split_state`'s two parts, after the block's steps."""
        del kept
        return stepped

    @abc.abstractmethod
    def step(self, state, sample, k, offset) -> tuple[object, jnp.ndarray]:
        """Take the sample f(t_k) of step ``k`` (``offset`` in its block, both traced).

        Returns:
            ``(state, values)``, ``values`` of shape ``(len(orders),)``: D^alpha_i f(t_k).
        """
