"""``flexjax.identify`` (the identification issue): its parts against closed forms (the
encoder-run weights, the covariance, LM on linear and Rosenbrock problems, the draws of
``sample``), its bad input refused before any simulation, and (slow tier) recovery of a
seeded arm from traces made by the independent NumPy reference, an unexcited parameter
reported as not identifiable."""

from __future__ import annotations

import math

import numpy as np
import pytest

import flexjax as fj
from flexjax._identify import fit as fit_module
from flexjax._identify import models
from flexjax._identify.free import free_parameters, start_z, values_of
from flexjax._identify.lm import levenberg_marquardt
from flexjax._identify.measurement import run_weights
from flexjax._identify.result import Identification, covariance_of


def test_run_weights_count_each_run_of_equal_readings_once():
    y = np.array([0.0, 0.0, 0.0, 1.0, 2.0, 2.0, 3.0])
    np.testing.assert_array_equal(run_weights(y), [1 / 3, 1 / 3, 1 / 3, 1, 1 / 2, 1 / 2, 1])
    assert run_weights(y).sum() == 4  # four distinct runs


def test_covariance_is_the_inverse_normal_matrix_and_inf_where_unexcited():
    rng = np.random.default_rng(0)
    J = rng.standard_normal((50, 3))
    np.testing.assert_allclose(covariance_of(J, 3), np.linalg.inv(J.T @ J), rtol=1e-10)
    J[:, 1] = 0.0
    cov = covariance_of(J, 3)
    assert np.all(np.isinf(cov[1])) and np.all(np.isinf(cov[:, 1]))
    keep = [0, 2]
    np.testing.assert_allclose(cov[np.ix_(keep, keep)],
                               np.linalg.inv(J[:, keep].T @ J[:, keep]), rtol=1e-10)  # fmt: skip
    J[:, 2] = 2.0 * J[:, 0]  # two columns in one direction: both unbounded
    cov = covariance_of(J, 3)
    assert np.all(np.isinf(np.diag(cov)))


def test_levenberg_marquardt_solves_linear_least_squares_exactly():
    rng = np.random.default_rng(1)
    A = rng.standard_normal((40, 4))
    y = rng.standard_normal(40)
    out = levenberg_marquardt(lambda z: (y - A @ z, A), np.zeros(4), max_step=np.inf)
    np.testing.assert_allclose(out.z, np.linalg.lstsq(A, y, rcond=None)[0], atol=1e-9)


def test_levenberg_marquardt_respects_bounds_and_minimises_rosenbrock():
    def rosenbrock(z):
        r = np.array([1.0 - z[0], 10.0 * (z[1] - z[0] ** 2)])
        J = np.array([[-1.0, 0.0], [-20.0 * z[0], 10.0]])  # d model / dz (r = y - m)
        return r, -J

    out = levenberg_marquardt(rosenbrock, np.array([-1.2, 1.0]), iterations=200)
    np.testing.assert_allclose(out.z, [1.0, 1.0], atol=1e-6)
    out = levenberg_marquardt(rosenbrock, np.array([-1.2, 1.0]), upper=np.array([0.5, 9.0]),
                              iterations=200)  # fmt: skip
    assert out.z[0] <= 0.5 + 1e-15
    assert out.z[0] == pytest.approx(0.5, abs=1e-6)  # the constrained minimum: z0 on its bound


def test_sample_draws_the_estimate_and_its_covariance():
    params = fj.preset("paper")
    free = free_parameters(["plant.J", "plant.v", "environment.theta_c"], params)
    z = start_z(free)
    cov = np.array([[0.01, 0.004, 0.0], [0.004, 0.02, 0.0], [0.0, 0.0, 1e-4]])
    result = Identification(
        params=params, config=fj.Config(), free=free, z=z, covariance=cov, estimates=(),
        correlation=cov, traces=(), validation=(), warnings=(), cost=0.0, stats={},
    )  # fmt: skip
    batch = result.sample(20_000, seed=3)
    draws = np.stack([np.log(batch.values["plant.J"]), np.log(batch.values["plant.v"]),
                      batch.values["environment.theta_c"] / free[2].scale], axis=1)  # fmt: skip
    assert np.all(batch.values["plant.J"] > 0)
    se = np.sqrt(np.diag(cov) / 20_000)
    assert np.all(np.abs(draws.mean(0) - z) < 5 * se)
    d = np.diag(cov)  # a sample covariance's standard error: sqrt((s_ii s_jj + s_ij^2) / n)
    spread = np.sqrt((np.outer(d, d) + cov**2) / 20_000)
    assert np.all(np.abs(np.cov(draws.T) - cov) < 5 * spread)
    with pytest.raises(ValueError, match="n = 0"):
        result.sample(0)


@pytest.fixture
def no_simulation(monkeypatch):
    def simulated(*args, **kwargs):
        raise AssertionError("a simulation started before the error")

    for name in ("closed_jacobian", "open_jacobian", "segments_jacobian", "closed_batch"):
        monkeypatch.setattr(models, name, simulated)
        if hasattr(fit_module, name):
            monkeypatch.setattr(fit_module, name, simulated)


def _trace(n=200, dt=1e-3, theta0=0.0):
    t = np.arange(n) * dt
    return fj.Trace(t=t, u=0.1 * np.sin(t), theta_l=theta0 + 0 * t, gamma_l=0 * t, name="log.csv")


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(free=["plant.Jx"]), "Jx"),
        (dict(free=["plant.J", "J"]), "twice"),
        (dict(free=["gains.k_s"]), "gains"),
        (dict(free=[]), "at least one"),
        (dict(noise={"theta": 1.0}), "unknown channel"),
        (dict(noise={"gamma_l": -1.0}), "finite number > 0"),
        (dict(noise={"gamma_l": math.inf}), "finite number > 0"),
        (dict(ranges={"plant.m": (1.0, 0.5)}), "plant.m"),
        (dict(ranges={"plant.Jx": (1.0, 2.0)}), "Jx"),
        (dict(scan_points=0), "scan_points"),
        (dict(starts=True), "starts"),
        (dict(params="paper"), "flexjax.Params"),
    ],
)
def test_bad_arguments_are_refused_before_any_simulation(kwargs, match, no_simulation):
    with pytest.raises(ValueError, match=match):
        fj.identify([fj.Experiment("open", _trace())], **kwargs)


def test_bad_traces_are_refused_before_any_simulation(no_simulation):
    with pytest.raises(ValueError, match=r"log\.csv: sample time 0\.002 s; allowed"):
        fj.identify([fj.Experiment("open", _trace(dt=2e-3))])
    with pytest.raises(ValueError, match=r"first sample \(t = 0\), column 'theta_l': 0\.3 rad"):
        fj.identify([fj.Experiment("closed", _trace(theta0=0.3))])
    short = fj.Config(history_length=500)
    with pytest.raises(ValueError, match="shorter than Config.history_length = 500"):
        fj.identify([fj.Experiment("closed", _trace())], config=short)
    with pytest.raises(ValueError, match="without its kind"):
        fj.identify([_trace()])
    with pytest.raises(ValueError, match="kind 'opened'"):
        fj.identify([("opened", _trace())])
    with pytest.raises(ValueError, match="traces = \\[\\]"):
        fj.identify([])
    with pytest.raises(ValueError, match=r"validate\[0\]"):
        fj.identify([fj.Experiment("open", _trace())], validate=[_trace()])


def test_the_fit_runs_full_memory_gl_as_soe_and_keeps_other_operators():
    assert fit_module.fitting_config(fj.Config()).fractional == "soe"
    kept = fj.Config(history_length=1000)
    assert fit_module.fitting_config(kept) == kept
    assert fit_module.fitting_config(fj.Config(fractional="oustaloup")).fractional == "oustaloup"


# -- the slow tier: whole fits ------------------------------------------------------------


@pytest.mark.slow
def test_recovers_a_seeded_arm_from_reference_traces():
    """The study's seed 3: plant 10-30 % from the preset, a random wall; its traces made by
    the NumPy reference (never by the code that fits). Accuracy as the issue's goal (2 %,
    xi and v_e 10 %), each error within 4 reported standard errors, the held-out fit >= 95 %."""
    from experiments.identify.truth import reference_traces, true_arm

    truth = true_arm(3)
    closed, opened, held_out = reference_traces(truth, 3)
    result = fj.identify([closed, opened], validate=[held_out])
    for e in result.estimates:
        group, field = e.name.split(".")
        true = float(getattr(getattr(truth, group), field))
        limit = 0.10 if e.name in ("plant.xi", "environment.v_e") else 0.02
        assert abs(e.estimate / true - 1.0) <= limit, e.name
        assert abs(e.estimate - true) <= 4.0 * e.std_error, e.name
    assert min(result.validation[0].fit_percent.values()) >= 95.0
    assert not any("not identifiable" in w for w in result.warnings)


@pytest.mark.slow
def test_the_wall_is_not_identifiable_from_the_free_arm():
    """An open-loop trace never reaches the wall: k_e and v_e have zero Jacobian columns and
    must be reported as not identifiable (unbounded intervals), the plant still fitted."""
    from experiments.identify.truth import reference_traces

    preset = fj.preset("paper")  # only J and v off the preset: the model can match the truth
    truth = preset.replace(plant=preset.plant.replace(J=1.2 * preset.plant.J,
                                                      v=0.85 * preset.plant.v))  # fmt: skip
    _, opened, _ = reference_traces(truth, 1, horizon=3.0)
    result = fj.identify([opened], free=["plant.J", "plant.v", "environment.k_e",
                                         "environment.v_e"])  # fmt: skip
    wall = [e for e in result.estimates if e.name.startswith("environment.")]
    assert all(not e.identifiable and e.ci95[1] == math.inf for e in wall)
    assert all(any(e.name in w and "not identifiable" in w for w in result.warnings)
               for e in wall)  # fmt: skip
    J = result.estimate("plant.J")
    assert J.identifiable and abs(J.estimate / float(truth.plant.J) - 1) < 0.02
    np.testing.assert_allclose(values_of(result.free, result.z)[0], J.estimate)
