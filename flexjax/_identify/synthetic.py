"""Synthetic traces of a known arm, for tests, notebooks and benchmarks.

Two kinds, as an owner of the arm would log them:

* ``"closed"``: the paper's task under flexjax's own controller (``flexjax.simulate``);
* ``"open"``: the free arm excited by a seeded multisine reference ``r`` (``multisine``)
  under a small stabilising law u = k_p (r - theta_l) - k_d theta_l' on the load angle
  (k_p = 5 V/rad, k_d = 0.1 V s/rad: the motor sticks at most reversals, 5-17 % of the
  time, and Gamma_l moves > 40x the gauge's noise, so a held-out fit can reach > 97 %);
  the logged u is what a fit replays open loop.

The controllers act on the true state; the sensors' model (``measurement.measure``) is
applied to what is logged.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from .._base.pytree import is_integer, is_real
from .._io.traces import Trace
from .._loop.config import Config
from .._loop.open_loop import PlantSeries, at_rest
from .._loop.simulate import check_config, simulate
from .._plant.hybrid import hybrid_step, initial_modes
from .._plant.params import Params
from .._plant.plant import amplifier, coupling_torque, plant_constants
from .._plant.zeros import known_zeros
from .measurement import ENCODER_QUANTUM, TORQUE_NOISE, measure

KINDS = ("closed", "open")
EXCITATION_GAINS = (5.0, 0.1)  # k_p V/rad, k_d V s/rad


def multisine(
    n: int,
    dt: float,
    *,
    rng: np.random.Generator,
    amplitude: float = 0.3,
    band: tuple[float, float] = (0.2, 8.0),
    components: int = 12,
) -> np.ndarray:
    """A reference angle of ``n`` samples (rad): ``components`` sines at log-uniform
    frequencies in ``band`` (Hz) with amplitudes ~ 1 / sqrt(f) and random phases, shifted
    to start at 0, scaled to a peak of ``amplitude`` rad and ramped in over 0.5 s."""
    f = np.exp(rng.uniform(math.log(band[0]), math.log(band[1]), components))
    phase = rng.uniform(0.0, 2.0 * math.pi, components)
    t = np.arange(n) * dt
    r = (np.sin(2.0 * math.pi * f[None, :] * t[:, None] + phase[None, :]) / np.sqrt(f)).sum(1)
    r -= r[0]
    r *= amplitude / max(float(np.max(np.abs(r))), 1e-300)
    return r * np.clip(t / 0.5, 0.0, 1.0)


def _excite(params: Params, reference, config: Config, zeros, gains):
    """The free arm under the stabilising law: (u, PlantSeries) per sample."""
    dtype = jnp.dtype(config.dtype)
    params = jax.tree.map(lambda x: jnp.asarray(x, dtype), params)
    plant, env = params.plant, params.environment
    constants = plant_constants(plant)
    k_p, k_d = gains
    start = at_rest(jnp.zeros((), dtype))

    def step(carry, r):
        x, m = carry
        u = k_p * (r - x.theta_l) - k_d * x.theta_l_rate
        v = amplifier(plant, u)
        torque = coupling_torque(plant, x.theta_l - x.theta_t)
        out = (u, x, v, torque, m)
        x, m = hybrid_step(
            plant, env, x, m, v, config.dt, substeps=config.substeps, zeros=zeros,
            constants=constants,
        )  # fmt: skip
        return (x, m), out

    carry = (start, initial_modes(env, start))
    _, (u, x, v, torque, m) = jax.lax.scan(step, carry, jnp.asarray(reference, dtype))
    t = jnp.arange(u.shape[0], dtype=dtype) * config.dt
    series = PlantSeries(
        t=t, V=v, theta_l=x.theta_l, theta_l_rate=x.theta_l_rate, theta_t=x.theta_t,
        theta_t_rate=x.theta_t_rate, Gamma_l=torque, F_e=jnp.zeros_like(torque),
        friction=m.slip, wall=m.wall,
    )  # fmt: skip
    return u, series


_excite_jit = jax.jit(_excite, static_argnames=("config", "zeros", "gains"))


def excite(params: Params, reference, config: Config | None = None, *,
           gains: tuple[float, float] = EXCITATION_GAINS):  # fmt: skip
    """The free arm driven to follow ``reference`` (rad, one per sample) by the small law
    u = k_p (r - theta_l) - k_d theta_l'; returns (u, PlantSeries) as NumPy arrays."""
    config = Config() if config is None else config
    check_config(config)
    if config.integration != "hybrid":
        raise ValueError(
            f"Config.integration = {config.integration!r}; allowed: 'hybrid' (the excitation "
            "runs the converged plant)"
        )
    u, series = _excite_jit(params, np.asarray(reference, float), config, known_zeros(params),
                            tuple(map(float, gains)))  # fmt: skip
    return np.asarray(u), jax.tree.map(np.asarray, series)


def synthetic_trace(
    params: Params,
    config: Config | None = None,
    *,
    kind: str = "closed",
    seed: int = 0,
    horizon: float = 10.0,
    quantum: float = ENCODER_QUANTUM,
    torque_noise: float = TORQUE_NOISE,
) -> Trace:
    """A trace of the arm ``params`` as its sensors would log it (module doc).

    Args:
        params: the true arm (and, for ``"closed"``, the controller: gains, nominal model).
        config: the loop's static choices (surface, dt, substeps, ...); its horizon is
            replaced by ``horizon`` (the metric windows clipped to it).
        kind: ``"closed"`` (the paper's task under flexjax's controller) or ``"open"`` (the
            free arm excited through a small stabilising law; the command is what is
            replayed).
        seed: the multisine's and the noise's seed.
        quantum: the encoder's step at the load (rad); 0 for an exact reading.
        torque_noise: the gauge's noise, one standard deviation (N m); 0 for none.
    """
    config = Config() if config is None else config
    if kind not in KINDS:
        raise ValueError(f"kind = {kind!r}; allowed: one of {list(KINDS)}")
    if not is_integer(seed) or seed < 0:
        raise ValueError(f"seed = {seed!r}; allowed: an integer >= 0")
    for name, value in (("quantum", quantum), ("torque_noise", torque_noise)):
        if not is_real(value) or not (math.isfinite(value) and value >= 0):
            raise ValueError(f"{name} = {value!r}; allowed: a finite number >= 0")
    if not is_real(horizon) or not (math.isfinite(horizon) and horizon > 0):
        raise ValueError(f"horizon = {horizon!r}; allowed: a positive number of seconds")
    config = with_horizon(config, float(horizon))
    rng = np.random.default_rng(int(seed))
    if kind == "closed":
        series = simulate(params, config).series
        u, theta_l, gamma_l = series.u, series.theta_l, series.Gamma_l
    else:
        reference = multisine(config.n_samples, config.dt, rng=rng)
        u, plant = excite(params, reference, config)
        theta_l, gamma_l = plant.theta_l, plant.Gamma_l
    angle, torque = measure(theta_l, gamma_l, rng=rng, quantum=quantum, torque_noise=torque_noise)
    t = np.arange(config.n_samples) * config.dt
    name = f"synthetic {kind}-loop trace (seed {seed})"
    return Trace(t=t, u=np.asarray(u, float), theta_l=angle, gamma_l=torque, name=name)


def with_horizon(config: Config, horizon: float) -> Config:
    """``config`` over ``horizon`` seconds, its metric windows clipped to it."""
    windows = {name: min(getattr(config, name), horizon) for name in ("t_c", "t_p", "t_steady")}
    return config.replace(horizon=horizon, **windows)
