"""What the fit compares with each trace, and the compiled programs that compute it.

* a closed-loop trace: the whole loop of Fig. 3 (``flexjax.simulate``) over the trace's
  horizon, compared on theta_l, Gamma_l and u;
* an open-loop trace: its command replayed into Block I alone (``simulate_plant``) from
  rest at theta_l(0), compared on theta_l and Gamma_l;
* the same open-loop trace cut into segments of ``SEGMENT`` samples, each started from its
  own state (multiple shooting, the first stage of a fit; ``fit.py`` says why).

Each program returns the channels (C, N) and their exact forward-mode Jacobian with respect
to the fit coordinates z (events included), or, batched, the channels of many z at once.
The parameters not fitted enter as arguments, so one compile serves every start and seed;
the traced programs are kept on disk (``flexjax._base.programs``), so a warm run neither
traces nor compiles them.
"""

from __future__ import annotations

import functools
import threading
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._base.programs import StoredProgram
from .._batch.batch import BATCH_AXIS
from .._io.traces import Trace
from .._loop.config import Config
from .._loop.metrics import DIVERGED
from .._loop.open_loop import _scan_from_rest, plant_scan
from .._loop.simulate import _run
from .._plant.params import Params
from .._plant.plant import PlantModes, PlantState
from .free import FreeParameter, with_z

SEGMENT = 500  # samples a multiple-shooting segment (0.5 s at 1 ms)


class Experiment(NamedTuple):
    """A trace and how it was logged: ``kind`` "closed" (under flexjax's controller, the
    params' gains and nominal model) or "open" (its u replayed into the plant)."""

    kind: str
    trace: Trace


def _closed(z, base: Params, free, config: Config, zeros, batch_axis=None):
    result = _run(with_z(base, free, z), config, True, zeros, batch_axis)
    s = result.series
    return jnp.stack([s.theta_l, s.Gamma_l, s.u]), (s.friction, result.metrics.status)


def _open(z, base: Params, free, voltage, theta0, config: Config, zeros):
    run = _scan_from_rest(with_z(base, free, z), voltage, config, theta0, zeros)
    s = run.series
    return jnp.stack([s.theta_l, s.Gamma_l]), (s.friction, run.status)


def _segment(z, state, base: Params, free, voltage, theta0, stuck, config, zeros, axis):
    """One segment from its own start: theta_l(0) from the data, the load rate (0 where the
    data show the motor stuck there), the deflection and the tip rate from ``state``."""
    params = with_z(base, free, z)
    rate = jnp.where(stuck, 0.0, state[0])
    start = PlantState(theta0, rate, theta0 - state[1], state[2])
    slip = jnp.where(stuck, 0, jnp.where(rate >= 0, 1, -1)).astype(jnp.int32)
    wall = (start.theta_t >= params.environment.theta_c).astype(jnp.int32)
    run = plant_scan(params, voltage, config, start, PlantModes(slip, wall), zeros, axis)
    return jnp.stack([run.series.theta_l, run.series.Gamma_l]), run.status


def _with_jacobian(model):
    """``model(z, *rest) -> (channels, (friction, status))`` as ``program(z, *rest) ->
    (channels, d channels / dz, friction, status)``, the Jacobian by forward mode."""

    def program(z, *rest):
        def f(y):
            out, aux = model(y, *rest)
            return out, (out, aux)

        jac, (out, (friction, status)) = jax.jacfwd(f, has_aux=True)(z)
        return out, jac, friction, status

    return program


@functools.lru_cache(maxsize=32)
def closed_jacobian(free: tuple[FreeParameter, ...], config: Config, zeros):
    """z, base -> (channels (3, N), d channels / dz (3, N, n), friction mode, status)."""

    def model(z, base):
        return _closed(z, base, free, config, zeros)

    program = _with_jacobian(model)
    return StoredProgram("identify-closed-jacobian", program, (free, config, zeros))


@functools.lru_cache(maxsize=32)
def closed_batch(free: tuple[FreeParameter, ...], config: Config, zeros):
    """Z (W, n), base -> (channels (W, 3, N), status (W,)): many points in one call."""

    def one(z, base):
        out, (_, status) = _closed(z, base, free, config, zeros, BATCH_AXIS)
        return out, status

    batched = jax.vmap(one, in_axes=(0, None), axis_name=BATCH_AXIS)
    return StoredProgram("identify-closed-batch", batched, (free, config, zeros))


@functools.lru_cache(maxsize=32)
def open_jacobian(free: tuple[FreeParameter, ...], config: Config, zeros):
    """z, base, voltage, theta0 -> (channels (2, N), d channels / dz, friction, status)."""

    def model(z, base, voltage, theta0):
        return _open(z, base, free, voltage, theta0, config, zeros)

    program = _with_jacobian(model)
    return StoredProgram("identify-open-jacobian", program, (free, config, zeros))


@functools.lru_cache(maxsize=32)
def segments_jacobian(free: tuple[FreeParameter, ...], config: Config, zeros):
    """z, states (S, 3), base, voltages (S, L), theta0 (S,), stuck (S,) -> (channels
    (S, 2, L), d/dz (S, 2, L, n), d/d state (S, 2, L, 3), status (S,))."""

    def one(z, state, base, voltage, theta0, stuck):
        def f(y, s):
            out, status = _segment(y, s, base, free, voltage, theta0, stuck, config, zeros,
                                   BATCH_AXIS)  # fmt: skip
            return out, (out, status)

        (jz, js), (out, status) = jax.jacfwd(f, argnums=(0, 1), has_aux=True)(z, state)
        return out, jz, js, status

    batched = jax.vmap(one, in_axes=(None, 0, None, 0, 0, 0), axis_name=BATCH_AXIS)
    return StoredProgram("identify-segments-jacobian", batched, (free, config, zeros))


def fitting_config(config: Config) -> Config:
    """The Config the fit simulates: full-memory "gl" replaced by "soe", the same
    full-memory GL sums to ~1e-10 at O(1) a step (Config's doc) -- the fit runs thousands
    of simulations and Jacobians, ~10x cheaper so; the result reports with ``config``."""
    if config.fractional == "gl" and config.history_length is None:
        return config.replace(fractional="soe")
    return config


class Warm:
    """Programs compiled in threads while the fit goes on, by one call each with example
    arguments (the program keeps what it compiled): ``jobs`` maps a name to a list of
    (program, args), each job a thread. On 2 cores the fit's four programs compile two or
    three at a time. ``wait(name)`` before a job's programs are used. Not daemons: JAX still
    compiling in a daemon thread at shutdown can crash the process."""

    def __init__(self, jobs: dict):
        self._threads = {}
        for name, calls in jobs.items():
            thread = threading.Thread(target=self._run, args=(calls,), daemon=False)
            thread.start()
            self._threads[name] = thread

    @staticmethod
    def _run(calls) -> None:
        try:
            for program, args in calls:
                jax.block_until_ready(program(*args))
        except BaseException:  # noqa: BLE001 - the fit's own call raises it again
            pass

    def wait(self, name: str | None = None) -> None:
        """Wait for job ``name`` (None: every job)."""
        for key, thread in self._threads.items():
            if name is None or key == name:
                thread.join()


def diverged(status) -> np.ndarray:
    return np.asarray(status) == DIVERGED
