"""Inner and outer loop against independent truths: PD^mu -> PD as mu -> 1, the observer
switch, the desired trajectory (51) and sat() of (35)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import flexjax as fj
from flexjax._control.sliding import saturation

PARAMS = fj.preset("paper")
METRICS = ("e_p_deg", "e_f_N", "rmsv_V")
# Shared with test_gradients.py / test_plant.py / test_jit.py: equal Configs share one compile.
EXACT = fj.Config(history_length=1000)
SMOOTH = fj.Config(
    history_length=1000,
    friction_width=0.5,
    contact_width=0.01,
    detection_width=0.02,
    smooth_sat=True,
)
PD_SERIES = fj.Config(surface="pd")
trajectory = jax.jit(fj.desired_trajectory)  # eager jnp.where chains compile op by op


def metrics(config, series=False, **gains):
    params = PARAMS.replace(gains=PARAMS.gains.replace(**gains)) if gains else PARAMS
    m = fj.simulate(params, config, series=series).metrics
    return np.array([float(getattr(m, name)) for name in METRICS])


# --------------------------------------------------------------------------- PD^mu -> PD


def test_pd_mu_tends_to_mu_one_linearly():
    """On the smoothed model (smooth in mu), |m(mu) - m(1)| shrinks monotonically as
    mu = 0.9, 0.99, 0.999, 0.9999 -> 1, and by 10x per decade at the end (first order in
    1 - mu: measured ratios 10.6, 10.0, 10.0; [8, 12.5] is a fitted order 0.9-1.1).

    Why not the exact model: its post-contact metrics branch on stick-slip switches (the stuck
    motor holding 20 N) and jump by ~1e-4 for mu changes of 1e-7 (see the exact-model test
    below). Note also that the scale of 'close to 1' is set by T: the GL tail weights of
    order mu sum to -(1 - mu) and are multiplied by T^-mu, so the memory term is
    ~(1 - mu)/T; at T = 1 ms mu = 0.999 is not yet in the linear regime for e_f."""
    one = metrics(SMOOTH, mu=1.0)
    gaps = np.array([np.abs(metrics(SMOOTH, mu=mu) - one) for mu in (0.9, 0.99, 0.999, 0.9999)])
    assert np.all(np.diff(gaps, axis=0) < 0), gaps
    ratio = gaps[-2] / gaps[-1]
    assert np.all((8.0 <= ratio) & (ratio <= 12.5)), ratio


def test_pd_mu_at_one_is_pd_up_to_first_order_in_T():
    """At mu = 1, D^1 e is the backward difference (e_k - e_{k-1})/T and D^0 e' = e' exactly,
    so PD^1 differs from PD only by sigma's S_d (BD(e) - e') = -S_d T e''/2 + O(T^2): the
    metric gap is O(T). Measured on the smoothed model at T and T/2: gap ratios 1.92, 2.00,
    1.90 (e_p, e_f, RMSV). Assert ratio in [1.7, 2.4] (fitted order 0.77-1.26) and the same
    sign, which excludes both a gap that does not vanish (ratio 1) and a spurious O(T^2)
    (ratio 4). At mu = 1 the weights beyond lag 1 are exactly 0, so the T/2 run may use a
    2-sample history with no change in value (test_fractional checks those weights)."""
    gap_1 = metrics(SMOOTH, mu=1.0) - metrics(SMOOTH.replace(surface="pd"))
    half = SMOOTH.replace(dt=5e-4)
    gap_2 = metrics(half.replace(history_length=2), mu=1.0) - metrics(half.replace(surface="pd"))
    ratio = gap_1 / gap_2
    assert np.all((1.7 <= ratio) & (ratio <= 2.4)), (gap_1, gap_2)
    # the gap is small against the metrics themselves (|gap| / m <= 1.5 % at T = 1 ms)
    assert np.all(np.abs(gap_1) <= 0.02 * metrics(SMOOTH, mu=1.0)), gap_1


def test_pd_mu_tends_to_pd_on_the_exact_model():
    """The exact model, mu = 0.9, 0.99, 0.999, 1 against PD: the free-motion error e_p (no
    stick-slip branching before contact) approaches PD's monotonically, ending at the
    O(T) backward-difference gap of mu = 1 (measured 3.1e-3, 1.6e-4, 1.3e-5, 1.8e-6 deg).
    The post-contact metrics e_f and RMSV are not monotone here (the mu = 0.9 -> 0.99 step
    increases the RMSV gap, 2.67e-3 -> 2.77e-3 V: stick-slip branching and the (1 - mu)/T
    memory scale), so only e_p is asserted."""
    pd = metrics(PD_SERIES, series=True)[0]  # PD has no history: its length is irrelevant
    gaps = [abs(metrics(EXACT, mu=mu)[0] - pd) for mu in (0.9, 0.99, 0.999, 1.0)]
    assert np.all(np.diff(gaps) < 0), gaps
    # PD's e_p itself is 0.246 deg: the last gap is 1e-5 of it, an O(T) effect, not O(1)
    assert gaps[-1] < 1e-4 * pd, gaps


# --------------------------------------------------------------------------- observer


def test_observer_off_gives_zero_disturbance_estimate():
    """observer=False is the conventional SMC (u_n = 0): delta_hat is exactly 0 at every
    sample, and the observer gains L_free, L_contact then cannot change anything (bitwise).
    With the observer on (same surface), delta_hat is not zero, so the first check bites."""
    off = PD_SERIES.replace(observer=False)
    run = fj.simulate(PARAMS, off, series=True)
    np.testing.assert_array_equal(np.asarray(run.series.delta_hat), 0.0)
    other = PARAMS.replace(gains=PARAMS.gains.replace(L_free=50.0, L_contact=3.0))
    run_other = fj.simulate(other, off, series=True)
    for a, b in zip(run.metrics, run_other.metrics):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    on = fj.simulate(PARAMS, PD_SERIES, series=True)
    assert np.max(np.abs(np.asarray(on.series.delta_hat))) > 1e-3


# --------------------------------------------------------------------------- trajectory (51)

# (51) in degrees, by hand: 5 t^2 | 10 t - 5 | 10 (4 t - t^2 / 2) - 50 | 30
KNOWN = [
    # t, theta_d (deg), rate (deg/s), accel (deg/s^2)
    (0.5, 1.25, 5.0, 10.0),
    (2.0, 15.0, 10.0, 0.0),
    (3.5, 28.75, 5.0, -10.0),
    (5.0, 30.0, 0.0, 0.0),
]


@pytest.mark.parametrize("t,angle,rate,accel", KNOWN)
def test_desired_trajectory_known_points(t, angle, rate, accel):
    """Values of (51) computed by hand, converted with math.radians; rtol 1e-14 is a few
    ulps (one rounding in the polynomial and one in the degree conversion)."""
    got = [float(x) for x in trajectory(jnp.asarray(t))]
    want = [math.radians(angle), math.radians(rate), math.radians(accel)]
    np.testing.assert_allclose(got, want, rtol=1e-14, atol=0)


def test_desired_trajectory_is_continuous_and_differentiable():
    """theta_d and its rate are continuous at the breakpoints 1, 3, 4 s ((51) is C^1), and the
    returned rate (accel) matches central differences of the angle (rate) inside every
    segment. Each piece is at most quadratic, so central differences are exact up to
    roundoff: eps |theta| / h ~ 2.2e-16 * 0.53 / 1e-5 ~ 1.2e-11; atol 1e-9."""
    for t0 in (1.0, 3.0, 4.0):
        left = np.array([float(x) for x in trajectory(jnp.asarray(t0 - 1e-9))])
        right = np.array([float(x) for x in trajectory(jnp.asarray(t0))])
        np.testing.assert_allclose(left[:2], right[:2], rtol=0, atol=1e-8)  # C^1
    h = 1e-5
    t = np.r_[np.linspace(0.05, 0.95, 7), np.linspace(1.05, 2.95, 7)]
    t = jnp.asarray(np.r_[t, np.linspace(3.05, 3.95, 7), np.linspace(4.05, 9.95, 7)])
    angle, rate, accel = trajectory(t)
    up, down = trajectory(t + h), trajectory(t - h)
    np.testing.assert_allclose(rate, (up[0] - down[0]) / (2 * h), rtol=0, atol=1e-9)
    np.testing.assert_allclose(accel, (up[1] - down[1]) / (2 * h), rtol=0, atol=1e-9)
    # and autodiff through the piecewise angle gives the returned rate
    ad_rate = jax.jit(jax.vmap(jax.grad(lambda s: fj.desired_trajectory(s)[0])))(t)
    np.testing.assert_allclose(ad_rate, rate, rtol=1e-14, atol=1e-16)


# --------------------------------------------------------------------------- sat() of (35)


def test_sat_is_sign_outside_the_boundary_layer():
    """sat(sigma) = sign(sigma) exactly for |sigma| >= phi, sigma/phi inside; the smooth
    variant tanh(sigma/phi) is within 2 exp(-2|sigma|/phi) of sign outside (|1 - tanh x| <=
    2 e^-2x, up to tanh's own rounding) and odd."""
    phi = 0.1
    outside = jnp.asarray([-5.0, -1.0, -0.1, 0.1, 0.3, 7.0])
    inside = jnp.asarray([-0.0999, -0.05, 0.0, 0.02, 0.0999])
    np.testing.assert_array_equal(saturation(outside, phi), np.sign(outside))
    np.testing.assert_allclose(saturation(inside, phi), inside / phi, rtol=1e-15, atol=0)
    smooth = np.asarray(saturation(outside, phi, smooth=True))
    # + 4.4e-16: two ulps of 1, the rounding of tanh near +-1 (at x = 10 the bound is tight)
    bound = 2.0 * np.exp(-2.0 * np.abs(np.asarray(outside)) / phi) + 4.4e-16
    assert np.all(np.abs(smooth - np.sign(outside)) <= bound)
    np.testing.assert_array_equal(smooth, -np.asarray(saturation(-outside, phi, smooth=True)))
