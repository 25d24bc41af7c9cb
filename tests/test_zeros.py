"""Terms known to vanish (g = 0, alpha = 0) are left out of the scan without changing results,
and kept whenever their parameter is traced."""

import jax
import numpy as np
import pytest

import flexjax as fj
from flexjax._loop.simulate import _run
from flexjax._plant.zeros import known_zeros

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


def test_the_objective_pins_the_zeros_of_its_scenarios():
    """tuning.Objective's compiled programs take the scenarios traced; it pins the zeros found
    in the concrete scenarios, so its population leaves the 13 cos per sample out, and gives
    J and the gradient of the full model to rounding. Scenarios with gravity keep the term."""
    import tuning as tu

    space = tu.Space.create()
    objective = tu.Objective(space, CONFIG.replace(fractional="soe"), fj.preset("paper"))
    z = np.asarray(space.from_params(fj.preset("paper")))
    Z = np.stack([z, z + 0.05])
    shared = objective.jitted.shared
    assert objective.jitted.zeros == ("g", "alpha")
    lean, full = (
        shared.population.lower(Z, objective.params, zeros=k) for k in [("g", "alpha"), ()]
    )
    assert "cosine" not in lean.as_text() and "cosine" in full.as_text()
    J_lean = np.asarray(shared.population(Z, objective.params, zeros=("g", "alpha"))[0])
    J_full = np.asarray(shared.population(Z, objective.params, zeros=())[0])
    np.testing.assert_allclose(J_lean, J_full, rtol=1e-12, atol=0)
    _, g_lean, _ = objective.jitted.value_and_grad(z)
    _, g_full, _ = shared.value_and_grad(z, objective.params, zeros=())
    np.testing.assert_allclose(np.asarray(g_lean), np.asarray(g_full), rtol=1e-9, atol=1e-12)
    heavy = fj.preset("paper")
    heavy = heavy.replace(plant=heavy.plant.replace(g=9.8), nominal=heavy.nominal.replace(g=9.8))
    assert objective.replace(params=heavy).jitted.zeros == ("alpha",)
    with pytest.raises(ValueError, match="allowed: names from"):
        fj.pin_zeros(heavy, ("gravity",))
