"""The extension points: the code of docs/extending.md (a toy surface and a toy operator) runs,
registers, simulates and agrees with independent results; the registries check what they take."""

import re
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import HYBRID_TOL, params_to_dict, rel_err

import flexjax as fj
from experiments.reference import simulate_reference

PAGE = Path(__file__).resolve().parents[1] / "docs" / "extending.md"
SHORT = {"horizon": 2.0, "t_c": 1.0, "t_p": 1.5, "t_steady": 1.8}
N_STEPS = 2000  # 2 s at T = 1 ms
# Different float64 implementations of the same loop (summation order): as in
# tests/test_reference.py, 1e-9 leaves room for roundoff, not for a modelling difference.
TOL = 1e-9
SERIES = ("theta_l", "theta_t", "F_e", "u", "sigma", "delta_hat")


def _run_page() -> dict:
    """Execute the page's Python blocks in order, once (they register names)."""
    namespace: dict = {}
    for block in re.findall(r"```python\n(.*?)```", PAGE.read_text(), flags=re.S):
        exec(compile(block, str(PAGE), "exec"), namespace)
    return namespace


PAGE_NAMESPACE = _run_page()


def _paper(mu=None) -> fj.Params:
    params = fj.preset("paper")
    return params if mu is None else params.replace(gains=params.gains.replace(mu=mu))


def test_page_registers_a_surface_and_an_operator():
    surface = fj.get_surface("pd_half")
    assert isinstance(surface, PAGE_NAMESPACE["HalfOrderPD"])
    assert (surface.label, surface.tex) == ("PD^1/2", r"PD$^{1/2}$")
    assert surface.error_orders == surface.rate_orders == ("half",)
    assert "pd_half" in fj.surface_names() and "pd_half" not in fj.SURFACES
    assert fj.get_operator("ring_gl") is PAGE_NAMESPACE["RingGrunwaldLetnikov"]
    assert fj.Config(surface="pd_half", fractional="ring_gl", **SHORT).surface == "pd_half"
    for name in ("half", "ring"):
        assert int(PAGE_NAMESPACE[name].metrics.status) == fj.OK, name


def test_toy_surface_is_pd_mu_at_one_half():
    """PD^1/2 == PD^mu with Gains.mu = 0.5, in flexjax and in the NumPy reference."""
    half = PAGE_NAMESPACE["half"].series
    pd_mu = fj.simulate(_paper(mu=0.5), fj.Config(surface="pd_mu", **SHORT)).series
    ref = simulate_reference(params_to_dict(_paper(mu=0.5)), "pd_mu", n_steps=N_STEPS)
    for name in SERIES:
        # the same operations on the same values; only XLA's constant folding of the fixed
        # order 1/2 (a traced Gains.mu in PD^mu) may move the last bits
        assert rel_err(getattr(half, name), getattr(pd_mu, name)) <= 1e-12, name
        assert rel_err(getattr(half, name), ref[name]) <= HYBRID_TOL, name


@pytest.mark.parametrize("surface,history", [("pi_lambda_d_mu", None), ("pd_mu", 500)])
def test_toy_operator_equals_gl_and_the_reference(surface, history):
    """The ring-buffer GL of the page gives the GL sums: the same loop as fractional="gl"
    and as the NumPy reference, with full and with short memory."""
    config = fj.Config(surface=surface, fractional="ring_gl", history_length=history, **SHORT)
    if surface == "pi_lambda_d_mu" and history is None:
        ring = PAGE_NAMESPACE["ring"].series  # the page's run (same configuration)
    else:
        ring = fj.simulate(_paper(), config).series
    gl = fj.simulate(_paper(), config.replace(fractional="gl")).series
    ref = simulate_reference(
        params_to_dict(_paper()), surface, n_steps=N_STEPS, history_length=history
    )
    for name in SERIES:
        assert rel_err(getattr(ring, name), getattr(gl, name)) <= TOL, name
        assert rel_err(getattr(ring, name), ref[name]) <= HYBRID_TOL, name


@pytest.mark.slow
def test_toy_operator_is_differentiable():
    """Gradients flow through a registered operator as through a built-in one."""

    def rmse(S_p, fractional):
        params = _paper()
        params = params.replace(gains=params.gains.replace(S_p=S_p))
        config = fj.Config(surface="pd_mu", fractional=fractional, **SHORT)
        return fj.simulate(params, config, series=False).metrics.rmse

    S_p = jnp.asarray(float(_paper().gains.S_p))
    grad = jax.jit(jax.grad(rmse), static_argnums=1)  # one program each, not two
    ring, gl = (float(grad(S_p, f)) for f in ("ring_gl", "gl"))
    assert np.isfinite(ring) and ring != 0.0
    assert ring == pytest.approx(gl, rel=1e-6)  # tolerance: roundoff through 2,000 steps


def test_built_ins():
    assert fj.SURFACES == ("pd", "pid", "pd_mu", "pi_lambda_d_mu")
    labels = {name: fj.get_surface(name).label for name in fj.SURFACES}
    assert labels == {
        "pd": "PD",
        "pid": "PID",
        "pd_mu": "PD^mu",
        "pi_lambda_d_mu": "PI^lambda D^mu",
    }
    assert fj.get_surface("pi_lambda_d_mu").tex == r"PI$^{\lambda}$D$^{\mu}$"
    orders = {name: fj.get_surface(name).error_orders for name in fj.SURFACES}
    assert orders["pi_lambda_d_mu"] == ("mu", "minus_lam", "two_minus_lam_mu")
    assert fj.get_surface("pd_mu").rate_orders == ("one_minus_mu",)
    assert fj.get_operator("gl") is fj.GrunwaldLetnikov  # the operator the loop uses
    assert fj.get_operator("soe") is fj.SumOfExponentials
    assert fj.get_operator("oustaloup") is fj.Oustaloup
    assert fj.operator_names()[:3] == ("gl", "soe", "oustaloup")
    for name in fj.operator_names():
        assert issubclass(fj.get_operator(name), fj.FractionalOperator)


def test_registries_refuse_what_they_cannot_take():
    with pytest.raises(ValueError, match="'nope'.*allowed: one of \\['pd', 'pid'"):
        fj.get_surface("nope")
    with pytest.raises(ValueError, match="Config.surface = 'nope'.*pd_half"):
        fj.Config(surface="nope")
    with pytest.raises(ValueError, match="Config.fractional = 'nope'.*ring_gl"):
        fj.Config(fractional="nope")
    with pytest.raises(ValueError, match="unknown fractional operator 'nope'"):
        fj.get_operator("nope")
    with pytest.raises(ValueError, match="already registered"):
        fj.register_surface(PAGE_NAMESPACE["HalfOrderPD"]())  # another object, same name
    fj.register_surface(fj.get_surface("pd_half"))  # the same object again: fine
    with pytest.raises(ValueError, match="already registered"):
        fj.register_operator("gl", PAGE_NAMESPACE["RingGrunwaldLetnikov"])
    with pytest.raises(ValueError, match="flexjax.Surface"):
        fj.register_surface("pd")
    with pytest.raises(ValueError, match="FractionalOperator"):
        fj.register_operator("plain", object)

    class Unnamed(PAGE_NAMESPACE["HalfOrderPD"]):
        name = "not a name"

    with pytest.raises(ValueError, match="identifier"):
        fj.register_surface(Unnamed())

    class Repeated(PAGE_NAMESPACE["HalfOrderPD"]):
        name, error_orders = "repeated", ("half", "half")

    with pytest.raises(ValueError, match="repeats"):
        fj.register_surface(Repeated())
    assert "repeated" not in fj.surface_names()
