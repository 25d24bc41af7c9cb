"""Block I alone from a voltage sequence, one scenario or a batch (``simulate_plant``)."""

from __future__ import annotations

import functools
import math

import jax

from .._base.pytree import is_real
from .._loop.config import Config
from .._loop.open_loop import _scan_from_rest, check_voltage
from .._loop.simulate import check_config
from .._plant.params import Params
from .._plant.zeros import known_zeros
from .batch import BATCH_AXIS, batch_axes, batch_size

_scan_jit = jax.jit(_scan_from_rest, static_argnames=("config", "zeros"))


def simulate_plant(params: Params, voltage, config: Config | None = None, *, theta_l0=0.0):
    """Block I driven open loop by the commands ``voltage`` (one per sample, V).

    Args:
        params: the plant and the environment (other groups are not used); one scenario,
            or a batch (1-D leaves, as from :func:`flexjax.grid`): then every series has a
            leading batch axis.
        voltage: u_k, k = 0 ... N-1: clipped at +-v_sat and held over [t_k, t_k+1).
        config: ``dt``, ``integration``, ``substeps``, the smoothing widths, ``dtype`` and
            ``divergence_angle`` are used (the horizon is the voltage's: (N - 1) dt).
        theta_l0: the load angle at t_0; the arm starts at rest there (no deflection).

    Returns:
        ``PlantResult(series, status)``; ``series.theta_l[k]`` is the state at t_k (N samples).
        Differentiable with respect to every leaf of ``params``.
    """
    config = Config() if config is None else config
    if not isinstance(params, Params):
        raise ValueError(f"params = {params!r} must be a flexjax.Params (see flexjax.preset)")
    check_config(config)
    volts = check_voltage(voltage)
    if not is_real(theta_l0) or not (
        math.isfinite(theta_l0) and abs(float(theta_l0)) < config.divergence_angle
    ):
        raise ValueError(
            f"theta_l0 = {theta_l0!r} rad; allowed: a finite angle below "
            f"Config.divergence_angle = {config.divergence_angle!r}"
        )
    zeros = known_zeros(params)
    size = batch_size(params)
    if size is None:
        return _scan_jit(params, volts, config, float(theta_l0), zeros)
    return batched_plant(params, config, zeros)(params, volts, float(theta_l0))


def batched_plant(params: Params, config: Config, zeros):
    """The jitted ``vmap`` of the open-loop scan over the batched leaves of ``params``."""
    axes_key, treedef = batch_axes(params)[1], jax.tree.structure(params)
    return _batched(axes_key, treedef, config, zeros)


@functools.lru_cache(maxsize=32)
def _batched(axes_key, treedef, config, zeros):
    axes = jax.tree_util.tree_unflatten(treedef, list(axes_key))
    return jax.jit(
        jax.vmap(
            lambda p, v, a: _scan_from_rest(p, v, config, a, zeros, BATCH_AXIS),
            in_axes=(axes, None, None),
            axis_name=BATCH_AXIS,
        )
    )
