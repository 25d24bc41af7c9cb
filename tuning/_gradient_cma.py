"""CMA-ES with a line search along the exact gradient injected into every population
(:class:`GradientCMAES`, a method of :func:`tuning.search`).

Each population of ``popsize`` holds ``n_line`` points ``z_b - eta c_j d`` on the descent
direction of :mod:`tuning._guided` at the best point z_b so far (``cma``'s ``inject``), and
``popsize - n_line`` CMA-ES samples; CMA-ES ranks them all, so an injected point that is good
pulls the mean and the covariance towards it, and the samples keep exploring (what finds the
pockets of the exact cost). With ``use_gradient=False`` nothing is injected: plain CMA-ES of
the same seed (:class:`tuning.CMAES`), the ablation.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np

from ._baselines import CMAES, _check_method
from ._cost import gradient_sims
from ._guided import descent_direction


class _State(NamedTuple):
    es: object  # the cma strategy
    eta: float
    direction: np.ndarray | None
    grad_z: np.ndarray | None
    sq_mean: np.ndarray | None
    n_grads: int


@dataclasses.dataclass(frozen=True)
class GradientCMAES:
    """CMA-ES + an injected line search along the exact gradient."""

    popsize: int = 16
    n_line: int = 4
    sigma0: float = 0.5
    eta: float = 0.2
    decay: float = 0.9
    use_gradient: bool = True
    seed: int = 0
    label = "gradient cma-es"

    @property
    def name(self) -> str:
        return "gradient-cma-es" if self.use_gradient else "cma-es"

    def __post_init__(self):
        _check_method(self, popsize=2, positive=("sigma0", "eta", "decay"))
        if not isinstance(self.n_line, int) or not 0 <= self.n_line < self.popsize:
            raise ValueError(
                f"GradientCMAES.n_line = {self.n_line!r}; allowed: an integer in [0, popsize)"
            )

    @property
    def lines(self) -> int:
        return self.n_line if self.use_gradient else 0

    def _cma(self) -> CMAES:
        return CMAES(popsize=self.popsize, sigma0=self.sigma0, seed=self.seed)

    def init(self, z0):
        return _State(self._cma().init(z0), self.eta, None, None, None, 0)

    def gradient_sims(self, state, objective, best_z) -> int:
        if not self.lines or (state.grad_z is not None and np.array_equal(state.grad_z, best_z)):
            return 0
        return gradient_sims(objective.mode, objective.n_scenarios, dim=best_z.size)

    def prepare(self, state, objective, best_z):
        value, grad, _ = objective.jitted.value_and_grad(np.asarray(best_z, np.float64))
        direction, sq = descent_direction(np.asarray(grad, np.float64), state.sq_mean, self.decay)
        state = state._replace(direction=direction, grad_z=best_z.copy(), sq_mean=sq)
        return state._replace(n_grads=state.n_grads + 1), float(value)

    def _scales(self):
        return 2.0 ** (np.arange(self.lines) - self.lines // 2)

    def ask(self, state, best_z, *, first: bool):
        if self.lines and state.direction is not None:
            steps = state.eta * self._scales()
            line = best_z - steps[:, None] * state.direction[None, :]
            state.es.inject(list(line), force=True)
        return np.asarray(state.es.ask(), dtype=np.float64)

    def tell(self, state, Z, values, *, improved: bool):
        state.es.tell(list(Z), values.tolist())
        injected = self.lines if state.direction is not None else 0  # the first rows of Z
        winner = int(np.argmin(values))
        if injected and improved and winner < injected:
            state = state._replace(eta=state.eta * float(self._scales()[winner]))
        elif injected and not improved:
            state = state._replace(eta=state.eta * 0.5)
        return state

    def save(self, state) -> dict:
        arrays = self._cma().save(state.es)
        arrays["scalars"] = np.array([state.eta, state.n_grads], float)
        for name in ("direction", "grad_z", "sq_mean"):
            value = getattr(state, name)
            arrays[name] = np.zeros(0) if value is None else value
        return arrays

    def load(self, arrays: dict):
        es = self._cma().load(arrays)
        eta, n_grads = arrays["scalars"]
        kept = {
            n: (arrays[n] if arrays[n].size else None) for n in ("direction", "grad_z", "sq_mean")
        }
        return _State(es, float(eta), n_grads=int(n_grads), **kept)
