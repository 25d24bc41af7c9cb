"""Scheduled gains (flexjax.Schedule): limit cases, the NumPy reference with per-sample
gains, batches against single runs, gradients against finite differences, and errors."""

import json

import jax
import numpy as np
import pytest
from helpers import HYBRID_TOL, params_to_dict, rel_err

import flexjax as fj
from experiments.reference import simulate_reference

SHORT = {"horizon": 2.0, "t_c": 1.0, "t_p": 1.5, "t_steady": 1.8}
N_STEPS = 2000
TOL = 1e-9  # two float64 implementations of the same loop (as tests/test_reference.py)
SERIES = ("theta_l", "theta_t", "F_e", "u", "sigma", "delta_hat")


def _metrics_equal(a, b, tol):
    for name in ("rmse", "rmsv_V", "e_p_deg", "e_f_N"):
        assert rel_err(getattr(a, name), getattr(b, name)) <= tol, name


@pytest.mark.parametrize("fractional", ["gl", "soe"])
@pytest.mark.parametrize("surface", ["pd_mu", "pi_lambda_d_mu"])
def test_constant_schedule_is_the_constant_gains(surface, fractional):
    """K equal knots (over time or by contact) give the run of the plain Gains: the blend of
    K equal operators is the operator (sum of weights 1)."""
    base = fj.preset("paper")
    config = fj.Config(surface=surface, fractional=fractional, **SHORT)
    plain = fj.simulate(base, config, series=False).metrics
    timed = fj.Schedule.constant(base.gains, times=(0.0, 0.7, 2.0))
    contact = fj.Schedule.by_contact(base.gains, base.gains)
    for gains in (timed, contact):
        got = fj.simulate(base.replace(gains=gains), config, series=False).metrics
        _metrics_equal(got, plain, 1e-12)


def test_contact_schedule_of_L_is_L_free_and_L_contact():
    """A contact schedule that changes only dp/dsigma is the loop's own L_free / L_contact."""
    base = fj.preset("paper")
    config = fj.Config(**SHORT)
    split = base.replace(gains=base.gains.replace(L_free=10.0, L_contact=40.0))
    both = (base.gains.replace(L_free=10.0, L_contact=10.0), base.gains.replace(L_free=40.0))
    both = (both[0], both[1].replace(L_contact=40.0))
    scheduled = base.replace(gains=fj.Schedule.by_contact(*both))
    want = fj.simulate(split, config).series
    got = fj.simulate(scheduled, config).series
    for name in SERIES:
        assert rel_err(getattr(got, name), getattr(want, name)) <= 1e-12, name


def test_hat_weights_are_the_piecewise_linear_interpolation():
    """w_i(t) >= 0, sum 1, w_i(t_j) = delta_ij, linear between knots, clamped outside."""
    s = fj.Schedule.over_time((0.5, 1.0, 2.5))
    t = np.array([0.0, 0.5, 0.75, 1.0, 1.75, 2.5, 4.0])
    w = np.asarray(s.time_weights(t))
    want = np.array(
        [[1, 0, 0], [1, 0, 0], [0.5, 0.5, 0], [0, 1, 0], [0, 0.5, 0.5], [0, 0, 1], [0, 0, 1]]
    )
    np.testing.assert_allclose(w, want, atol=1e-15)


@pytest.mark.parametrize("surface", ["pd_mu", "pi_lambda_d_mu"])
def test_time_schedule_matches_the_reference(surface):
    """Gains and orders scheduled over time: flexjax (GL, full memory) against the plain
    Python loop of experiments/reference/ with its own interpolation and blended GL sums."""
    times = (0.0, 0.6, 1.3, 2.0)
    knots = {
        "S_p": [5.0, 9.0, 3.0, 6.0],
        "k_st": [0.5, 0.2, 0.9, 0.4],
        "L_contact": [10.0, 30.0, 5.0, 12.0],
        "mu": [0.9, 0.6, 0.8, 0.5],
    }
    if surface == "pi_lambda_d_mu":
        knots["lam"] = [0.9, 0.7, 0.95, 0.8]
    base = fj.preset("paper")
    params = base.replace(gains=fj.Schedule.over_time(times, base.gains, **knots))
    got = fj.simulate(params, fj.Config(surface=surface, **SHORT)).series
    ref = simulate_reference(
        params_to_dict(base), surface, n_steps=N_STEPS, schedule=(times, knots)
    )
    for name in SERIES:
        assert rel_err(getattr(got, name), ref[name]) <= HYBRID_TOL, name
    # and the schedule changes the run (the test would not see a schedule ignored otherwise)
    plain = fj.simulate(base, fj.Config(surface=surface, **SHORT)).series
    assert rel_err(plain.u, ref["u"]) > 1e-3


def test_batch_of_schedules_equals_single_runs():
    """(n, K) knots are a batch of n schedules: simulate_batch and simulate_vmap give each
    single run."""
    base = fj.preset("paper")
    config = fj.Config(fractional="soe", **SHORT)
    sp = np.array([[5.0, 6.0, 7.0], [4.0, 8.0, 5.0], [6.0, 6.0, 2.0]])
    mu = np.array([0.9, 0.7, 0.5])  # shared by the batch
    one = fj.Schedule.over_time((0.0, 1.0, 2.0), base.gains, S_p=sp[0], mu=mu)
    batch = base.replace(gains=one.replace(S_p=sp))
    assert fj.batch_axes(batch)[2] == 3
    for result in (fj.simulate_batch(batch, config), fj.simulate_vmap(batch, config)):
        for i in range(3):
            single = base.replace(gains=one.replace(S_p=sp[i]))
            want = fj.simulate(single, config, series=False).metrics
            assert rel_err(result.metrics.rmse[i], want.rmse) <= 1e-12
            assert rel_err(result.metrics.rmsv_V[i], want.rmsv_V) <= 1e-12


def test_gradient_of_knots_matches_finite_differences():
    """dJ/d(knots) through the scan, on the smoothed model, against central differences."""
    base = fj.preset("paper")
    config = fj.Config(
        fractional="soe",
        friction_width=0.5,
        contact_width=1e-3,
        detection_width=0.02,
        smooth_sat=True,
        **SHORT,
    )
    start = fj.Schedule.over_time((0.0, 1.0, 2.0), base.gains, S_p=[5.0, 6.0, 4.0])

    def cost(knots):
        m = fj.simulate(base.replace(gains=start.replace(S_p=knots, mu=knots / 10.0)), config)
        return m.metrics.rmse + m.metrics.rmsv_V

    x = np.array([5.0, 6.0, 4.0])
    grad = np.asarray(jax.jit(jax.grad(cost))(x))
    h = 1e-4
    fd = [
        (cost(x + h * e) - cost(x - h * e)) / (2 * h) for e in np.eye(3)
    ]  # mu = S_p / 10 keeps mu in (0, 1)
    np.testing.assert_allclose(grad, np.asarray(fd), rtol=1e-5)


def test_schedule_round_trips_through_json(tmp_path):
    base = fj.preset("paper")
    s = fj.Schedule.uniform(4, gains=base.gains, S_p=[5.0, 6.0, 7.0, 8.0])
    path = tmp_path / "p.json"
    path.write_text(json.dumps({"params": fj.params_to_dict(base.replace(gains=s))}))
    params, _ = fj.load_json(str(path))
    assert params.gains.times == s.times and params.gains.by == "time"
    for name in fj.Schedule.field_names:
        np.testing.assert_array_equal(getattr(params.gains, name), getattr(s, name))


def test_lyapunov_check_covers_every_knot():
    s = fj.Schedule.over_time((0.0, 5.0), k_s=[1.0, 0.4])
    with pytest.raises(ValueError, match=r"Gains.k_s = 0.4 violates"):
        fj.check_lyapunov(s)
    fj.check_lyapunov(fj.Schedule.over_time((0.0, 5.0), k_s=[1.0, 0.6]))


@pytest.mark.parametrize(
    "build,match",
    [
        (lambda: fj.Schedule.over_time((0.0, 1.0), S_p=[1.0, 2.0, 3.0]), r"S_p has 3 knots"),
        (lambda: fj.Schedule.over_time((1.0, 0.5)), r"strictly increasing"),
        (lambda: fj.Schedule.over_time((0.0, 1.0), k_s=[1.0, -2.0]), r"k_s = -2.0 \(knot 1\)"),
        (lambda: fj.Schedule.over_time((0.0,), S_p=np.ones((2, 3, 1))), r"shape \(2, 3, 1\)"),
        (lambda: fj.Schedule(by="speed"), r"Schedule.by = 'speed'"),
        (lambda: fj.Schedule.uniform(0), r"n_knots = 0"),
    ],
)
def test_bad_schedules_are_refused_at_construction(build, match):
    with pytest.raises(ValueError, match=match):
        build()


def test_shapes_name_knots_and_scenarios():
    base = fj.preset("paper")
    s = fj.Schedule.over_time((0.0, 1.0), S_p=[5.0, 6.0])
    batched = base.replace(gains=s.replace(S_p=np.ones((3, 2))))
    with pytest.raises(ValueError, match=r"Params.gains.S_p has shape \(3, 2\).*knots of shape"):
        fj.simulate(batched)
    with pytest.raises(ValueError, match=r"no batched parameter"):
        fj.simulate_vmap(base.replace(gains=s))


def test_batch_size_tells_one_scenario_from_a_batch():
    base = fj.preset("paper")
    s = fj.Schedule.over_time((0.0, 1.0), S_p=[5.0, 6.0])
    assert fj.batch_size(base) is None
    assert fj.batch_size(base.replace(gains=s)) is None  # (K,) knots: one scenario
    assert fj.batch_size(base.replace(gains=s.replace(S_p=np.ones((3, 2))))) == 3
    assert fj.batch_size(base.replace(plant=base.plant.replace(m=[0.1, 0.2]))) == 2
