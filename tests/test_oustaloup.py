"""The Oustaloup (CRONE) operator: frequency response, step response, limits, in the loop."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.special import gamma

import flexjax as fj
from flexjax._fractional.oustaloup import Oustaloup

W_B, W_H = 1e-3, 1e3


@pytest.mark.parametrize("alpha", [-0.9, -0.5, 0.1, 0.5, 0.9])
@pytest.mark.parametrize("order", [5, 7])
def test_frequency_response_matches_fractional_power_inside_the_band(alpha, order):
    # Two decades inside each edge; the Tustin filter at T = 1 ms up to w = 10 rad/s.
    # Oustaloup's ripple for N >= 5 is below 0.01 dB in magnitude (measured 0.0024-0.0069 dB)
    # and its phase error from the band edges ~0.5 deg: bounds 0.05 dB and 1 deg.
    omega = np.logspace(-1, 1, 101)
    exact = (1j * omega) ** alpha
    for dt in (None, 1e-3):
        got = np.asarray(fj.oustaloup_response(alpha, W_B, W_H, order, jnp.asarray(omega), dt))
        assert np.max(np.abs(20 * np.log10(np.abs(got) / np.abs(exact)))) < 0.05
        assert np.max(np.abs(np.angle(got / exact))) * 180 / np.pi < 1.0


def _drive(alpha, signal, dt, order=5, omega=(W_B, W_H)):
    op = Oustaloup([alpha], None, None, None, dt, jnp.float64, omega_b=omega[0],
                   omega_h=omega[1], order=order)  # fmt: skip

    def body(state, xs):
        k, f = xs
        return op.step(state, f, k, 0)

    _, values = jax.lax.scan(body, op.init(), (jnp.arange(signal.size), signal))
    return np.asarray(values[:, 0])


@pytest.mark.parametrize("alpha", [pytest.param(-0.5, marks=pytest.mark.slow), 0.5])
def test_step_response_against_closed_form_and_gl(alpha):
    # D^alpha of the unit step is t^-alpha / Gamma(1 - alpha); inside the band's time range
    # (0.1 s .. 10 s here: well within 1/w_h .. 1/w_b) the filter follows it to a few %.
    dt, n = 1e-3, 10_001
    t = np.arange(n) * dt
    step = jnp.ones(n)
    got = _drive(alpha, step, dt)
    exact = t[1:] ** (-alpha) / gamma(1 - alpha)
    window = (t[1:] >= 0.1) & (t[1:] <= 10.0)
    rel = np.abs(got[1:][window] - exact[window]) / np.abs(exact[window])
    assert np.max(rel) < 0.03
    gl = np.asarray(fj.gl_derivative(step, alpha, dt))
    assert np.max(np.abs(got[1:][window] - gl[1:][window]) / np.abs(gl[1:][window])) < 0.03


def test_order_zero_is_the_identity():
    signal = jnp.sin(jnp.linspace(0.0, 6.0, 500))
    np.testing.assert_allclose(_drive(0.0, signal, 1e-3), signal, rtol=0, atol=1e-13)


def test_orders_above_one_are_a_difference_of_the_shifted_filter():
    dt = 1e-3
    signal = jnp.sin(jnp.linspace(0.0, 3.0, 3000))
    high = _drive(1.2, signal, dt)
    base = _drive(0.2, signal, dt)
    expected = np.diff(np.concatenate([[0.0], base])) / dt
    np.testing.assert_allclose(high, expected, rtol=1e-10, atol=1e-10)


def test_differentiable_in_order_and_band():
    dt = 1e-3
    signal = jnp.linspace(0.0, 1.0, 400) ** 2

    def total(alpha, w_b, w_h):
        return jnp.sum(jnp.asarray(_drive_traced(alpha, signal, dt, w_b, w_h)))

    def _drive_traced(alpha, signal, dt, w_b, w_h):
        op = Oustaloup([alpha], None, None, None, dt, jnp.float64, omega_b=w_b, omega_h=w_h,
                       order=5)  # fmt: skip
        _, values = jax.lax.scan(
            lambda s, x: op.step(s, x[1], x[0], 0), op.init(), (jnp.arange(400), signal)
        )
        return values

    args = (0.6, 1e-3, 1e3)
    grads = jax.grad(total, argnums=(0, 1, 2))(*args)
    # relative steps: 1e-5 for the order; 1e-4 for the band, whose residues are products over
    # six decades and carry ~1e-12 relative roundoff that a smaller step would amplify
    # (measured: FD drifts by 5e-5 at a 1e-6 step, agrees to 7e-8 at 1e-4)
    for i, (g, rel_step) in enumerate(zip(grads, (1e-5, 1e-4, 1e-4))):
        h = rel_step * abs(args[i])
        up = list(args)
        down = list(args)
        up[i] += h
        down[i] -= h
        fd = (total(*up) - total(*down)) / (2 * h)
        # truncation error of central differences ~ (step)^2 ~ 1e-8 relative
        assert float(g) == pytest.approx(float(fd), rel=1e-6)


def test_closed_loop_with_oustaloup_regulates():
    params = fj.preset("paper")
    for surface in ("pd_mu",):  # PI^lambda D^mu: experiments/fidelity.py
        metrics = fj.simulate(params, fj.Config(surface=surface, fractional="oustaloup")).metrics
        assert abs(float(metrics.t_contact_s) - 3.0) <= 0.02
        assert abs(float(metrics.f_steady_N) - 20.0) <= 0.2
        assert int(metrics.status) == fj.OK


def test_band_validation():
    with pytest.raises(ValueError, match="omega_b"):
        fj.Band(omega_b=10.0, omega_h=1.0)
    with pytest.raises(ValueError, match="oustaloup_order"):
        fj.Config(fractional="oustaloup", oustaloup_order=0)
