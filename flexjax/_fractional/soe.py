"""Full-memory Grunwald-Letnikov operators in O(1) work per step (sum of exponentials).

D^alpha f(t_k) ~ T^-alpha sum_{j=0}^{k} w_j f_{k-j} (the GL sum of ``_fractional``, full
memory) is split into an exact window of the ``n_w`` most recent samples and a tail
(lags j >= n_w) whose weights are a sum of exponentials in j.

The tail rests on an exact integral (Beta integral with x = e^-s), valid for
alpha > -1 and j > alpha:

    w_j = Gamma(j - alpha) / (Gamma(-alpha) Gamma(j + 1))
        = C(alpha) int_0^inf e^{-s j} (e^s - 1)^alpha ds,    C(alpha) = -sin(pi alpha) / pi.

Discretised on nodes s_i that do not depend on alpha, w_j ~ sum_i c_i(alpha) e^{-s_i j},
so one state per node and per *signal* (shared by all orders) carries the tail:

    z_i(k) = sum_{j >= n_w} e^{-s_i j} f_{k-j},
    z_i(k) = e^{-s_i} (z_i(k-1) + e^{-s_i (n_w - 1)} f_{k-n_w}),

and the tail of order alpha is sum_i c_i(alpha) z_i(k).

Quadrature (nodes fixed by n_w, the run length N and the dtype):

* s in [s_lo, s_hi], s_lo = 1/N, s_hi = 30/n_w: the trapezoidal rule in u = log s with
  step h, nodes s_lo e^{m h}, m = 1, 2, ... The integrand
  e^{(alpha+1) u} ((e^s - 1)/s)^alpha e^{-j e^u} is analytic in the strip |Im u| < pi/2
  and decays double-exponentially as u -> +inf, so the (infinite) trapezoidal rule is
  exponentially accurate, relative error ~ |Gamma(alpha+1+2 pi i/h) / Gamma(alpha+1)|,
  the same for every lag j; it grows with alpha (largest as alpha -> 2).
* s in [0, s_lo]: the trapezoidal nodes below s_lo (m = 0, -1, -2, ... to -inf) are
  *lumped* onto ``small_nodes`` Chebyshev-Lobatto points of [0, s_lo] (one of them
  s = 0) by interpolating e^{-s j} there (s j <= 1 for every lag of the run, so a
  polynomial of low degree is exact to rounding). The lumped weights are the sums
  over m of the trapezoidal weights times the Lagrange basis; the infinite remainder
  m < -K is summed in closed form (geometric series, first order in s). This is what
  makes alpha -> -1 work: there g ~ s^alpha is barely integrable at 0, the weight
  concentrates at s = 0, and C(alpha) / (1 - e^{-(alpha+1) h}) stays finite; at
  alpha = -1 the s = 0 node takes weight 1 exactly (the running sum, w_j = 1).

Integer orders -1, 0, 1, 2 are exact (C = 0 for 0, 1, 2: the tail vanishes; the window
holds the finite difference); the weights are smooth in alpha (gradients are finite
everywhere in [-1, 2], integer orders included).

Supported orders: -1 <= alpha <= 2 (the loop's mu, 1 - mu, -lam, 2 - lam - mu with
mu, lam in (0, 1]). Concrete orders outside raise ValueError; traced orders outside
give NaN values.

Measured (defaults, window 16, N = 10,100 lags): float64, 42 nodes: worst relative
error of the tail weights over j in [16, N - 1] and alpha in [-1, 2] 2.6e-11 (at
alpha -> 2; 3.2e-12 for alpha <= 1, 9.2e-12 for alpha <= 1.5); float32, 32 nodes: 4.7e-8.
Operator values on 10,001 samples of smooth signals agree with the direct GL sum to
<= 5e-11 (scale-relative) for alpha in [-1, 1.1]; orders above 1 of a signal much larger
than its derivative lose more to cancellation (t^2 at alpha = 1.9: ~1e-7).

Full memory only: a short-memory history (w_j = 0 for j >= N_h) is not a sum of
decaying exponentials and would need the samples of N_h steps back (O(N_h) state);
use ``GrunwaldLetnikov`` (``fractional="gl"``) for that.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._base.pytree import is_integer
from .gl import gl_weights
from .operator import FractionalOperator

ORDER_RANGE = (-1.0, 2.0)

# defaults chosen by measurement (see the module docstring and tests/test_soe.py)
DEFAULT_WINDOW = 16
DEFAULT_STEP = {"float64": 0.3, "float32": 0.4}  # trapezoidal step h in log s
DEFAULT_SMALL_NODES = {"float64": 9, "float32": 7}  # Chebyshev-Lobatto points on [0, s_lo]
_LOW = 1.0  # s_lo = _LOW / N
_HIGH = 30.0  # s_hi = _HIGH / n_w (e^{-s j} <= e^{-30} past it for every tail lag)
_LUMP = 30.0  # lumped trapezoidal nodes summed term by term down to s_lo e^{-_LUMP}
_OPTIONS = ("window", "step", "small_nodes")


class SoeDesign(NamedTuple):
    """The alpha-independent part of the quadrature (NumPy float64 constants)."""

    window: int  # n_w
    step: float  # h
    nodes: np.ndarray  # s_i, (m,): the small-s points first (nodes[0] = 0), then s_lo e^{m h}
    n_small: int  # number of small-s points
    log_small: np.ndarray  # log of the lumped trapezoidal nodes s_lo e^{-m h}, m = 0..K-1
    lagrange: np.ndarray  # (K, n_small): Lagrange basis of the small points at those nodes
    log_rest: float  # log of s_lo e^{-K h}: the first node of the closed-form remainder
    basis_slope: np.ndarray  # (n_small,): d l_i / ds at s = 0


def _log_phi(s):
    """log((e^s - 1) / s) (> 0 for s > 0)."""
    return np.log(np.expm1(s) / s)


def soe_design(window: int, n_total: int, step: float, small_nodes: int) -> SoeDesign:
    """Nodes for lags j in [window, n_total - 1] (float64 NumPy, no alpha)."""
    s_lo = _LOW / max(n_total, 1)
    s_hi = _HIGH / window
    n_big = max(int(math.ceil(math.log(s_hi / s_lo) / step)), 0)
    big = s_lo * np.exp(step * np.arange(1, n_big + 1))
    m = small_nodes
    x = (1.0 - np.cos(np.pi * np.arange(m) / (m - 1))) / 2.0  # Chebyshev-Lobatto on [0, 1]
    bary = (-1.0) ** np.arange(m)
    bary[0] *= 0.5
    bary[-1] *= 0.5
    n_lump = int(math.ceil(_LUMP / step))
    t = np.exp(-step * np.arange(n_lump))  # lumped nodes / s_lo, in (0, 1]
    diff = t[:, None] - x[None, :]
    hit = diff == 0.0
    ratio = bary / np.where(hit, 1.0, diff)
    basis = ratio / ratio.sum(axis=1, keepdims=True)
    rows = hit.any(axis=1)
    basis[rows] = hit[rows].astype(float)
    slope = np.zeros(m)
    slope[1:] = (bary[1:] / bary[0]) / (x[0] - x[1:])
    slope[0] = -slope[1:].sum()
    return SoeDesign(
        window=window,
        step=step,
        nodes=np.concatenate([s_lo * x, big]),
        n_small=m,
        log_small=np.log(s_lo * t),
        lagrange=basis,
        log_rest=math.log(s_lo) - step * n_lump,
        basis_slope=slope / s_lo,
    )


def _x_over_one_minus_exp(x):
    """x / (1 - e^{-x}), smooth through x = 0 (value and gradient)."""
    small = jnp.abs(x) < 1e-2
    safe = jnp.where(small, 1.0, x)
    series = 1.0 + x / 2.0 + x**2 / 12.0 - x**4 / 720.0
    return jnp.where(small, series, safe / (-jnp.expm1(-safe)))


def _constants(design: SoeDesign, dtype):
    """The alpha-independent arrays of ``_tail`` in ``dtype``."""
    big = design.nodes[design.n_small :]
    arrays = (
        np.log(big),
        _log_phi(big),
        design.log_small,
        _log_phi(np.exp(design.log_small)),
        design.lagrange,
        design.basis_slope,
        np.asarray(design.log_rest),
    )
    return tuple(jnp.asarray(a, dtype) for a in arrays)


def _tail(alpha, constants, step):
    """c_i(alpha) from the constants of ``_constants`` (pure jnp; jit, grad, vmap)."""
    log_big, logphi_big, log_small, logphi_small, lagrange, slope, log_rest = constants
    beta = alpha + 1.0
    h = step
    c = jnp.sin(jnp.pi * beta) / jnp.pi  # = C(alpha) = -sin(pi alpha) / pi
    w_big = c * h * jnp.exp(beta * log_big + alpha * logphi_big)
    lumped = (c * h * jnp.exp(beta * log_small + alpha * logphi_small)) @ lagrange
    # remainder, nodes s_r e^{-m h} (m >= 0): phi(s) ~ 1 + alpha s / 2, l_i(s) ~ l_i(0) + l_i'(0) s;
    # sinc(beta) x(beta h) = C h / (1 - e^{-beta h}), finite at alpha = -1
    rest0 = jnp.sinc(beta) * _x_over_one_minus_exp(beta * h) * jnp.exp(beta * log_rest)
    rest1 = c * h * jnp.exp((beta + 1.0) * log_rest) / (-jnp.expm1(-(beta + 1.0) * h))
    at_zero = (jnp.arange(slope.shape[0]) == 0).astype(slope.dtype)
    w_small = lumped + rest0 * at_zero + rest1 * (slope + alpha / 2.0 * at_zero)
    return jnp.concatenate([w_small, w_big])


def tail_weights(order, design: SoeDesign, dtype):
    """c_i(alpha), (m,): sum_i c_i e^{-s_i j} ~ w_j for j >= window (no T^-alpha)."""
    return _tail_jit(jnp.asarray(order, dtype), _constants(design, dtype), design.step)


_tail_jit = jax.jit(_tail, static_argnums=2)


@functools.partial(jax.jit, static_argnums=(3, 4))
def _operator_weights(orders, dt, constants, step, window):
    """Reversed window weights (n_w, n_ops: w_{n_w - 1} first) and tail coefficients
    (m, n_ops)."""
    lo, hi = ORDER_RANGE

    def one(alpha):
        scale = dt ** (-alpha)
        ok = (alpha >= lo) & (alpha <= hi)
        tail = jnp.where(ok, _tail(alpha, constants, step) * scale, jnp.nan)
        return gl_weights(alpha, window, orders.dtype) * scale, tail

    window_weights, tails = jax.vmap(one, out_axes=-1)(orders)
    return window_weights[::-1], tails


def _is_bool(value) -> bool:
    return isinstance(value, (bool, np.bool_))


def _check_orders(orders) -> None:
    lo, hi = ORDER_RANGE
    for a in orders:
        if isinstance(a, jax.core.Tracer):
            continue
        value = np.asarray(a)
        if value.ndim != 0 or not np.isfinite(value) or not lo <= float(value) <= hi:
            raise ValueError(
                f"SumOfExponentials order {a!r} is not supported; allowed: scalars in "
                f"[{lo}, {hi}] (use GrunwaldLetnikov for other orders)"
            )


class SumOfExponentials(FractionalOperator):
    """Several full-memory GL orders of one signal, O(1) work and state per step.

    A ``FractionalOperator`` (``Config(fractional="soe")``): ``begin_block`` has nothing to
    do; ``block`` and ``offset`` are not used.

    State: (ring buffer of the last ``window`` samples, one tail state per node).
    Per step: ``window + n_nodes`` products per order, ``n_nodes`` state updates.

    Options: ``window`` (n_w, default 16), ``step`` (trapezoidal step h in log s, default
    0.3 in float64, 0.4 in float32), ``small_nodes`` (points on [0, 1/N], default 9 / 7).
    With the defaults and N = 10,100: 42 nodes in float64, 32 in float32.
    Orders: -1 <= alpha <= 2 (module docstring). Lags are resolved up to n_total - 1.
    """

    full_memory_only = True

    def __init__(self, orders, n_history: int, n_total: int, block: int, dt, dtype, **options):
        unknown = set(options) - set(_OPTIONS)
        if unknown:
            raise ValueError(
                f"SumOfExponentials has no option(s) {sorted(unknown)}; allowed: {list(_OPTIONS)}"
            )
        if n_history < n_total - block + 1:
            raise ValueError(
                f"SumOfExponentials is full memory only: n_history = {n_history} is shorter than "
                f"the run ({n_total} samples padded to blocks of {block}); allowed: n_history >= "
                f"{n_total - block + 1} (full memory), or GrunwaldLetnikov for short memory"
            )
        _check_orders(orders)
        name = jnp.dtype(dtype).name
        key = name if name in DEFAULT_STEP else "float64"
        window = options.get("window", DEFAULT_WINDOW)
        step = options.get("step", DEFAULT_STEP[key])
        small = options.get("small_nodes", DEFAULT_SMALL_NODES[key])
        if not is_integer(window) or window < 3:
            raise ValueError(f"SumOfExponentials window = {window!r}; allowed: an integer >= 3")
        real = isinstance(step, (int, float, np.integer, np.floating)) and not _is_bool(step)
        if not (real and 0 < step <= 2):
            raise ValueError(f"SumOfExponentials step = {step!r}; allowed: a number in (0, 2]")
        if not is_integer(small) or small < 2:
            raise ValueError(f"SumOfExponentials small_nodes = {small!r}; allowed: an integer >= 2")
        window, small = int(window), int(small)
        self.n_history, self.n_total, self.block, self.dtype = n_history, n_total, block, dtype
        self.n_ops = len(orders)
        self.window = window
        self.design = soe_design(window, n_total, float(step), small)
        self.n_nodes = self.design.nodes.size
        nodes = self.design.nodes
        self.decay = jnp.asarray(np.exp(-nodes), dtype)  # e^{-s_i}
        self.entry = jnp.asarray(np.exp(-nodes * (window - 1)), dtype)  # e^{-s_i (n_w - 1)}

        orders = jnp.stack([jnp.asarray(a, dtype) for a in orders])
        self.window_weights, self.coefficients = _operator_weights(
            orders, jnp.asarray(dt, dtype), _constants(self.design, dtype), self.design.step, window
        )  # w_{n_w - 1}, ..., w_0 (oldest sample first); (n_nodes, n_ops); T^-alpha included

    def init(self):
        """Empty window, zero tail states."""
        return (jnp.zeros((self.window,), self.dtype), jnp.zeros((self.n_nodes,), self.dtype))

    def step(self, state, sample, k, offset=None):
        """Store the sample of step ``k``; the values of all orders at t_k, (n_ops,).

        The window is a shift register, oldest sample first, so its weights are fixed
        (no index arithmetic per step); the sample leaving it enters the tail states."""
        buffer, tail = state
        leaving = buffer[0]  # f_{k-n_w}
        tail = self.decay * (tail + self.entry * leaving)
        buffer = jnp.concatenate([buffer[1:], jnp.reshape(sample, (1,)).astype(buffer.dtype)])
        return (buffer, tail), buffer @ self.window_weights + tail @ self.coefficients
