"""The gradient line that :class:`GuidedSearch` and :class:`GradientCMAES` add to their
populations: ``n`` points ``z_b - eta c_j d`` (c_j = 2^(j - n/2)) on the descent direction
d = g / sqrt(v) at the best point z_b (g the exact gradient of J, v a running mean of g^2:
RMSprop scaling), and the rule that adapts eta (to the winning step length, or halved when
the population brought no improvement). Pure functions of a :class:`Line`.

With ``memory = m > 0`` the direction is quasi-Newton: d = H g, H the L-BFGS inverse Hessian
of the last m pairs (s, y) = (z_b' - z_b, g' - g) between the points where gradients were taken
(Nocedal & Wright, Algorithm 7.4: the two-loop recursion, H_0 = (s.y / y.y) I; a pair with
s.y <= 1e-10 |s| |y| is not kept, so H stays positive definite), and eta restarts at 1 with
every new direction (the quasi-Newton step is already scaled): the batched line then tries
1/16 ... 8 times the quasi-Newton step in one call. Until the first pair, the RMSprop
direction."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

_ARRAYS = ("direction", "grad_z", "sq_mean", "gradient", "s_pairs", "y_pairs")
CURVATURE = 1e-10  # a pair (s, y) is kept when s.y > CURVATURE |s| |y|


class Line(NamedTuple):
    """The line's state."""

    eta: float  # centre of the step lengths, in z
    direction: np.ndarray | None = None  # d at grad_z (None: no usable gradient yet)
    grad_z: np.ndarray | None = None  # where the gradient was taken
    sq_mean: np.ndarray | None = None  # running mean of g^2
    n_grads: int = 0  # gradients taken
    gradient: np.ndarray | None = None  # g at grad_z (quasi-Newton)
    s_pairs: np.ndarray | None = None  # (k, d) the last k <= memory steps s (quasi-Newton)
    y_pairs: np.ndarray | None = None  # (k, d) their gradient changes y


def descent_direction(g: np.ndarray, sq_mean, decay: float):
    """d = g / sqrt(v), v the running mean of g^2 (None, v when g is not usable)."""
    if not np.all(np.isfinite(g)) or not np.any(g):
        return None, sq_mean
    sq = g * g if sq_mean is None else decay * sq_mean + (1 - decay) * g * g
    root = np.sqrt(sq)
    return g / (root + 1e-12 * root.max()), sq


def quasi_newton(g: np.ndarray, s_pairs: np.ndarray, y_pairs: np.ndarray) -> np.ndarray:
    """H g by the L-BFGS two-loop recursion over the pairs (oldest first)."""
    q = g.copy()
    rho = 1.0 / np.einsum("kd,kd->k", y_pairs, s_pairs)
    alpha = np.zeros(len(s_pairs))
    for i in range(len(s_pairs) - 1, -1, -1):
        alpha[i] = rho[i] * (s_pairs[i] @ q)
        q = q - alpha[i] * y_pairs[i]
    s, y = s_pairs[-1], y_pairs[-1]
    r = q * ((s @ y) / (y @ y))
    for i in range(len(s_pairs)):
        beta = rho[i] * (y_pairs[i] @ r)
        r = r + s_pairs[i] * (alpha[i] - beta)
    return r


def _pairs(line: Line, g: np.ndarray, best_z: np.ndarray, memory: int):
    """The pairs with (best_z - grad_z, g - gradient) added when it has curvature."""
    S, Y = line.s_pairs, line.y_pairs
    if line.gradient is None or line.grad_z is None or not np.all(np.isfinite(g)):
        return S, Y
    s, y = best_z - line.grad_z, g - line.gradient
    if not s @ y > CURVATURE * np.linalg.norm(s) * np.linalg.norm(y):
        return S, Y
    S = s[None] if S is None else np.concatenate([S, s[None]])[-memory:]
    Y = y[None] if Y is None else np.concatenate([Y, y[None]])[-memory:]
    return S, Y


def scales(n: int) -> np.ndarray:
    """c_j = 2^(j - n/2), j = 0 .. n-1."""
    return 2.0 ** (np.arange(n) - n // 2)


def sims(line: Line, n: int, objective, best_z: np.ndarray) -> int:
    """Simulations the next gradient costs: 0 without line points or when z_b has not moved."""
    if not n or (line.grad_z is not None and np.array_equal(line.grad_z, best_z)):
        return 0
    return objective.gradient_sims


def take_gradient(line: Line, objective, best_z: np.ndarray, decay: float, memory: int = 0):
    """The exact J and gradient at ``best_z``: (the line with its new direction, J); with
    ``memory`` > 0 the quasi-Newton direction (module doc)."""
    value, grad, _ = objective.jitted.value_and_grad(np.asarray(best_z, np.float64))
    g = np.asarray(grad, np.float64)
    direction, sq = descent_direction(g, line.sq_mean, decay)
    eta = line.eta
    if memory:
        S, Y = _pairs(line, g, best_z, memory)
        usable = direction is not None
        line = line._replace(s_pairs=S, y_pairs=Y, gradient=g.copy() if usable else None)
        if S is not None and usable:
            direction, eta = quasi_newton(g, S, Y), 1.0
    line = line._replace(direction=direction, grad_z=best_z.copy(), sq_mean=sq, eta=eta)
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
    kept = {n: (arrays[n] if n in arrays and arrays[n].size else None) for n in _ARRAYS}
    return Line(float(eta), n_grads=int(n_grads), **kept)
