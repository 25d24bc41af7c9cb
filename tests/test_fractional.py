"""Grunwald-Letnikov operators against independent truths: closed forms of D^a t^k, the
Gamma-function form of the weights, the integer-order limits, direct sums and finite
differences in the order."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.special import gammaln, gammasgn, psi

import flexjax as fj

NON_INTEGER = [-0.9, -0.1, 0.1, 0.5, 0.9]
# eager associative_scan compiles each of its ~log2(n) levels separately: jit everything
gl_derivative_jit = jax.jit(fj.gl_derivative, static_argnums=3)
gl_weights_jit = jax.jit(fj.gl_weights, static_argnums=(1, 2))
weights_jacfwd = jax.jit(jax.jacfwd(fj.gl_weights), static_argnums=1)
weights_jacrev = jax.jit(jax.jacrev(fj.gl_weights), static_argnums=1)


def weights_closed_form(alpha: float, n: int) -> np.ndarray:
    """w_j = Gamma(j - a) / (Gamma(-a) Gamma(j + 1)), j = 0..n-1, through log-Gamma and
    signs (Gamma overflows past j ~ 170)."""
    j = np.arange(n, dtype=float)
    sign = gammasgn(j - alpha) * gammasgn(-alpha)
    return sign * np.exp(gammaln(j - alpha) - gammaln(-alpha) - gammaln(j + 1.0))


def direct_sum(signal: np.ndarray, alpha: float, dt: float, n_history: int) -> np.ndarray:
    """D^a at every sample as the literal sum T^-a sum_{j <= min(k, N_h - 1)} w_j f_{k-j},
    with w_j from the Gamma closed form (nothing from flexjax)."""
    if alpha == 0.0:  # Gamma(-a) is infinite at integers: the limits of the closed form
        w = np.r_[1.0, np.zeros(len(signal) - 1)]
    elif alpha == 1.0:
        w = np.r_[1.0, -1.0, np.zeros(len(signal) - 2)]
    else:
        w = weights_closed_form(alpha, len(signal))
    out = np.empty(len(signal))
    for k in range(len(signal)):
        m = min(k, n_history - 1)
        out[k] = dt ** (-alpha) * sum(w[j] * signal[k - j] for j in range(m + 1))
    return out


@pytest.mark.parametrize("alpha", NON_INTEGER)
@pytest.mark.parametrize("power", [1, 2])
def test_power_law_closed_form_and_first_order(alpha, power):
    """D^a t^k = Gamma(k+1)/Gamma(k+1-a) t^(k-a) at t = 1, error O(h).

    For f = t^k with k >= 1 (f(0) = 0) the GL error at fixed t is c_1 h + O(h^2) (Lubich:
    the starting term is O(h^(k+1)) <= O(h^2)), so the log-log slope over h = 1/50..1/800
    must be 1 up to the O(h) relative correction: measured 0.9988..1.0017. The band
    [0.95, 1.05] is far tighter than the 0.8-1.3 that would still pass a method of order
    1 with a large second-order term, and excludes order 0 (no convergence) and 2.
    """
    ns = np.array([50, 100, 200, 400, 800])
    errors = []
    for n in ns:
        h = 1.0 / n
        # one compiled length for every h: samples past t = 1 (index n) cannot enter the
        # causal sum at index n, so zero padding changes nothing there
        samples = np.zeros(ns[-1] + 1)
        samples[: n + 1] = (np.arange(n + 1) * h) ** power
        approx = float(gl_derivative_jit(jnp.asarray(samples), alpha, h)[n])
        exact = math.gamma(power + 1) / math.gamma(power + 1 - alpha)  # t = 1
        errors.append(abs(approx - exact))
    errors = np.array(errors)
    assert np.all(np.diff(errors) < 0), errors
    slope = np.polyfit(np.log(1.0 / ns), np.log(errors), 1)[0]
    assert 0.95 <= slope <= 1.05, slope
    # and the error really is small: |c_1| h with |c_1| of order one (measured <= 0.95)
    assert errors[-1] <= 2.0 / ns[-1], errors


def test_order_zero_is_identity_exactly():
    """w = (1, 0, 0, ...) and T^0 = 1: adding exact zeros is exact, so bit-for-bit."""
    rng = np.random.default_rng(0)
    signal = rng.standard_normal(64)
    out = np.asarray(gl_derivative_jit(jnp.asarray(signal), 0.0, 1e-3))
    np.testing.assert_array_equal(out, signal)


def test_order_one_is_backward_difference():
    """w = (1, -1, 0, ...): (f_k - f_{k-1}) / T with f_{-1} = 0. The code multiplies by
    T^-1 = 1000.0000000000001 (not exactly 1/T) where we divide by T, so agreement is to a
    couple of ulps of the difference, not bitwise: rtol 1e-14 (~45 ulp) with an absolute floor
    of 1e-12 for differences that cancel to near zero (|f| ~ 1 / T = 1e3 => ulp ~ 1e-13)."""
    rng = np.random.default_rng(1)
    dt = 1e-3
    signal = rng.standard_normal(64)
    out = np.asarray(gl_derivative_jit(jnp.asarray(signal), 1.0, dt))
    expected = np.diff(np.r_[0.0, signal]) / dt
    np.testing.assert_allclose(out, expected, rtol=1e-14, atol=1e-12)
    # exact zeros beyond lag 1: the weights themselves
    w = np.asarray(gl_weights_jit(1.0, 50))
    np.testing.assert_array_equal(w, np.r_[1.0, -1.0, np.zeros(48)])
    np.testing.assert_array_equal(np.asarray(gl_weights_jit(0.0, 50)), np.r_[1.0, np.zeros(49)])


@pytest.mark.parametrize("alpha", NON_INTEGER)
def test_weights_gamma_closed_form(alpha):
    """The recursion against Gamma(j-a)/(Gamma(-a)Gamma(j+1)) for j < 2000.

    Error budget: the recursion's product of j factors carries ~j/2 ulp (<= 2.2e-13 at
    j = 2000); the log-Gamma route loses |lgamma| * eps ~ 1.5e4 * 1.1e-16 ~ 1.7e-12 in the
    exponent at j = 2000. rtol 1e-11 is ~5x the sum; a wrong factor (e.g. alpha -> alpha+1,
    or an off-by-one in j) is wrong by O(1)."""
    n = 2000
    got = np.asarray(gl_weights_jit(alpha, n))
    np.testing.assert_allclose(got, weights_closed_form(alpha, n), rtol=1e-11, atol=0)
    # and the asymptotic law w_j ~ j^(-a-1) / Gamma(-a), an independent check of the tail
    # (relative correction a(a+1)/(2j) <= 4e-4 at j = 2000)
    tail = got[-1] * math.gamma(-alpha) * (n - 1.0) ** (alpha + 1.0)
    assert abs(tail - 1.0) < 1e-3, tail


@pytest.mark.parametrize("alpha", [-0.9, 0.0, 0.5, 1.0])
def test_weight_gradient_in_order(alpha):
    """dw/da: forward and reverse mode against central differences (step 1e-6: the weights
    are degree-j polynomials in a, so truncation h^2 w'''/6 is < 1e-11 for j < 40; roundoff
    eps/h ~ 2e-10 sets atol 1e-8) and against closed forms:
    a = 0: dw_j = -1/j; a = 1: dw_1 = -1, dw_j = 1/(j(j-1)) (only the zero factor's term of the
    product rule survives: these are exactly the points where cumprod's division rule breaks);
    non-integer a: dw_j = w_j (psi(-a) - psi(j-a)) from the Gamma form."""
    n = 40
    fwd = np.asarray(weights_jacfwd(jnp.asarray(alpha), n))
    rev = np.asarray(weights_jacrev(jnp.asarray(alpha), n))
    h = 1e-6
    fd = (np.asarray(gl_weights_jit(alpha + h, n)) - np.asarray(gl_weights_jit(alpha - h, n))) / (
        2 * h
    )
    assert np.all(np.isfinite(fwd)) and np.all(np.isfinite(rev))
    np.testing.assert_allclose(fwd, fd, rtol=0, atol=1e-8)
    np.testing.assert_allclose(rev, fwd, rtol=1e-14, atol=1e-15)  # same expression, two modes
    j = np.arange(1, n, dtype=float)
    if alpha == 0.0:
        closed = -1.0 / j
    elif alpha == 1.0:
        closed = np.r_[-1.0, 1.0 / (j[1:] * (j[1:] - 1.0))]
    else:
        closed = weights_closed_form(alpha, n)[1:] * (psi(-alpha) - psi(j - alpha))
    assert fwd[0] == 0.0  # w_0 = 1 for every order
    np.testing.assert_allclose(fwd[1:], closed, rtol=1e-12, atol=1e-15)


def drive(make_op, signal, block):
    """Feed ``signal`` to the operator one sample at a time, as the scan of _simulate does:
    ``begin_block`` at the first sample of each block of ``block`` samples, the steps on the
    part ``split_state`` gives them (the operator is built inside the same jit, so its
    weights are computed once)."""

    @jax.jit
    def run(signal):
        op = make_op()
        ks = jnp.arange(signal.shape[0])

        def body(state, xs):
            k, x = xs
            state = jax.lax.cond(k % block == 0, lambda s: op.begin_block(s, k), lambda s: s, state)
            kept, stepped = op.split_state(state)
            stepped, values = op.step(stepped, x, k, k % block)
            return op.join_state(kept, stepped), values

        return jax.lax.scan(body, op.init(), (ks, signal))[1]

    return np.asarray(run(jnp.asarray(signal)))


SIGNAL = np.sin(np.arange(37) * 0.3) + 0.1 * np.arange(37)
ORDERS = [0.9, 0.1, -0.9, 1.0, 0.0]
# direct sums and the operator do the same float64 sums in a different order: roundoff
# ~ (number of terms) * eps * max|w_j f| * T^-a ~ 37 * 1.1e-16 * 5 * 1e3 ~ 2e-11 at the
# worst (a = 1, T = 1e-3); 1e-10 absolute is 5x that and 1e-7 of the values (~1e3).
GL_ATOL = 1e-10


@pytest.mark.parametrize("block", [len(SIGNAL), 1])
@pytest.mark.parametrize("n_history", [50, 10, 1])
def test_step_equals_direct_sum(n_history, block):
    """GrunwaldLetnikov.step sample by sample == the literal sum, for every order at once,
    with full memory (a history longer than the 37 samples) and short memory (10: the
    history is 3 times shorter than the run; 1: only the current sample); one block (every
    sum inside the block) and blocks of one sample (every sum but w_0 f_k from before it)."""
    dt = 1e-3
    n_total = len(SIGNAL)
    got = drive(
        lambda: fj.GrunwaldLetnikov(ORDERS, n_history, n_total, block, dt, jnp.float64),
        SIGNAL,
        block,
    )
    assert got.shape == (len(SIGNAL), len(ORDERS))
    for i, alpha in enumerate(ORDERS):
        want = direct_sum(SIGNAL, alpha, dt, n_history)
        np.testing.assert_allclose(got[:, i], want, rtol=0, atol=GL_ATOL)
        # the whole-signal reference form agrees as well
        ref = np.asarray(gl_derivative_jit(jnp.asarray(SIGNAL), alpha, dt, n_history))
        np.testing.assert_allclose(ref, want, rtol=0, atol=GL_ATOL)


@pytest.mark.parametrize("n_history,block", [(40, 8), (10, 4), (3, 1)])
def test_blocked_layout_equals_direct_sum(n_history, block):
    """The operator the scan uses (fj.GrunwaldLetnikov) == the literal sum: history of whole
    blocks, spanning a few blocks, and blocks of one sample."""
    dt = 1e-3
    n_total = 40  # a whole number of blocks, as in _simulate
    signal = np.r_[SIGNAL, 0.5, -0.25, 0.125][:n_total]
    got = drive(
        lambda: fj.GrunwaldLetnikov(ORDERS, n_history, n_total, block, dt, jnp.float64),
        signal,
        block,
    )
    for i, alpha in enumerate(ORDERS):
        want = direct_sum(signal, alpha, dt, n_history)
        np.testing.assert_allclose(got[:, i], want, rtol=0, atol=GL_ATOL)
