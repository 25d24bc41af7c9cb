"""Gradients of the section-5 metrics w.r.t. the gains against finite differences, on the
smoothed model (moderate steps) and on the exact, piecewise-smooth model (tiny steps), and
forward against reverse mode.

Full 10 s runs (e_f needs t >= t_p = 4.5 s) with a 1000-sample GL history: the property does
not depend on the memory length and it makes each primal ~0.1 s instead of ~0.3 s."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import flexjax as fj

PARAMS = fj.preset("paper")
NAMES = ("mu", "S_p", "k_st", "L_free", "L_contact")
METRICS = ("e_p_deg", "e_f_N", "rmsv_V")
X0 = np.array([float(getattr(PARAMS.gains, n)) for n in NAMES])
# Shared with test_controller.py / test_jit.py: equal Configs share one compile.
EXACT = fj.Config(history_length=1000)
SMOOTH = fj.Config(
    history_length=1000,
    friction_width=0.5,  # rad/s motor side: well above RK4's stiffness limit (~0.1) at 1 ms
    contact_width=0.01,  # rad: 5 % of the 0.2 rad penetration that holds F_d = 20 N
    detection_width=0.02,  # N: as FINDINGS
    smooth_sat=True,
)
# float64 roundoff of one 10,000-step run, relative to the metric: measured ~1e-15 (the
# noise of the one-sided differences below at h = 1e-7); 1e-13 leaves 100x. It enters the
# finite differences as ROUNDOFF |J| / h.
ROUNDOFF = 1e-13


def primal(config, x) -> np.ndarray:
    """The metrics at gains x (plain floats: the same jit cache entry as the other files)."""
    gains = PARAMS.gains.replace(**{n: float(v) for n, v in zip(NAMES, x)})
    m = fj.simulate(PARAMS.replace(gains=gains), config, series=False).metrics
    return np.array([float(getattr(m, k)) for k in METRICS])


def cost(config):
    def f(x):
        gains = PARAMS.gains.replace(**{n: x[i] for i, n in enumerate(NAMES)})
        m = fj.simulate(PARAMS.replace(gains=gains), config, series=False).metrics
        return jnp.stack([getattr(m, k) for k in METRICS])

    return f


@pytest.fixture(scope="module")
def smooth_case():
    """jacfwd and central differences at relative step 1e-4 on the smoothed model."""
    ad = np.asarray(jax.jit(jax.jacfwd(cost(SMOOTH)))(jnp.asarray(X0)))
    j0 = primal(SMOOTH, X0)
    fd = np.empty_like(ad)
    steps = 1e-4 * X0
    for i, h in enumerate(steps):
        e = np.zeros_like(X0)
        e[i] = h
        fd[:, i] = (primal(SMOOTH, X0 + e) - primal(SMOOTH, X0 - e)) / (2 * h)
    return ad, fd, j0, steps


@pytest.fixture(scope="module")
def exact_case():
    """jacfwd, and four adjacent one-sided differences at relative step 1e-7, on the exact
    model."""
    ad = np.asarray(jax.jit(jax.jacfwd(cost(EXACT)))(jnp.asarray(X0)))
    j0 = primal(EXACT, X0)
    steps = 1e-7 * X0
    slopes = np.empty((4,) + ad.shape)
    for i, h in enumerate(steps):
        e = np.zeros_like(X0)
        e[i] = h
        values = [primal(EXACT, X0 + k * e) if k else j0 for k in (-2, -1, 0, 1, 2)]
        slopes[:, :, i] = np.diff(np.array(values), axis=0) / h
    return ad, slopes, j0, steps


@pytest.mark.parametrize("metric", range(len(METRICS)), ids=METRICS)
def test_smoothed_model_gradient_matches_central_differences(smooth_case, metric):
    """Smoothed friction, wall, contact test and sat(): the metrics are smooth, so central
    differences at a moderate step converge to the autodiff gradient as h^2. Measured
    |FD - AD| / |AD| <= 1.7e-7 at h = 1e-4 p (8.8e-6 at 1e-3 p: the 100x drop is the h^2 law);
    rtol 1e-5 leaves ~60x, and is 5 orders below the O(1) disagreement of the exact model at
    this step. Roundoff ROUNDOFF |J| / h is < 1e-9 here."""
    ad, fd, j0, steps = smooth_case
    assert np.all(np.isfinite(ad))
    tol = 1e-5 * np.abs(ad[metric]) + ROUNDOFF * j0[metric] / steps
    assert np.all(np.abs(fd[metric] - ad[metric]) <= tol), (NAMES, ad[metric], fd[metric])
    # with the smooth contact gate every gain touches every metric (no structural zero)
    assert np.all(ad[metric] != 0.0)


@pytest.mark.parametrize("metric", range(len(METRICS)), ids=METRICS)
def test_exact_model_gradient_matches_tiny_differences(exact_case, metric):
    """The exact model is piecewise smooth: stick-slip friction, wall and sat() switches make
    J jump (~2e-4 over 0.1 % in mu), and autodiff is the derivative of the local smooth
    piece. At h = 1e-7 p an interval rarely contains a switch; if one does, that one slope
    is wild, so 3 of the 4 adjacent slopes around p must agree. Tolerance: 1e-5 relative
    (one-sided truncation <= |J''| 1.5 h: measured <= 2e-6 at h = 1e-6 p, so <~ 6e-7 here) plus
    roundoff 2 ROUNDOFF |J| / h (the gradient of e_f w.r.t. L_free is only -7e-7: it rests on
    that floor). e_p ends at t_c = 3 s, before contact (3.001 s): its L_contact gradient is
    exactly 0 in both, a check of its own."""
    ad, slopes, j0, steps = exact_case
    assert np.all(np.isfinite(ad))
    tol = 1e-5 * np.abs(ad[metric]) + 2 * ROUNDOFF * j0[metric] / steps
    ok = np.abs(slopes[:, metric] - ad[metric]) <= tol  # (4 slopes, gains)
    assert np.all(ok.sum(axis=0) >= 3), (NAMES, ad[metric], slopes[:, metric])
    if METRICS[metric] == "e_p_deg":
        assert ad[metric][NAMES.index("L_contact")] == 0.0
        np.testing.assert_array_equal(slopes[:, metric, NAMES.index("L_contact")], 0.0)


@pytest.mark.slow
def test_forward_equals_reverse(exact_case):
    """jax.jacrev (jax.grad of each metric: one VJP per row, through the checkpointed scan)
    equals jax.jacfwd on the exact model. Both differentiate the same branch of every
    switch; they differ only in the order of float64 operations over 10,000 steps, measured
    <= 6e-14 absolute, ~1e-12 relative: rtol 1e-10 (atol 1e-16 for the exact zero of
    d e_p / d L_contact)."""
    fwd = exact_case[0]
    rev = np.asarray(jax.jit(jax.jacrev(cost(EXACT)))(jnp.asarray(X0)))
    np.testing.assert_allclose(rev, fwd, rtol=1e-10, atol=1e-16)


def test_grouped_checkpoints_change_neither_values_nor_gradients():
    """Checkpointing groups of blocks (Config.remat_groups) only changes what reverse mode
    stores: the same forward values bit for bit, the same gradient to rounding. 3.5 s of
    full-memory GL: 36 blocks, groups of 6 (the layout of a 10 s run, smaller); and 3.1 s:
    32 blocks, 5 groups of 6 plus 2 blocks outside any group."""
    for horizon in (3.5, 3.1):
        configs = [
            # the checkpoints are the fractional operator's: the paper integration's plant
            # (no event branch) compiles the reverse mode ~3x faster
            fj.Config(
                horizon=horizon,
                t_c=1.0,
                t_p=2.0,
                t_steady=3.0,
                remat_groups=groups,
                integration="paper",
            )  # fmt: skip
            for groups in (True, False)
        ]

        def cost(x, config):
            gains = PARAMS.gains.replace(mu=x[0], S_p=x[1])
            m = fj.simulate(PARAMS.replace(gains=gains), config, series=False).metrics
            return m.rmse + m.rmsv_V

        x = jnp.array([0.6, 5.0])
        values = [float(cost(x, c)) for c in configs]
        assert values[0] == values[1]
        grads = [np.asarray(jax.jit(jax.grad(cost), static_argnums=1)(x, c)) for c in configs]
        np.testing.assert_allclose(grads[0], grads[1], rtol=1e-12)
