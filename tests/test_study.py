"""The gradient-using search methods, the measured cost model, the scheduled space and the
tuning study: ablations equal their baselines bit for bit, line points lie on the descent
line, budgets hold, resume is exact, and the study CLI writes its schema."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import flexjax as fj
import tuning as tu

ROOT = Path(__file__).resolve().parents[1]
SHORT = dict(horizon=1.0, t_c=0.5, t_p=0.7, t_steady=0.9)


@pytest.fixture(scope="module")
def short():
    """The exact model (full memory, SOE) on a 1 s run with the wall at 1 deg."""
    base = fj.preset("paper")
    base = base.replace(environment=base.environment.replace(theta_c=math.radians(1.0)))
    space = tu.Space.create()
    objective = tu.Objective(space, fj.Config(fractional="soe", **SHORT), base)
    return objective, space.from_params(fj.preset("paper"))


def _same(a, b):
    assert a.z.tobytes() == b.z.tobytes() and a.J == b.J and a.n_sims == b.n_sims
    strip = [{k: v for k, v in r.items() if k != "wall_s"} for r in a.history]
    assert strip == [{k: v for k, v in r.items() if k != "wall_s"} for r in b.history]


def test_ablations_are_the_baselines_bit_for_bit(short):
    """use_gradient=False: GuidedSearch is RandomSearch, GradientCMAES is CMA-ES (the same
    seed, the same populations, the same result)."""
    objective, z0 = short
    for seed in (0, 3):
        a = tu.search(objective, z0, 96, tu.GuidedSearch(use_gradient=False, seed=seed),
                      progress=False)  # fmt: skip
        _same(a, tu.search(objective, z0, 96, tu.RandomSearch(seed=seed), progress=False))
        b = tu.search(objective, z0, 96, tu.GradientCMAES(use_gradient=False, seed=seed),
                      progress=False)  # fmt: skip
        _same(b, tu.search(objective, z0, 96, tu.CMAES(seed=seed), progress=False))


@pytest.mark.parametrize("method", [tu.GuidedSearch(), tu.GradientCMAES()])
def test_gradient_methods_charge_gradients_and_keep_the_budget(short, method):
    objective, z0 = short
    budget = 200
    result = tu.search(objective, z0, budget, method, progress=False)
    grad = tu.gradient_sims(objective.mode, 1, z0.size)
    populations = len(result.history)
    assert result.n_sims <= budget
    # every population costs popsize sims; the rest are gradients, at least one (the start)
    extra = result.n_sims - populations * method.popsize
    assert extra >= grad and extra % grad == 0
    assert result.J <= objective.jitted.value(z0)[0] + 1e-15  # never worse than the start


def test_line_points_lie_on_the_descent_line(short):
    """The injected / line members are z_b - eta 2^(j - n/2) d with d = g / |g| per coordinate
    on the first gradient (the running mean of g^2 is g^2 itself)."""
    objective, z0 = short
    for method in (tu.GuidedSearch(seed=1), tu.GradientCMAES(seed=1)):
        state = method.init(z0)
        state, value = method.prepare(state, objective, z0)
        _, g, _ = objective.jitted.value_and_grad(z0)
        direction = state.line.direction
        np.testing.assert_allclose(direction, np.sign(np.asarray(g)), rtol=1e-9)
        assert value == pytest.approx(float(objective.jitted.value(z0)[0]), rel=1e-12)
        Z = method.ask(state, z0, first=True)
        n = method.n_line
        scales = 2.0 ** (np.arange(n) - n // 2)
        line = z0 - method.eta * scales[:, None] * direction[None, :]
        rows = Z[-n:] if isinstance(method, tu.GuidedSearch) else Z[:n]
        np.testing.assert_allclose(rows, line, rtol=0, atol=1e-12)


def test_gradient_cmaes_resumes_bit_for_bit(short, tmp_path):
    objective, z0 = short
    method = tu.GradientCMAES(seed=2)
    whole = tu.search(objective, z0, 160, method, progress=False)
    path = tmp_path / "g.npz"
    tu.search(objective, z0, 160, method, checkpoint=path, progress=False)
    # a checkpoint of the finished run resumes to the same result
    again = tu.search(objective, z0, 160, method, checkpoint=path, resume=True, progress=False)
    _same(again, whole)


def test_cost_model_interpolates_its_measurements():
    """At the measured d the model returns the measurement; between, the straight line;
    forward mode is chosen for few tunables and reverse mode for many."""
    table = tu.GRADIENT_COST["gradient"]
    for mode in tu.GRADIENT_MODES:
        for d, seconds in table[mode][1].items():
            assert tu.gradient_seconds(mode, 1, d) == pytest.approx(seconds)
        lo, hi = table[mode][1][6], table[mode][1][24]
        assert tu.gradient_seconds(mode, 1, 15) == pytest.approx((lo + hi) / 2)
        assert tu.gradient_seconds(mode, 8, 6) == pytest.approx(table[mode][8][6])
    assert tu.choose_mode(1, 6) == "forward" and tu.choose_mode(1, 96) == "reverse"
    assert tu.gradient_sims("reverse", 1, 96) < tu.gradient_sims("forward", 1, 96)
    with pytest.raises(ValueError, match="gradient mode 'sideways'"):
        tu.gradient_sims("sideways", 1)


def test_scheduled_space_keeps_every_knot_in_its_box():
    space = tu.Space.create(knots=4)
    assert space.dim == 24 and space.names[:2] == ("S_p[0]", "S_p[1]")
    for z in (np.full(24, 1e6), np.full(24, -1e6), np.linspace(-30, 30, 24)):
        gains = space.apply(z, fj.preset("paper")).gains
        assert isinstance(gains, fj.Schedule) and gains.n_knots == 4
        fj.check_lyapunov(gains)
        for bound in space.bounds:
            value = np.asarray(getattr(gains, bound.fields[0]))[bound.knot]
            assert bound.low <= value <= bound.high, bound.name
    z0 = space.from_params(fj.preset("paper"))
    np.testing.assert_allclose(np.asarray(space.apply(z0, fj.preset("paper")).gains.S_p), 5.0)
    with pytest.raises(ValueError, match="knots = 0"):
        tu.Space.create(knots=0)


def test_study_problems_and_errors():
    assert tu.problem("scheduled_pd_mu").dimension == 48
    assert tu.problem("nominal_pd_mu").dimension == 6
    assert [tu.problem(n).dimension for n in tu.problem_names(["sweep"])] == [6, 12, 24, 48, 96]
    assert tu.problem("robust_pd_mu").objective.n_scenarios == 8
    with pytest.raises(ValueError, match="unknown problem 'easy'"):
        tu.problem_names(["easy"])


@pytest.mark.slow
def test_tune_study_cli_writes_the_schema_and_resumes(tmp_path):
    out = tmp_path / "study.json"
    cmd = [sys.executable, "-m", "experiments", "tune-study", "--json", str(out), "--seeds", "2",
           "--problems", "nominal_pd_mu", "--methods", "gradient-cma-es", "random",
           "--budget-scale", "0.05", "--reference-factor", "2", "--no-progress"]  # fmt: skip
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr
    data = json.loads(out.read_text())
    entry = data["problems"]["nominal_pd_mu"]
    assert entry["dimension"] == 6 and entry["budget"]["sims"] == 51
    assert set(entry["methods"]) == {"gradient-cma-es", "random"}
    assert entry["methods"]["gradient-cma-es"]["uses_gradient"] is True
    assert entry["methods"]["random"]["uses_gradient"] is False
    for method in entry["methods"].values():
        assert [r["seed"] for r in method["runs"]] == [0, 1]
        for r in method["runs"]:
            assert {"seed", "J", "rmse", "rmsv_V", "sims", "wall_s"} <= set(r)
            assert r["sims"] <= 51 and abs(r["J"] - (r["rmse"] + r["rmsv_V"])) < 1e-12
    runs = [r["J"] for m in entry["methods"].values() for r in m["runs"]]
    assert entry["reference_J"] <= min(runs)
    assert (tmp_path / "study_nominal_pd_mu.png").stat().st_size > 0
    # resume: nothing left to run, the same runs
    again = subprocess.run([*cmd, "--resume"], cwd=ROOT, capture_output=True, text=True,
                           timeout=900)  # fmt: skip
    assert again.returncode == 0, again.stderr
    resumed = json.loads(out.read_text())["problems"]["nominal_pd_mu"]
    assert resumed["methods"] == entry["methods"]
