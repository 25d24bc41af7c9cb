"""Gradient-guided search: greedy random search whose populations also hold a line search
along the exact gradient (:class:`GuidedSearch`, a method of :func:`tuning.search`).

Why. On the exact model J is piecewise smooth: the gradient (of the local piece) is exact
and cheap per dimension, but it cannot see a better piece (the friction pockets of
docs/tuning.md); Gaussian perturbations can, but their success rate falls with the
dimension. Each population here holds both, judged together on the exact cost:

* ``popsize - n_line`` perturbations ``z_b + step * N(0, I)`` of the best point z_b (the
  derivative-free half: what finds pockets);
* ``n_line`` points ``z_b - eta * c_j * d`` on the descent direction d, at step lengths
  c_j = 2^(j - n_line/2) (1/16 ... 8 for n_line = 8) around the current eta: a line search
  in one batched call. d = g / sqrt(v) is the exact gradient g of J at z_b scaled per
  coordinate by a running mean v of g^2 (RMSprop; z is already scaled by the boxes).

The gradient is taken (and charged, ``tuning.gradient_sims``) only when z_b has moved. The
best member replaces z_b when better. Then eta moves to the winning step length (a line
point won) or is halved (nothing won), and the perturbations' step shrinks by ``shrink``
after a population without improvement, as in random search.

With ``use_gradient=False`` there are no line points and no gradients: the method is then
random search itself (bit for bit :class:`tuning.RandomSearch` of the same seed; tested), the
ablation that measures what the gradient adds.
"""

from __future__ import annotations

import dataclasses
import pickle
from typing import NamedTuple

import numpy as np

import flexjax as fj

from . import _line
from ._baselines import _check_method


class _Guided(NamedTuple):
    """State of :class:`GuidedSearch`."""

    rng: np.random.Generator  # draws the perturbations
    step: float  # their standard deviation, in z
    line: _line.Line  # the gradient line


@dataclasses.dataclass(frozen=True)
class GuidedSearch:
    """Random search + a line search along the exact gradient in every population."""

    popsize: int = 16  # points per population (perturbations + line points)
    n_line: int = 8  # line points per population (0 with use_gradient=False)
    step: float = 0.5  # initial std of the perturbations, in z
    shrink: float = 0.7  # step factor after a population without improvement
    eta: float = 0.2  # initial centre of the line's step lengths, in z
    decay: float = 0.9  # of the running mean of g^2
    use_gradient: bool = True  # False: the ablation (plain random search)
    seed: int = 0
    memory: int = 0  # > 0: the line along the L-BFGS direction of this many pairs (_line)

    @property
    def label(self) -> str:
        return "quasi-Newton search" if self.memory and self.use_gradient else "guided search"

    @property
    def name(self) -> str:
        if not self.use_gradient:
            return "guided-no-gradient"
        return "quasi-newton" if self.memory else "guided"

    def __post_init__(self):
        _check_method(self, popsize=1, positive=("step", "shrink", "eta", "decay"))
        if not fj.is_integer(self.memory) or self.memory < 0:
            raise ValueError(f"GuidedSearch.memory = {self.memory!r}; allowed: an integer >= 0")
        if not fj.is_integer(self.n_line) or not 0 <= self.n_line <= self.popsize:
            raise ValueError(
                f"GuidedSearch.n_line = {self.n_line!r}; allowed: an integer in [0, popsize]"
            )
        if self.memory and self.use_gradient and self.n_line == 0:
            raise ValueError(
                f"GuidedSearch.n_line = 0 with memory = {self.memory!r}: a quasi-Newton search "
                "without line points is random search; allowed: n_line >= 1, or memory = 0"
            )

    @property
    def lines(self) -> int:
        return self.n_line if self.use_gradient else 0

    def init(self, z0: np.ndarray) -> _Guided:
        return _Guided(np.random.default_rng(self.seed), self.step, _line.Line(self.eta))

    # -- the gradient (search calls these before ask) ------------------------------------------
    def gradient_sims(self, state: _Guided, objective, best_z: np.ndarray) -> int:
        """Simulations the next population's gradient costs (0: none needed)."""
        return _line.sims(state.line, self.lines, objective, best_z)

    def prepare(self, state: _Guided, objective, best_z: np.ndarray):
        """The exact J and gradient at ``best_z``: (state with the new direction, J)."""
        line, value = _line.take_gradient(state.line, objective, best_z, self.decay, self.memory)
        return state._replace(line=line), value

    # -- ask / tell ------------------------------------------------------------------------------
    def _lines_now(self, state: _Guided) -> int:
        return self.lines if state.line.direction is not None else 0

    def ask(self, state: _Guided, best_z: np.ndarray, *, first: bool) -> np.ndarray:
        lines = self._lines_now(state)
        Z = best_z + state.step * state.rng.standard_normal((self.popsize - lines, best_z.size))
        if first and not self.lines:
            Z[0] = best_z  # random search's first population holds z0
        if lines:
            Z = np.concatenate([Z, _line.points(state.line, lines, best_z)])
        return Z

    def tell(self, state: _Guided, Z: np.ndarray, values: np.ndarray, *, improved: bool):
        n_random = len(Z) - self._lines_now(state)  # the line points are the last rows
        winner = int(np.argmin(values))
        won = winner - n_random if winner >= n_random else None
        state = state._replace(line=_line.adapt(state.line, self.lines, won, improved))
        return state if improved else state._replace(step=state.step * self.shrink)

    # -- checkpoint --------------------------------------------------------------------------------
    def save(self, state: _Guided) -> dict:
        rng = np.frombuffer(pickle.dumps(state.rng.bit_generator.state), np.uint8)
        return {"rng": rng, "step": np.asarray(state.step, float), **_line.save(state.line)}

    def load(self, arrays: dict) -> _Guided:
        rng = np.random.default_rng(self.seed)
        rng.bit_generator.state = pickle.loads(arrays["rng"].tobytes())
        return _Guided(rng, float(arrays["step"]), _line.load(arrays))
