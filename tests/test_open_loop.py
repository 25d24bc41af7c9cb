"""The open-loop plant (``flexjax.simulate_plant``, the identification issue, item 2): fed
the closed loop's own V it is the closed loop's plant trajectory to 1e-12; batched equals
one by one; its exact forward-mode derivatives match central differences; bad input is a
ValueError at the call."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import flexjax as fj
from flexjax._identify.synthetic import with_horizon

HORIZON = 4.0  # s: contact from 3.0 s, stick-slip before and after


@pytest.fixture(scope="module")
def closed():
    config = with_horizon(fj.Config(fractional="soe"), HORIZON)
    params = fj.preset("paper")
    return params, config, fj.simulate(params, config).series


def test_fed_the_closed_loops_voltage_it_is_the_closed_loops_plant(closed):
    params, config, s = closed
    assert np.any(np.asarray(s.friction) == 0) and np.any(np.asarray(s.F_e) > 0)
    out = fj.simulate_plant(params, np.asarray(s.V), config)
    p = out.series
    assert int(out.status) == 0
    for name in ("theta_l", "theta_t", "Gamma_l", "F_e"):
        a, b = np.asarray(getattr(p, name)), np.asarray(getattr(s, name))
        scale = max(1.0, float(np.max(np.abs(b))))
        assert np.max(np.abs(a - b)) <= 1e-12 * scale, name
    np.testing.assert_array_equal(np.asarray(p.friction), np.asarray(s.friction))


@pytest.mark.slow  # a batched program of its own (3 s)
def test_batch_equals_one_by_one(closed):
    params, config, s = closed
    V = np.asarray(s.V)[:800]
    batch = fj.grid(params, {"plant.J": [0.9 * 0.0013, 0.0013], "environment.k_e": [50.0]})
    out = fj.simulate_plant(batch.params, V, config).series
    for i in range(2):
        member = jax.tree.map(lambda x, i=i: x[i] if np.ndim(x) else x, batch.params)
        one = fj.simulate_plant(member, V, config).series
        np.testing.assert_allclose(np.asarray(out.theta_l[i]), np.asarray(one.theta_l),
                                   rtol=0, atol=1e-13)  # fmt: skip


@pytest.mark.slow  # a forward-mode program of its own (5 s)
def test_forward_derivative_matches_central_differences(closed):
    """d theta_l(t) / d J and d Gamma_l / d k_e at a sample in contact, away from events."""
    params, config, s = closed
    V = jnp.asarray(np.asarray(s.V)[:3300])

    def out(scale_J, scale_k):
        p = params.replace(
            plant=params.plant.replace(J=params.plant.J * scale_J),
            environment=params.environment.replace(k_e=params.environment.k_e * scale_k),
        )
        series = fj.simulate_plant(p, V, config).series
        return jnp.stack([series.theta_l[3250], series.Gamma_l[3250]])

    exact = np.asarray(jax.jacfwd(out, argnums=(0, 1))(1.0, 1.0))  # (2 args, 2 outputs)
    h = 1e-6
    for arg in range(2):
        plus = [1.0, 1.0]
        minus = [1.0, 1.0]
        plus[arg] += h
        minus[arg] -= h
        fd = (np.asarray(out(*plus)) - np.asarray(out(*minus))) / (2 * h)
        np.testing.assert_allclose(exact[arg], fd, rtol=1e-5, atol=1e-9)


@pytest.mark.parametrize(
    "voltage, match",
    [([1.0], "at least 2"), (np.zeros((3, 2)), "shape"), ([0.0, np.nan, 1.0], r"voltage\[1\]"),
     (["a", "b"], "dtype")],
)  # fmt: skip
def test_bad_voltage(voltage, match):
    with pytest.raises(ValueError, match=match):
        fj.simulate_plant(fj.preset("paper"), voltage)


@pytest.mark.parametrize("theta", [np.nan, "0", 1e9, True])
def test_bad_start_angle(theta):
    with pytest.raises(ValueError, match="theta_l0"):
        fj.simulate_plant(fj.preset("paper"), [0.0, 1.0], theta_l0=theta)
