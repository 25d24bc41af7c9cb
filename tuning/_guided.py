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

from ._baselines import _check_method
from ._cost import gradient_sims


class _Guided(NamedTuple):
    """State of :class:`GuidedSearch`."""

    rng: np.random.Generator  # draws the perturbations
    step: float  # their standard deviation, in z
    eta: float  # centre of the line's step lengths
    direction: np.ndarray | None  # descent direction at grad_z (None: no gradient yet)
    grad_z: np.ndarray | None  # where the gradient was taken
    sq_mean: np.ndarray | None  # running mean of g^2
    n_grads: int  # gradients taken


def descent_direction(g: np.ndarray, sq_mean, decay: float):
    """d = g / sqrt(v), v the running mean of g^2 (None, v when g is not usable)."""
    if not np.all(np.isfinite(g)) or not np.any(g):
        return None, sq_mean
    sq = g * g if sq_mean is None else decay * sq_mean + (1 - decay) * g * g
    root = np.sqrt(sq)
    return g / (root + 1e-12 * root.max()), sq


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
    label = "guided search"

    @property
    def name(self) -> str:
        return "guided" if self.use_gradient else "guided-no-gradient"

    def __post_init__(self):
        _check_method(self, popsize=1, positive=("step", "shrink", "eta", "decay"))
        if not isinstance(self.n_line, int) or not 0 <= self.n_line <= self.popsize:
            raise ValueError(
                f"GuidedSearch.n_line = {self.n_line!r}; allowed: an integer in [0, popsize]"
            )

    @property
    def lines(self) -> int:
        return self.n_line if self.use_gradient else 0

    def init(self, z0: np.ndarray) -> _Guided:
        return _Guided(np.random.default_rng(self.seed), self.step, self.eta, None, None, None, 0)

    # -- the gradient (search calls these before ask) ------------------------------------------
    def gradient_sims(self, state: _Guided, objective, best_z: np.ndarray) -> int:
        """Simulations the next population's gradient costs (0: none needed)."""
        if not self.lines or (state.grad_z is not None and np.array_equal(state.grad_z, best_z)):
            return 0
        return gradient_sims(objective.mode, objective.n_scenarios, dim=best_z.size)

    def prepare(self, state: _Guided, objective, best_z: np.ndarray):
        """The exact J and gradient at ``best_z``: (state with the new direction, J)."""
        value, grad, _ = objective.jitted.value_and_grad(np.asarray(best_z, np.float64))
        direction, sq = descent_direction(np.asarray(grad, np.float64), state.sq_mean, self.decay)
        state = state._replace(direction=direction, grad_z=best_z.copy(), sq_mean=sq)
        return state._replace(n_grads=state.n_grads + 1), float(value)

    # -- ask / tell ------------------------------------------------------------------------------
    def _scales(self) -> np.ndarray:
        return 2.0 ** (np.arange(self.lines) - self.lines // 2)

    def ask(self, state: _Guided, best_z: np.ndarray, *, first: bool) -> np.ndarray:
        lines = self.lines if state.direction is not None else 0
        Z = best_z + state.step * state.rng.standard_normal((self.popsize - lines, best_z.size))
        if first and not self.lines:
            Z[0] = best_z  # random search's first population holds z0
        if lines:
            steps = state.eta * self._scales()
            Z = np.concatenate([Z, best_z - steps[:, None] * state.direction[None, :]])
        return Z

    def tell(self, state: _Guided, Z: np.ndarray, values: np.ndarray, *, improved: bool):
        lines = self.lines if state.direction is not None else 0
        winner = int(np.argmin(values))
        n_random = len(Z) - lines
        if improved and winner >= n_random:
            state = state._replace(eta=state.eta * float(self._scales()[winner - n_random]))
        if not improved:
            state = state._replace(step=state.step * self.shrink)
            if lines:
                state = state._replace(eta=state.eta * 0.5)
        return state

    # -- checkpoint --------------------------------------------------------------------------------
    def save(self, state: _Guided) -> dict:
        rng = np.frombuffer(pickle.dumps(state.rng.bit_generator.state), np.uint8)
        out = {"rng": rng, "scalars": np.array([state.step, state.eta, state.n_grads], float)}
        for name in ("direction", "grad_z", "sq_mean"):
            value = getattr(state, name)
            out[name] = np.zeros(0) if value is None else value
        return out

    def load(self, arrays: dict) -> _Guided:
        rng = np.random.default_rng(self.seed)
        rng.bit_generator.state = pickle.loads(arrays["rng"].tobytes())
        step, eta, n_grads = arrays["scalars"]
        kept = {
            n: (arrays[n] if arrays[n].size else None) for n in ("direction", "grad_z", "sq_mean")
        }
        return _Guided(rng, float(step), float(eta), n_grads=int(n_grads), **kept)
