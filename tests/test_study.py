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
    # the gradient's price was measured on this machine, and every run was charged it
    price = entry["gradient_price"]
    assert price["source"] == "measured" and price["sims"] >= 1
    assert price["sims"] == math.ceil(price["gradient_s"] / price["simulation_s"])
    # Table II's chattering beside every run's, flagged in the summary
    assert entry["table_ii"]["J"] == pytest.approx(1.843121348, rel=1e-8)
    for name, method in entry["methods"].items():
        for r in method["runs"]:
            assert r["chatter_V_per_s"] > 0 and 0 <= r["regime"]["stuck_fraction"] <= 1
        flagged = entry["summary"]["methods"][name]["n_chattering"]
        limit = tu.CHATTER_FLAG * entry["table_ii"]["chatter_V_per_s"]
        assert flagged == sum(r["chatter_V_per_s"] > limit for r in method["runs"])
    assert (tmp_path / "study_nominal_pd_mu.png").stat().st_size > 0
    # resume: nothing left to run, the same runs
    again = subprocess.run([*cmd, "--resume"], cwd=ROOT, capture_output=True, text=True,
                           timeout=900)  # fmt: skip
    assert again.returncode == 0, again.stderr
    resumed = json.loads(out.read_text())["problems"]["nominal_pd_mu"]
    assert resumed["methods"] == entry["methods"]


def test_landscape_description_finds_minima_jumps_and_agreement():
    """``describe`` on curves with known answers: a parabola (one minimum, no jump, its exact
    derivative agreeing with the central difference), the same with a step (one jump), and
    a wrong derivative (no agreement)."""
    from experiments.tune.landscape import describe

    t = np.linspace(0, 1, 2001)
    parabola = (t - 0.3) ** 2
    curve = {"t": t, "J": parabola, "dJ_dt": 2 * (t - 0.3), "stuck_fraction": 0 * t}
    out = describe(curve)
    assert out["minima"] == 1 and out["jumps"] == 0 and out["agree"] == 1.0
    assert out["t_min"] == pytest.approx(0.3, abs=1e-3) and out["dJ_dt_start"] == -0.6
    stepped = {**curve, "J": parabola + 0.05 * (t > 0.7)}
    assert describe(stepped)["jumps"] == 1
    assert describe({**curve, "dJ_dt": -curve["dJ_dt"]})["agree"] < 0.01


@pytest.mark.slow
def test_tune_landscape_cli_ends_at_the_study_gains(tmp_path):
    """A short landscape between two gain sets of a study file: J at both ends equals a
    fresh evaluation of those gains, under both integrations."""
    study = json.loads(
        (ROOT / "docs" / "data" / "paper_integration" / "tune_study.json").read_text()
    )
    nominal = study["problems"]["nominal_pd_mu"]["methods"]
    small = {"problems": {"nominal_pd_mu": {"methods": {
        m: {"runs": nominal[m]["runs"][:1]} for m in ("adam", "random")}}}}  # fmt: skip
    path = tmp_path / "study.json"
    path.write_text(json.dumps(small))
    out = tmp_path / "land"
    cmd = [sys.executable, "-m", "experiments", "landscape", "--study", str(path),
           "--points", "5", "--out", str(out)]  # fmt: skip
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr
    data = np.load(out / "landscape.npz")
    space, base = tu.Space.create(), fj.preset("paper")
    for integration in ("hybrid", "paper"):
        config = fj.Config(fractional="soe", integration=integration)
        for t_index, gains in ((0, nominal["adam"]["runs"][0]), (-1, nominal["random"]["runs"][0])):
            want = tu.evaluate(space, space.from_values(gains["gains"]), base, config)["J"]
            got = data[f"adam to random/{integration}/J"][t_index]
            assert got == pytest.approx(want, rel=1e-10), (integration, t_index)
    assert np.all(np.isfinite(data["adam to random/hybrid/dJ_dt"]))
    assert (out / "landscape.png").stat().st_size > 0


STUDY_FILE = ROOT / "docs" / "data" / "tune_study.json"


@pytest.mark.skipif(not STUDY_FILE.exists(), reason="no converged-plant study in docs/data")
@pytest.mark.parametrize("problem", ["nominal_pd_mu", "scheduled_pd_mu"])
def test_reported_study_J_is_what_a_fresh_simulate_of_its_params_file_gives(problem, tmp_path):
    """Every method's best run of the committed study: its gains written as a params file
    (what ``flexjax tune`` writes) and run by ``flexjax simulate --params`` give the J the
    study reports (RMSE + RMSV on the exact model, direct full-memory GL sums)."""
    from experiments import cli
    from experiments.tune import setup as tune_setup

    entry = json.loads(STUDY_FILE.read_text())["problems"][problem]
    prob = tu.problem(problem)
    for method, slot in entry["methods"].items():
        run = min(slot["runs"], key=lambda r: r["J"])
        params = tune_setup.tuned_params(prob.space, prob.space.from_values(run["gains"]),
                                         fj.preset("paper"))  # fmt: skip
        path = tune_setup.write_params(tmp_path / f"{method}.json", params, tu.REPORT_CONFIG)
        out = tmp_path / f"{method}_simulated.json"
        assert cli.main(["simulate", "--params", str(path), "--json", str(out)]) == 0
        metrics = json.loads(out.read_text())["metrics"]
        assert metrics["rmse"] + metrics["rmsv_V"] == pytest.approx(run["J"], rel=1e-12), method
        # the total variation sums 10^4 differences of nearly equal voltages: the two compiled
        # paths (with and without series) round u differently at ~1e-16 V, which those
        # differences (~1e-4 V per sample) amplify to ~1e-10 relative (measured 4e-10)
        assert metrics["chatter_V_per_s"] == pytest.approx(run["chatter_V_per_s"], rel=1e-8)


def test_quasi_newton_direction_is_the_lbfgs_two_loop():
    """On a quadratic (y = A s), the two-loop recursion satisfies the secant equation of its
    newest pair (H y = s), is positive definite, and with d independent pairs of the exact
    equals the dense BFGS update of the same pairs."""
    from tuning import _line

    rng = np.random.default_rng(0)
    d = 5
    M = rng.standard_normal((d, d))
    A = M @ M.T + d * np.eye(d)
    S = rng.standard_normal((3, d))
    Y = S @ A.T
    g = rng.standard_normal(d)
    # dense BFGS: H_0 = (s.y / y.y) I of the newest pair, then each pair oldest first
    s, y = S[-1], Y[-1]
    H = (s @ y) / (y @ y) * np.eye(d)
    for s, y in zip(S, Y):
        rho = 1 / (y @ s)
        V = np.eye(d) - rho * np.outer(y, s)
        H = V.T @ H @ V + rho * np.outer(s, s)
    np.testing.assert_allclose(_line.quasi_newton(g, S, Y), H @ g, rtol=1e-12)
    np.testing.assert_allclose(_line.quasi_newton(Y[-1], S, Y), S[-1], rtol=1e-12)
    assert g @ _line.quasi_newton(g, S, Y) > 0


def test_quasi_newton_keeps_only_pairs_with_curvature_and_resumes(short, tmp_path):
    """memory = 0 is the guided search itself; with memory the first direction is RMSprop's
    (no pair yet), later ones use the pairs, and a checkpoint resumes bit for bit."""
    from tuning import _line

    line = _line.Line(0.2, grad_z=np.zeros(2), gradient=np.array([1.0, 0.0]))
    S, Y = _line._pairs(line, np.array([0.0, 0.0]), np.array([1.0, 0.0]), 4)  # s.y < 0
    assert S is None and Y is None
    S, Y = _line._pairs(line, np.array([2.0, 0.0]), np.array([1.0, 0.0]), 4)
    np.testing.assert_array_equal(S, [[1.0, 0.0]])
    np.testing.assert_array_equal(Y, [[1.0, 0.0]])
    objective, z0 = short
    method = tu.GuidedSearch(seed=2, memory=4)
    assert method.name == "quasi-newton" and tu.GuidedSearch().name == "guided"
    whole = tu.search(objective, z0, 160, method, progress=False)
    path = tmp_path / "q.npz"
    tu.search(objective, z0, 160, method, checkpoint=path, progress=False)
    again = tu.search(objective, z0, 160, method, checkpoint=path, resume=True, progress=False)
    _same(again, whole)
    with pytest.raises(ValueError, match="memory = -1"):
        tu.GuidedSearch(memory=-1)


def test_reference_runs_are_all_kept_in_j_star():
    """A study resumed with more methods keeps every earlier reference run: J* is the best of
    all runs and all reference runs (an earlier file's single ``reference`` included)."""
    import argparse

    from experiments.tune.study import _reference

    def run(J):
        return {"J": J}

    entry = {
        "methods": {"a": {"runs": [run(1.50), run(1.52)]}, "b": {"runs": [run(1.49), run(1.51)]}},
        "reference": {"method": "a", "sims_budget": 100, "J": 1.40},
        "references": [{"method": "b", "sims_budget": 100, "J": 1.45}],
    }
    args = argparse.Namespace(reference_factor=0, no_progress=True)
    prob = argparse.Namespace(budget=100, name="p")
    _reference(entry, prob, args, 0.0)
    assert [r["method"] for r in entry["references"]] == ["b", "a"]
    assert entry["reference_J"] == 1.40 and entry["reference"]["J"] == 1.40
    _reference(entry, prob, args, 0.0)  # idempotent
    assert len(entry["references"]) == 2


@pytest.mark.slow
def test_lockstep_runs_are_the_separate_runs(short):
    """Searches side by side (one batched call per round, rows of finished runs padded) take
    the steps each takes alone: the same points and populations, J to rounding (XLA may
    compile a wider batch's rows with other fused kernels: measured up to 1 ulp); two
    CMA-ES-based runs in one stream do not draw from each other's generator."""
    objective, z0 = short
    methods = [
        tu.GuidedSearch(popsize=8, n_line=4, seed=1, memory=10),
        tu.CMAES(popsize=8, seed=1),
        tu.RandomSearch(popsize=8, seed=1),
        tu.GradientCMAES(popsize=8, n_line=2, seed=2),
    ]
    alone = [tu.search(objective, z0, 64, m, progress=False) for m in methods]
    together = tu.search_lockstep(objective, z0, 64, methods, progress=False)
    for a, b in zip(alone, together):
        assert a.method == b.method and a.n_sims == b.n_sims
        np.testing.assert_allclose(b.z, a.z, rtol=1e-12, atol=1e-14)
        assert b.J == pytest.approx(a.J, rel=1e-12)
        assert [r["n_sims"] for r in b.history] == [r["n_sims"] for r in a.history]
        for key in ("J", "best_J", "rmse", "rmsv_V"):
            got, want = [r[key] for r in b.history], [r[key] for r in a.history]
            np.testing.assert_allclose(got, want, rtol=1e-12)
    # the runs end at different rounds (the gradient runs pay for gradients): padding was used
    assert len({len(r.history) for r in together}) > 1


def test_lockstep_refuses_mismatched_checkpoints(short):
    objective, z0 = short
    with pytest.raises(ValueError, match="checkpoints: 1 paths for 2 methods"):
        tu.search_lockstep(objective, z0, 96, [tu.CMAES(), tu.RandomSearch()], checkpoints=[None])
    with pytest.raises(ValueError, match=r"methods = \[\]"):
        tu.search_lockstep(objective, z0, 96, [])


@pytest.mark.slow
def test_tune_study_resume_reuses_part_files_of_another_process_count(tmp_path, monkeypatch):
    """A two-process study killed after its processes wrote their part files, resumed with
    one process: the finished runs are taken from the part files (none is rerun), the study
    file holds them, and no part file is left."""
    from experiments import cli

    monkeypatch.chdir(tmp_path)
    argv = ["tune-study", "--json", "s.json", "--seeds", "1", "--problems", "nominal_pd_mu",
            "--methods", "random", "--budget-scale", "0.02", "--reference-factor", "0",
            "--price", "model", "--no-progress"]  # fmt: skip
    assert cli.main(argv) == 0
    whole = json.loads((tmp_path / "s.json").read_text())["problems"]["nominal_pd_mu"]
    setting = {"budget": whole["budget"]["sims"], "price": whole["gradient_price"]["sims"],
               "chatter": 0.0}  # fmt: skip
    part = {"problems": {"nominal_pd_mu": {**setting, "methods": whole["methods"]}}}
    fj.write_json_atomic(tmp_path / "s.process1-of-2.json", part)
    fj.write_json_atomic(tmp_path / "s.process0-of-2.json", {"problems": {}})
    (tmp_path / "s.json").unlink()
    monkeypatch.setattr(tu, "run_method", lambda *a, **k: pytest.fail("a finished run reran"))
    assert cli.main([*argv, "--resume"]) == 0
    again = json.loads((tmp_path / "s.json").read_text())["problems"]["nominal_pd_mu"]
    assert again["methods"]["random"]["runs"] == whole["methods"]["random"]["runs"]
    assert sorted(p.name for p in tmp_path.glob("s.process*")) == []
