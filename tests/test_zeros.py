"""Terms known to vanish (g = 0, alpha = 0) are left out of the scan without changing results,
and kept whenever their parameter is traced."""

import jax
import numpy as np
import pytest

import flexjax as fj
from flexjax._simulate import _run
from flexjax._zeros import known_zeros

CONFIG = fj.Config(surface="pd_mu", horizon=4.0, t_c=3.0, t_p=3.5, t_steady=3.8)


def test_known_zeros_of_the_preset_and_with_gravity():
    params = fj.preset("paper")
    assert known_zeros(params) == ("g", "alpha")
    heavy = params.replace(plant=params.plant.replace(g=9.8))
    assert known_zeros(heavy) == ("alpha",)  # the true plant has gravity: its term stays
    tilted = params.replace(nominal=params.nominal.replace(alpha=0.5))
    assert known_zeros(tilted) == ("g",)


def test_traced_parameters_keep_every_term():
    seen = []

    def probe(g):
        params = fj.preset("paper")
        seen.append(known_zeros(params.replace(plant=params.plant.replace(g=g))))
        return g

    jax.jit(probe)(0.0)
    assert seen == [("alpha",)]


@pytest.mark.parametrize("surface", ["pd", "pi_lambda_d_mu"])
def test_leaving_zero_terms_out_changes_nothing_but_rounding(surface):
    params = fj.preset("paper")
    config = CONFIG.replace(surface=surface)
    run = jax.jit(_run, static_argnames=("config", "series", "zeros"))
    full = run(params, config, True, ())
    lean = run(params, config, True, ("g", "alpha"))
    for name, a, b in zip(fj.Metrics._fields, full.metrics, lean.metrics):
        # the same arithmetic less exact zeros and factors cos(0) = 1: equal to rounding
        np.testing.assert_allclose(np.asarray(b), np.asarray(a), rtol=1e-12, atol=0, err_msg=name)
    np.testing.assert_array_equal(np.asarray(full.series.contact), np.asarray(lean.series.contact))


def test_gradient_in_g_at_zero_is_that_of_the_full_model():
    """Under jax.grad the traced g keeps its term: d rmse / d g at g = 0 is not zero and
    matches a one-sided difference (g >= 0) of the smoothed model, which is smooth in g."""
    params = fj.preset("paper")
    config = CONFIG.replace(
        surface="pd", friction_width=0.5, contact_width=1e-3, detection_width=0.02, smooth_sat=True
    )

    def rmse(g):
        plant = params.plant.replace(g=g)
        return fj.simulate(params.replace(plant=plant), config, series=False).metrics.rmse

    grad = float(jax.grad(rmse)(0.0))
    h = 1e-5
    one_sided = (float(rmse(h)) - float(rmse(0.0))) / h  # error O(h), far below 1 %
    assert grad != 0.0
    assert grad == pytest.approx(one_sided, rel=1e-2)
