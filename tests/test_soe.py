"""Sum-of-exponentials (O(1) per step) full-memory GL operators against exact GL sums."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import rel_err

import flexjax as fj
from flexjax._fractional.soe import SumOfExponentials, tail_weights

N = 10_001  # samples of a 10 s run at T = 1 ms
DT = 1e-3
ORDERS = [-1.0, -0.9, -0.1, 0.1, 0.5, 0.9, 1.1]


def exact_weights(order, n):
    """GL weights by the recursion, in extended precision where NumPy has it."""
    a = np.longdouble(order)
    factors = 1 - (a + 1) / np.arange(1, n, dtype=np.longdouble)
    return np.concatenate([[np.longdouble(1)], np.cumprod(factors)])


def exact_gl(samples, order, dt, at=None):
    """Full-memory GL of a signal by the direct sum, at the samples ``at`` (default all)."""
    n = samples.size
    w = exact_weights(order, n).astype(float)
    at = np.arange(n) if at is None else at
    return np.array([w[: k + 1] @ samples[k::-1] for k in at]) * dt ** (-order)


def run(op, samples):
    """Drive ``op`` step by step through one lax.scan; values (N, n_ops)."""

    def body(state, x):
        k, v = x
        return op.step(state, v, k, 0)

    n = samples.shape[0]
    return jax.lax.scan(body, op.init(), (jnp.arange(n), samples))[1]


def test_tail_weights_match_gl():
    # Worst measured over alpha in [-1, 2] (float64 defaults): 2.6e-11, set by the
    # trapezoidal rule as alpha -> 2 (below 5e-12 for alpha <= 1.1). The reference
    # recursion's own rounding is <= ~1e-13 at j = 1e4, so 1e-10 has a 4x margin.
    op = SumOfExponentials([0.5], N, N, 1, DT, jnp.float64)
    design = op.design
    assert op.n_nodes <= 45
    lags = np.arange(design.window, N + 1)
    decays = np.exp(-np.outer(lags, design.nodes))
    alphas = [a for a in np.linspace(-1, 2, 31) if abs(a - round(a)) > 1e-9 or a == -1]
    for alpha in [*alphas, -0.999, 0.001, 0.999, 1.001, 1.999]:
        approx = decays @ np.asarray(tail_weights(alpha, design, jnp.float64))
        w = exact_weights(alpha, N + 1)[design.window :].astype(float)
        assert np.max(np.abs(approx / w - 1)) < 1e-10, alpha
    # integer orders: -1 is the running sum, 0, 1, 2 have no tail (C = 0)
    approx = decays @ np.asarray(tail_weights(-1.0, design, jnp.float64))
    assert np.max(np.abs(approx - 1)) < 1e-14
    for alpha in (0.0, 1.0, 2.0):
        assert np.max(np.abs(decays @ np.asarray(tail_weights(alpha, design, jnp.float64)))) < 1e-14


def test_float32_design_accuracy():
    # the float32 defaults (fewer nodes) resolve the weights to about float32 rounding
    op = SumOfExponentials([0.5], N, N, 1, DT, jnp.float32)
    design = op.design
    assert op.n_nodes < 35
    lags = np.arange(design.window, N + 1)
    decays = np.exp(-np.outer(lags, design.nodes))
    for alpha in (-0.999, -0.9, -0.1, 0.5, 0.9, 1.5, 1.999):
        approx = decays @ np.asarray(tail_weights(alpha, design, jnp.float64))
        w = exact_weights(alpha, N + 1)[design.window :].astype(float)
        assert np.max(np.abs(approx / w - 1)) < 1e-7, alpha


def test_scan_equals_full_memory_gl():
    # Measured <= 5e-11 (t^2) and <= 2e-12 (sin). Orders > 1 of a signal much larger
    # than its derivative lose digits to cancellation (t^2 at alpha = 1.9: ~1e-7, the
    # weight error times |f| / (T^alpha |D^alpha f|)), so they are not in this list.
    t = np.arange(N) * DT
    op = SumOfExponentials(ORDERS, N, N, 1, DT, jnp.float64)
    signals = np.stack([t**2, np.sin(3 * t) + 0.5 * t])
    batch = np.asarray(jax.jit(jax.vmap(lambda f: run(op, f)))(jnp.asarray(signals)))
    assert batch.shape == (2, N, len(ORDERS))
    at = np.unique(np.concatenate([np.arange(200), np.arange(0, N, 47), np.arange(N - 20, N)]))
    for f, values in zip(signals, batch):
        for i, alpha in enumerate(ORDERS):
            assert rel_err(values[at, i], exact_gl(f, alpha, DT, at)) < 1e-9, alpha


def test_block_interface_equals_blocked_gl():
    # the layout of flexjax._loop.simulate: a padded run of blocks, begin_block at each start
    n_samples, block = 1001, 100
    n_total = -(-n_samples // block) * block
    orders = [0.9, 0.1, -0.9, 0.2]
    f = jnp.asarray(np.cos(7 * np.arange(n_total) * DT) - np.arange(n_total) * DT)

    def blocked(op):
        def run_block(state, xs):
            kept, state = op.split_state(op.begin_block(state, xs[0][0]))
            state, values = jax.lax.scan(lambda s, x: op.step(s, x[2], x[0], x[1]), state, xs)
            return op.join_state(kept, state), values

        ks = jnp.arange(n_total).reshape(-1, block)
        offsets = jnp.tile(jnp.arange(block), (n_total // block, 1))
        values = jax.lax.scan(run_block, op.init(), (ks, offsets, f.reshape(-1, block)))[1]
        return values.reshape(n_total, -1)

    args = (orders, n_samples, n_total, block, DT, jnp.float64)

    @jax.jit
    def both():
        return blocked(SumOfExponentials(*args)), blocked(fj.GrunwaldLetnikov(*args))

    soe, gl = both()
    assert rel_err(soe[:n_samples], gl[:n_samples]) < 1e-11


@jax.jit
def values_at(alpha, dt, samples, at):
    n = samples.shape[0]
    return run(SumOfExponentials([alpha], n, n, 1, dt, jnp.float64), samples)[at, 0]


@pytest.mark.parametrize("alpha", [-0.9, 0.5, 0.9])
def test_closed_form_converges_at_order_one(alpha):
    # D^alpha t^2 = Gamma(3) / Gamma(3 - alpha) t^(2 - alpha) at t = 1; GL is first order in T.
    # One signal of 401 samples serves every step (t = 1 is sample n; later samples unused).
    errors = []
    for n in (100, 200, 400):
        dt = 1.0 / n
        t = np.arange(401) * dt
        value = float(values_at(alpha, dt, jnp.asarray(t**2), n))
        errors.append(abs(value - 2.0 / math.gamma(3.0 - alpha)))
    rates = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all((rates > 0.9) & (rates < 1.1)), rates


def exact_loss_and_gradient(alpha, f, dt):
    """loss = dt sum (D^a f)^2 + D^(1-a) f and d loss / d alpha, by the exact weight recursion."""
    n = f.size
    parts = []
    for order in (alpha, 1.0 - alpha):
        w, dw = np.ones(n), np.zeros(n)  # w_j and d w_j / d order
        for j in range(1, n):
            w[j] = w[j - 1] * (1 - (order + 1) / j)
            dw[j] = dw[j - 1] * (1 - (order + 1) / j) - w[j - 1] / j
        v = np.convolve(w, f)[:n] * dt ** (-order)
        dv = np.convolve(dw, f)[:n] * dt ** (-order) - np.log(dt) * v
        parts.append((v, dv))
    (v0, dv0), (v1, dv1) = parts
    return dt * np.sum(v0**2 + v1), dt * np.sum(2 * v0 * dv0 - dv1)


def test_gradient_in_order():
    n = 1001
    f = np.sin(5 * np.arange(n) * DT) + np.arange(n) * DT

    @jax.jit
    def loss(alpha):
        op = SumOfExponentials([alpha, 1.0 - alpha], n, n, 1, DT, jnp.float64)
        values = run(op, jnp.asarray(f))
        return jnp.sum(values[:, 0] ** 2 + values[:, 1]) * DT

    grad = jax.jit(jax.grad(loss))
    for alpha in (-1.0, -0.5, 0.0, 0.5, 0.9, 1.0):  # orders alpha and 1 - alpha: all of [-1, 2]
        g = float(grad(alpha))
        value, g_exact = exact_loss_and_gradient(alpha, f, DT)
        assert abs(float(loss(alpha)) - value) < 1e-9 * abs(value), alpha
        assert abs(g - g_exact) < 1e-9 * abs(g_exact), (alpha, g, g_exact)
        if -1.0 < alpha < 1.0:  # central differences need both orders inside [-1, 2]
            eps = 1e-5
            fd = (float(loss(alpha + eps)) - float(loss(alpha - eps))) / (2 * eps)
            assert abs(g - fd) < 1e-7 * abs(fd), (alpha, g, fd)


def test_vmap_over_orders_equals_loop():
    n = 501
    f = jnp.asarray(np.sin(11 * np.arange(n) * DT) + 1.0)

    def values(mu, lam):
        orders = [mu, 1.0 - mu, -lam, 2.0 - lam - mu]
        return run(SumOfExponentials(orders, n, n, 1, DT, jnp.float64), f)

    mus = jnp.array([0.3, 0.6, 0.9, 1.0])
    lams = jnp.array([1.0, 0.5, 0.9, 0.2])
    batched = jax.jit(jax.vmap(values))(mus, lams)
    single = jax.jit(values)
    for i in range(mus.size):
        np.testing.assert_allclose(batched[i], single(mus[i], lams[i]), rtol=1e-12, atol=1e-12)


def test_float32():
    n = 2001
    t = np.arange(n) * DT
    f = np.sin(3 * t) + 0.5 * t
    orders = [-0.9, -0.1, 0.5, 0.9]
    op = SumOfExponentials(orders, n, n, 1, DT, jnp.float32)
    values = jax.jit(lambda x: run(op, x))(jnp.asarray(f, jnp.float32))
    assert values.dtype == jnp.float32
    # float32 rounding of 2,000-term sums with cancellation (measured <= ~3e-5)
    for i, alpha in enumerate(orders):
        assert rel_err(values[:, i], exact_gl(f, alpha, DT)) < 2e-4, alpha


def test_rejects_what_it_cannot_do():
    with pytest.raises(ValueError, match="full memory"):
        SumOfExponentials([0.5], 500, 1000, 1, DT, jnp.float64)
    with pytest.raises(ValueError, match="allowed"):
        SumOfExponentials([0.5, -1.5], 1000, 1000, 1, DT, jnp.float64)
    with pytest.raises(ValueError, match="allowed"):
        SumOfExponentials([2.5], 1000, 1000, 1, DT, jnp.float64)
    with pytest.raises(ValueError, match="no option"):
        SumOfExponentials([0.5], 1000, 1000, 1, DT, jnp.float64, nodes=3)
    # padded to whole blocks: full memory of the real samples is accepted
    SumOfExponentials([0.5], 10_001, 10_100, 100, DT, jnp.float64)

    # traced orders out of range cannot raise: they give NaN
    def value(alpha):
        op = SumOfExponentials([alpha], 100, 100, 1, DT, jnp.float64)
        return run(op, jnp.ones(100))[-1, 0]

    assert np.isnan(float(jax.jit(value)(-1.5)))
    assert np.isfinite(float(jax.jit(value)(-1.0)))


@pytest.mark.parametrize("surface", ["pd_mu", "pi_lambda_d_mu"])
def test_soe_in_the_loop_matches_full_memory_gl(surface):
    # The target of the O(1) method: Table III metrics within 1e-6 relative of full-memory GL
    # (the operator itself is ~1e-10 accurate, so the loop should agree far better).
    params = fj.preset("paper")
    exact = fj.simulate(params, fj.Config(surface=surface), series=False).metrics
    fast = fj.simulate(params, fj.Config(surface=surface, fractional="soe"), series=False).metrics
    for name in ("e_p_deg", "e_f_N", "rmse", "rmsv_V", "f_steady_N", "u_max_V"):
        assert float(getattr(fast, name)) == pytest.approx(float(getattr(exact, name)), rel=1e-6)
