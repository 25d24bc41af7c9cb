"""CMA-ES with a line search along the exact gradient injected into every population
(:class:`GradientCMAES`, a method of :func:`tuning.search`).

Each population of ``popsize`` holds ``n_line`` points ``z_b - eta c_j d`` on the descent
direction of :mod:`tuning._line` at the best point z_b so far (``cma``'s ``inject``), and
``popsize - n_line`` CMA-ES samples; CMA-ES ranks them all, so an injected point that is good
pulls the mean and the covariance towards it, and the samples keep exploring (what finds the
pockets of the exact cost). With ``use_gradient=False`` nothing is injected: plain CMA-ES of
the same seed (:class:`tuning.CMAES`), the ablation.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np

from . import _line
from ._baselines import CMAES, _check_method


class _State(NamedTuple):
    es: object  # the cma strategy
    line: _line.Line  # the gradient line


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
        return _State(self._cma().init(z0), _line.Line(self.eta))

    def gradient_sims(self, state, objective, best_z) -> int:
        return _line.sims(state.line, self.lines, objective, best_z)

    def prepare(self, state, objective, best_z):
        line, value = _line.take_gradient(state.line, objective, best_z, self.decay)
        return state._replace(line=line), value

    def ask(self, state, best_z, *, first: bool):
        if self.lines and state.line.direction is not None:
            state.es.inject(list(_line.points(state.line, self.lines, best_z)), force=True)
        return np.asarray(state.es.ask(), dtype=np.float64)

    def tell(self, state, Z, values, *, improved: bool):
        state.es.tell(list(Z), values.tolist())
        winner = int(np.argmin(values))
        won = winner if winner < self.lines else None  # injected: the first rows of Z
        return state._replace(line=_line.adapt(state.line, self.lines, won, improved))

    def save(self, state) -> dict:
        return {**self._cma().save(state.es), **_line.save(state.line)}

    def load(self, arrays: dict):
        return _State(self._cma().load(arrays), _line.load(arrays))
