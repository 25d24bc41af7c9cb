"""The gradient line that :class:`GuidedSearch` and :class:`GradientCMAES` add to their
populations: ``n`` points ``z_b - eta c_j d`` (c_j = 2^(j - n/2)) on the descent direction
d = g / sqrt(v) at the best point z_b (g the exact gradient of J, v a running mean of g^2:
RMSprop scaling), and the rule that adapts eta (to the winning step length, or halved when
the population brought no improvement). Pure functions of a :class:`Line`."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ._cost import gradient_sims

_ARRAYS = ("direction", "grad_z", "sq_mean")


class Line(NamedTuple):
    """The line's state."""

    eta: float  # centre of the step lengths, in z
    direction: np.ndarray | None = None  # d at grad_z (None: no usable gradient yet)
    grad_z: np.ndarray | None = None  # where the gradient was taken
    sq_mean: np.ndarray | None = None  # running mean of g^2
    n_grads: int = 0  # gradients taken


def descent_direction(g: np.ndarray, sq_mean, decay: float):
    """d = g / sqrt(v), v the running mean of g^2 (None, v when g is not usable)."""
    if not np.all(np.isfinite(g)) or not np.any(g):
        return None, sq_mean
    sq = g * g if sq_mean is None else decay * sq_mean + (1 - decay) * g * g
    root = np.sqrt(sq)
    return g / (root + 1e-12 * root.max()), sq


def scales(n: int) -> np.ndarray:
    """c_j = 2^(j - n/2), j = 0 .. n-1."""
    return 2.0 ** (np.arange(n) - n // 2)


def sims(line: Line, n: int, objective, best_z: np.ndarray) -> int:
    """Simulations the next gradient costs: 0 without line points or when z_b has not moved."""
    if not n or (line.grad_z is not None and np.array_equal(line.grad_z, best_z)):
        return 0
    return gradient_sims(objective.mode, objective.n_scenarios, dim=best_z.size)


def take_gradient(line: Line, objective, best_z: np.ndarray, decay: float):
    """The exact J and gradient at ``best_z``: (the line with its new direction, J)."""
    value, grad, _ = objective.jitted.value_and_grad(np.asarray(best_z, np.float64))
    direction, sq = descent_direction(np.asarray(grad, np.float64), line.sq_mean, decay)
    line = line._replace(direction=direction, grad_z=best_z.copy(), sq_mean=sq)
    return line._replace(n_grads=line.n_grads + 1), float(value)


def points(line: Line, n: int, best_z: np.ndarray) -> np.ndarray:
    """The ``n`` line points, (n, d) (call only with a direction)."""
    steps = line.eta * scales(n)
    return best_z - steps[:, None] * line.direction[None, :]


def adapt(line: Line, n: int, won: int | None, improved: bool) -> Line:
    """eta after a population: times the scale of line point ``won`` when it won, halved
    when nothing improved (no change before the first usable gradient)."""
    if not n or line.direction is None:
        return line
    if improved and won is not None:
        return line._replace(eta=line.eta * float(scales(n)[won]))
    if not improved:
        return line._replace(eta=line.eta * 0.5)
    return line


def save(line: Line) -> dict:
    """The line as named arrays for a checkpoint."""
    out = {"line": np.array([line.eta, line.n_grads], float)}
    for name in _ARRAYS:
        value = getattr(line, name)
        out[name] = np.zeros(0) if value is None else value
    return out


def load(arrays: dict) -> Line:
    """The line of :func:`save`'s arrays."""
    eta, n_grads = arrays["line"]
    kept = {n: (arrays[n] if arrays[n].size else None) for n in _ARRAYS}
    return Line(float(eta), n_grads=int(n_grads), **kept)
