"""The tuning commands' expected failures (``tune``, ``tune-study``, ``landscape``) and the
searches' budgets: corrupt and foreign checkpoints, resumes of another run, budgets that pay
for no step. Each is refused before any simulation, on the command line with exit code 2 and
one stderr line (the fixtures of tests/test_cli_errors.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import test_cli_errors
from test_cli_errors import error_line, files_in

import flexjax as fj
import tuning as tu
from experiments import cli

# the fixtures of tests/test_cli_errors.py, under the same names
no_simulation, work = test_cli_errors.no_simulation, test_cli_errors.work


# Point 1: output paths that cannot be written.
def test_folder_an_output_would_go_into_is_inside_a_file(work, no_simulation, capsys):
    # tune writes tune.json, PNGs, history files and checkpoints inside --out-dir.
    (work / "d" / "tune.json").mkdir()
    err = error_line(["tune", "--out-dir", "d"], capsys)
    assert "--out-dir (tune.json) d/tune.json" in err and "folder" in err, err


# Point 2: corrupt checkpoints.
def test_corrupt_tuning_checkpoint(work, no_simulation, capsys):
    (work / "t").mkdir()
    (work / "t" / "checkpoint_tuned.npz").write_bytes(b"PK\003\004x")
    err = error_line(["tune", "--out-dir", "t", "--resume"], capsys)
    assert "t/checkpoint_tuned.npz" in err and "--fresh" in err, err


def test_corrupt_cmaes_checkpoint_is_refused_before_the_gradient_phase(work, no_simulation, capsys):
    (work / "t").mkdir()
    np.save(work / "t" / "checkpoint_cmaes.npz", np.zeros(3))  # an .npy under an .npz name
    (work / "t" / "checkpoint_cmaes.npz.npy").rename(work / "t" / "checkpoint_cmaes.npz")
    err = error_line(["tune", "--out-dir", "t", "--resume"], capsys)
    assert "t/checkpoint_cmaes.npz" in err and "--fresh" in err, err


def test_fresh_and_resume_exclude_each_other(work, capsys):
    err = error_line(["tune", "--resume", "--fresh"], capsys)
    assert "--fresh" in err and "--resume" in err, err


# Point 3: counts out of range, in the library too.
def test_tune_options_are_checked_by_the_library_too():
    from experiments.tune.command import Options

    with pytest.raises(ValueError, match="--n-held-out 0"):
        Options(n_held_out=0)
    with pytest.raises(ValueError, match="--popsize 1"):
        Options(popsize=1)
    assert Options(iters=np.int64(3)).iters == 3


def test_foreign_cmaes_checkpoint_is_refused(work, no_simulation, capsys):
    (work / "t").mkdir()
    # What the code before fingerprinting wrote: no fingerprint at all.
    tu.save_checkpoint(work / "t" / "checkpoint_cmaes.npz", {"best_z": np.zeros(6)},
                       {"best_J": 1.0, "history": [], "n_sims": 0})  # fmt: skip
    err = error_line(
        ["tune", "--out-dir", "t", "--resume", "--popsize", "8", "--seed", "3"], capsys
    )
    assert "t/checkpoint_cmaes.npz" in err and "another run" in err and "--fresh" in err, err


# The third reliability pass: budgets that pay for no step, resumes of another run.
@pytest.fixture(scope="module")
def short_objective():
    base = fj.preset("paper")
    base = base.replace(environment=base.environment.replace(theta_c=math.radians(1.0)))
    space = tu.Space.create()
    config = fj.Config(fractional="soe", horizon=0.2, t_c=0.1, t_p=0.15, t_steady=0.18)
    return tu.Objective(space, config, base), space.from_params(fj.preset("paper"))


@pytest.mark.parametrize("budget", [8, -5, 0, 15.5])
def test_search_budget_below_one_population_is_refused(short_objective, budget, monkeypatch):
    objective, z0 = short_objective
    for name in ("simulate", "simulate_vmap", "simulate_batch"):  # nothing may be simulated
        monkeypatch.setattr(fj, name, lambda *a, **k: pytest.fail("a simulation started"))
    with pytest.raises(ValueError, match=rf"budget = {budget!r}: random needs at least 16 "):
        tu.search(objective, z0, budget, tu.RandomSearch(popsize=16), progress=False)


def test_gradient_search_budget_must_pay_for_its_gradient(short_objective):
    objective, z0 = short_objective
    objective = objective.replace(gradient_price=21)
    method = tu.GuidedSearch(memory=10)
    with pytest.raises(ValueError, match=r"quasi-newton needs at least 37 simulations .*"
                       r"one gradient \(21 simulations\)"):  # fmt: skip
        tu.check_budget(objective, z0, 36, method)
    tu.check_budget(objective, z0, 37, method)  # enough: no error, no simulation
    before = np.random.get_state()[1].copy()  # noqa: NPY002
    tu.check_budget(objective, z0, 64, tu.CMAES(seed=3))  # cma seeds the global generator
    assert np.array_equal(np.random.get_state()[1], before)  # noqa: NPY002 (left as it was)


def test_tune_budget_that_pays_for_no_step_is_refused(work, capsys, no_simulation):
    line = error_line(["tune", "--budget", "16", "--price", "model", "--out-dir", "t"], capsys)
    assert "budget = 16: quasi-newton needs at least" in line and "allowed" in line
    assert not (work / "t").exists()


def test_tune_resume_with_another_budget_is_refused_before_any_run(work, capsys, no_simulation):
    from experiments.tune import command as tune
    from experiments.tune import setup as tune_setup

    opts = tune.Options(budget=64, price="model", out_dir=work / "t")
    base = fj.preset("paper")
    _, config = tune_setup.configs(opts.surface, None, False)
    space = tu.Space.create(dt=config.dt)
    objective = tune_setup.objective_of(opts, space, base, config)
    z0 = space.from_params(base)
    method = tune_setup.method_of(opts, objective)
    (work / "t").mkdir()
    path = work / "t" / "checkpoint_tuned.npz"
    record = {"fingerprint": tu.run_fingerprint(objective, z0, method), "budget": 64,
              "best_J": 1.0, "history": [], "n_sims": 0}  # fmt: skip
    tu.save_checkpoint(path, {"best_z": z0}, record)
    before = path.read_bytes()
    argv = ["tune", "--out-dir", "t", "--resume", "--price", "model", "--budget"]
    err = error_line([*argv, "128"], capsys)
    assert "t/checkpoint_tuned.npz" in err and "budget 64 != 128" in err and "--fresh" in err
    err = error_line([*argv, "64", "--method", "guided"], capsys)  # another method
    assert "t/checkpoint_tuned.npz" in err and "another run" in err, err
    assert path.read_bytes() == before and files_in(work / "t") == {"checkpoint_tuned.npz"}


@pytest.mark.parametrize(
    ("surface", "extras", "named"),
    [("all", ["mu", "lam"], "--extras mu: the pd surface does not use it"),
     ("pd", ["lam"], "--extras lam: the pd surface does not use it"),
     ("pd_mu", ["S_i"], "--extras S_i: the pd_mu surface does not use it")],
)  # fmt: skip
def test_tune_extras_a_surface_ignores_are_refused(work, capsys, no_simulation, surface, extras,
                                                   named):  # fmt: skip
    line = error_line(["tune", "--surface", surface, "--extras", *extras], capsys)
    assert named in line and "only" in line


@pytest.mark.parametrize("text", ['{"problems": {"a": 3}}', '{"problems": {"a": {"methods": '
                                  '{"random": {"runs": [{"J": 1}]}}}}}', "[]",
                                  '{"problems": {"a": {"budget": "5", "methods": {}}}}',
                                  '{"problems": {"a": {"chatter_weight": "x"}}}',
                                  # a part file's number where the study file has an object
                                  '{"problems": {"nominal_pd_mu": {"budget": 5}}}'])  # fmt: skip
def test_tune_study_resume_of_another_structure_is_one_line(work, capsys, no_simulation, text):
    (work / "s.json").write_text(text)
    line = error_line(["tune-study", "--json", "s.json", "--resume"], capsys)
    assert "--json s.json: not a tune-study file" in line and "without --resume" in line
    assert (work / "s.json").read_text() == text  # refused, never replaced


def test_tune_study_resume_with_fewer_seeds_is_refused(work, capsys, no_simulation):
    runs = [{"seed": s, "J": 1.5} for s in range(3)]
    data = {"problems": {"nominal_pd_mu": {"methods": {"random": {"runs": runs}}}}}
    fj.write_json_atomic(work / "s.json", data)
    argv = ["tune-study", "--json", "s.json", "--resume", "--seeds", "1",
            "--problems", "nominal_pd_mu", "--methods", "random"]  # fmt: skip
    line = error_line(argv, capsys)
    assert "--seeds 1: s.json holds seeds up to 2 of nominal_pd_mu random" in line
    assert "--seeds >= 3" in line


def test_tune_study_resume_with_another_budget_is_refused(work, capsys, no_simulation):
    runs = [{"seed": 0, "J": 1.5}]
    entry = {"budget": {"sims": 999}, "gradient_price": {"sims": 13}, "chatter_weight": 0.0,
             "methods": {"random": {"runs": runs}}}  # fmt: skip
    fj.write_json_atomic(work / "s.json", {"problems": {"nominal_pd_mu": entry}})
    before = (work / "s.json").read_bytes()
    argv = ["tune-study", "--json", "s.json", "--resume", "--seeds", "1", "--price", "model",
            "--problems", "nominal_pd_mu", "--methods", "random"]  # fmt: skip
    line = error_line(argv, capsys)
    assert "--json s.json: its nominal_pd_mu runs were made with another setting" in line
    assert "budget 999 sims" in line and "no --resume to start over" in line
    assert (work / "s.json").read_bytes() == before


def test_tune_study_resume_checks_every_problem_before_any_work(work, capsys, no_simulation):
    """The second problem's runs were made with another chatter weight: refused before the
    first problem's work (its Table II run, its searches) and the file left as it was."""
    runs = [{"seed": 0, "J": 1.5}]
    budget = tu.problem("scheduled_pd_mu").budget
    entry = {"budget": {"sims": budget}, "gradient_price": {"sims": 13}, "chatter_weight": 0.0,
             "methods": {"random": {"runs": runs}}}  # fmt: skip
    fj.write_json_atomic(work / "s.json", {"problems": {"scheduled_pd_mu": entry}})
    before = (work / "s.json").read_bytes()
    argv = ["tune-study", "--json", "s.json", "--resume", "--seeds", "1", "--price", "model",
            "--problems", "nominal_pd_mu", "scheduled_pd_mu", "--methods", "random",
            "--chatter-weight", "0.001"]  # fmt: skip
    line = error_line(argv, capsys)
    assert "its scheduled_pd_mu runs were made with another setting" in line
    assert "chatter weight 0.0" in line
    assert (work / "s.json").read_bytes() == before


def _study_with(run: dict) -> dict:
    gains = {"S_p": 100.0, "S_d": 0.1, "mu": 0.99, "k_s": 2.0, "k_st": 0.02, "L": 10.0}
    good = {"seed": 0, "J": 1.5, "gains": gains}
    methods = {"adam": {"runs": [good]}, "random": {"runs": [good, {**good, **run}]}}
    return {"problems": {"nominal_pd_mu": {"methods": methods}}}


@pytest.mark.parametrize(
    "run,text",
    [
        ({"J": None}, "random run 1: J = None; allowed: a finite number"),
        ({"J": "1.5"}, "random run 1: J = '1.5'; allowed: a finite number"),
        ({"gains": {"S_p": "high"}}, "random run 1: gains.S_p = 'high'; allowed: a real number"),
        ({"gains": 3}, "random run 1: no 'gains' object"),
    ],
)
def test_landscape_study_with_a_bad_run_is_one_line(work, capsys, no_simulation, run, text):
    study = _study_with(run)
    if run.get("J", 0) is None:
        del study["problems"]["nominal_pd_mu"]["methods"]["random"]["runs"][1]["J"]
    fj.write_json_atomic(work / "s.json", study)
    line = error_line(["landscape", "--study", "s.json", "--out", "o"], capsys)
    assert f"--study s.json: nominal_pd_mu {text}" in line, line


def test_landscape_points_beyond_its_range_is_refused_at_parse(work, capsys):
    capsys.readouterr()
    assert cli.main(["landscape", "--points", "1000000000"]) == 2
    err = capsys.readouterr().err
    assert "--points" in err and "allowed: a whole number in [3, 100000]" in err
