"""The command line's expected failures (issue 14, points 1-5): bad output paths, corrupt and
foreign checkpoints, counts out of range. Each exits with code 2 and one stderr line naming
the path or option, without a traceback, BEFORE any simulation: the simulation entry points
are replaced by a function that fails the test, and no output file may appear."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import flexjax as fj
import tuning as tu
from experiments import cli

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def no_simulation(monkeypatch):
    """Every way a command could start simulating fails the test."""

    def simulated(*args, **kwargs):
        raise AssertionError("a simulation started before the error")

    for name in ("simulate", "simulate_batch", "simulate_vmap", "compile_batch"):
        monkeypatch.setattr(fj, name, simulated)
    for name in ("optimize", "search", "search_lockstep", "priced"):
        monkeypatch.setattr(tu, name, simulated)


@pytest.fixture
def work(tmp_path, monkeypatch):
    """A working folder with a folder ``d``, a file ``f`` and nothing else."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "d").mkdir()
    (tmp_path / "f").write_text("")
    return tmp_path


def error_line(argv, capsys) -> str:
    """The single stderr line of a command that must exit with code 2."""
    capsys.readouterr()
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    assert len(err.strip().splitlines()) == 1, err
    return err.strip()


def files_in(folder: Path) -> set[str]:
    return {str(p.relative_to(folder)) for p in folder.rglob("*")}


# Point 1: output paths that cannot be written.
PATHS = [
    (["simulate", "--horizon", "1", "--json", "d"], "--json d", "folder"),
    (["simulate", "--horizon", "1", "--json", "f/x.json"], "--json f/x.json", "f is not a folder"),
    (["simulate", "--plot", "d"], "--plot d", "folder"),
    (["table3", "--json", "d"], "--json d", "folder"),
    (["fig7", "--out", "d"], "--out d", "folder"),
    (["fig8", "--out", "f/fig8.png"], "--out f/fig8.png", "f is not a folder"),
    (["fig9", "--json", "d"], "--json d", "folder"),
    (["fig10", "--out", "x.png", "--json", "f/x.json"], "--json f/x.json", "not a folder"),
    (["fig11", "--out", "d"], "--out d", "folder"),
    (["fig12", "--out", "f/a/b.png"], "--out f/a/b.png", "f is not a folder"),
    (["tune", "--iters", "2", "--out-dir", "f"], "--out-dir f", "not a folder"),
    (["tune", "--out-dir", "d", "--json", "d"], "--json d", "folder"),
    (["robustness", "--n", "4", "--horizon", "1", "--checkpoint", "."], "--checkpoint .", "folder"),
    (["robustness", "--n", "4", "--out", "d"], "--out d", "folder"),
    (["robustness", "--n", "4", "--out", "f/r.json"], "--out f/r.json", "f is not a folder"),
    (["fidelity", "--quick", "--out-dir", "f", "--docs", "none"], "--out-dir f", "not a folder"),
    (["fidelity", "--quick", "--out-dir", "x", "--docs", "d"], "--docs d", "folder"),
    (["bench", "--quick", "--json", "d"], "--json d", "folder"),
    (["bench", "batch", "--json", "d"], "--json d", "folder"),
    (["bench", "core", "--json", "f/x.json"], "--json f/x.json", "not a folder"),
]


@pytest.mark.parametrize("argv, named, why", PATHS, ids=[" ".join(a) for a, _, _ in PATHS])
def test_unwritable_output_path(argv, named, why, work, no_simulation, capsys):
    err = error_line(argv, capsys)
    assert named in err and why in err and "allowed" in err, err
    assert files_in(work) == {"d", "f"}  # nothing written, no folder created


def test_folder_an_output_would_go_into_is_inside_a_file(work, no_simulation, capsys):
    # tune writes tune.json, PNGs, history files and checkpoints inside --out-dir.
    (work / "d" / "tune.json").mkdir()
    err = error_line(["tune", "--out-dir", "d"], capsys)
    assert "--out-dir (tune.json) d/tune.json" in err and "folder" in err, err


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write into any folder")
def test_read_only_folder(work, no_simulation, capsys):
    (work / "ro").mkdir(mode=0o555)
    err = error_line(["simulate", "--json", "ro/x.json"], capsys)
    assert "--json ro/x.json" in err and "not writable" in err, err


def test_os_error_while_writing_is_one_line(work, monkeypatch, capsys):
    """A failure only the write itself can see (disk full, permissions changed meanwhile)."""

    def full(path, data):
        raise OSError(28, "No space left on device", str(path))

    monkeypatch.setattr(fj, "write_json_atomic", full)
    err = error_line(["simulate", "--horizon", "0.05", "--json", "x.json"], capsys)
    assert err.endswith("error: No space left on device: x.json"), err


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


def test_corrupt_sweep_checkpoint(work, capsys):
    (work / "g.npz").write_text("x\n")
    argv = ["robustness", "--n", "4", "--horizon", "0.05", "--checkpoint", "g.npz"]
    err = error_line([*argv, "--no-progress"], capsys)
    assert "g.npz" in err and "--fresh" in err and "pickle" not in err, err
    assert files_in(work) == {"d", "f", "g.npz"}
    # --fresh starts over, replacing the corrupt file by a valid checkpoint.
    assert cli.main([*argv, "--no-progress", "--fresh", "--out", "r.json"]) == 0
    assert fj.load_npz(work / "g.npz", what="checkpoint", fix="")
    assert not list(work.glob(".*.tmp"))


def test_fresh_and_resume_exclude_each_other(work, capsys):
    err = error_line(["tune", "--resume", "--fresh"], capsys)
    assert "--fresh" in err and "--resume" in err, err


# Point 3 (and 5): counts (and rates) out of range, refused when parsed.
COUNTS = """
tune --popsize 0
tune --popsize 1
tune --n-held-out 0
tune --n-train 0
tune --iters 0
tune --budget 8
tune --seed -1
tune-study --json s.json --seeds 0
tune-study --json s.json --budget-scale 0
robustness --chunk-size 0
robustness --chunk-size -3
robustness --n 0
robustness --seed -1
bench --sizes 8 0
bench --repeats 0
bench --gradient-size 0
bench batch --devices 0
bench core --reference-repeats -1
tune --lr 0
tune --rmsv-cap -1
bench --max-repeat-s 0
simulate --mu abc
""".strip().splitlines()


@pytest.mark.parametrize("command", COUNTS)
def test_count_out_of_range(command, work, no_simulation, capsys):
    argv = command.split()
    option = [word for word in argv if word.startswith("--")][-1]  # the one out of range
    err = error_line(argv, capsys)
    assert f"argument {option}:" in err and "flexjax" in err, err
    assert files_in(work) == {"d", "f"}


def test_tune_options_are_checked_by_the_library_too():
    from experiments.tune.command import Options

    with pytest.raises(ValueError, match="--n-held-out 0"):
        Options(n_held_out=0)
    with pytest.raises(ValueError, match="--popsize 1"):
        Options(popsize=1)
    assert Options(iters=np.int64(3)).iters == 3


def test_chunk_size_zero_in_the_library(work, no_simulation):
    from experiments.robustness import run_robustness

    for bad in (0, -1, 2.5):
        with pytest.raises(ValueError, match="chunk_size"):
            run_robustness(4, chunk_size=bad, out=work / "r.json")


# Point 4: a checkpoint of another run (other popsize, seed, ...) is never reused.
def test_foreign_cmaes_checkpoint_is_refused(work, no_simulation, capsys):
    (work / "t").mkdir()
    # What the code before fingerprinting wrote: no fingerprint at all.
    tu.save_checkpoint(work / "t" / "checkpoint_cmaes.npz", {"best_z": np.zeros(6)},
                       {"best_J": 1.0, "history": [], "n_sims": 0})  # fmt: skip
    err = error_line(
        ["tune", "--out-dir", "t", "--resume", "--popsize", "8", "--seed", "3"], capsys
    )
    assert "t/checkpoint_cmaes.npz" in err and "another run" in err and "--fresh" in err, err


def test_issue_reproductions_in_a_fresh_process(tmp_path):
    """The console script itself: one line on stderr, exit code 2, within seconds."""
    (tmp_path / "d").mkdir()
    (tmp_path / "t").mkdir()
    (tmp_path / "t" / "checkpoint_tuned.npz").write_bytes(b"PK\003\004x")
    env = {**os.environ, "XLA_PYTHON_CLIENT_PREALLOCATE": "false", "PYTHONPATH": str(ROOT)}
    for argv, named in (
        (["simulate", "--horizon", "1", "--json", "d"], "--json d"),
        (["tune", "--out-dir", "t", "--resume"], "t/checkpoint_tuned.npz"),
    ):
        proc = subprocess.run(
            [sys.executable, "-m", "experiments", *argv],
            capture_output=True, text=True, timeout=120, cwd=tmp_path, env=env,
        )  # fmt: skip
        assert proc.returncode == 2, proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
        assert named in proc.stderr and proc.stdout == "", proc.stderr


# The third reliability pass: budgets that pay for no step, API misuse.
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


def test_schedule_knot_count_may_be_a_numpy_integer():
    assert fj.Schedule.uniform(np.int64(4)).times == fj.Schedule.uniform(4).times
    with pytest.raises(ValueError, match=r"n_knots = True; allowed: an integer >= 1"):
        fj.Schedule.uniform(True)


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


def test_bench_suite_option_before_a_table_is_an_error(work, capsys, no_simulation):
    line = error_line(["bench", "--json", "b.json", "batch", "--sizes", "1"], capsys)
    assert "--json given before 'batch'" in line and "flexjax bench batch --json" in line
    assert not (work / "b.json").exists()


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


def test_more_local_processes_than_cores_is_refused(work, capsys, no_simulation):
    line = error_line(["fig9", "--local-processes", "999"], capsys)
    assert "--local-processes 999: this machine has" in line and "allowed: 1-" in line


def test_huge_counts_are_refused_with_an_estimate(work, capsys, no_simulation):
    line = error_line(["tune-study", "--seeds", "1000000000000", "--json", "s.json"], capsys)
    assert (
        "--seeds 1000000000000" in line and "days" in line and "allowed: an integer from 1" in line
    )
    line = error_line(["robustness", "--n", str(10**11), "--out", "r.json"], capsys)
    assert f"n = {10**11} scenarios" in line and "would need about" in line and "allowed" in line


def test_table3_with_a_file_of_another_horizon_says_so(work, capsys):
    config = fj.Config(surface="pd", horizon=0.5, t_c=0.5, t_p=0.5, t_steady=0.5)
    fj.write_json_atomic(work / "p.json", {"params": fj.params_to_dict(fj.preset("paper")),
                                           "config": fj.config_to_dict(config)})  # fmt: skip
    argv = ["table3", "--params", "p.json", "--surfaces", "pd", "--json", "t.json"]
    assert cli.main(argv) == 0
    out = capsys.readouterr().out
    assert "NOT the paper's setting (horizon 0.5 s, the paper's 10 s" in out
    assert "ours beside the paper" not in out
    row = json.loads((work / "t.json").read_text())["pd"]
    assert row["horizon_s"] == 0.5 and row["paper_setting"] is False


def test_simulate_batch_under_grad_points_to_simulate_vmap():
    import jax

    params = fj.preset("paper")

    def cost(k_st):
        gains = params.gains.replace(k_st=k_st * np.ones(2))
        return fj.simulate_batch(params.replace(gains=gains)).metrics.rmse.sum()

    with pytest.raises(ValueError, match="simulate_batch was given traced parameters.*"
                       "flexjax.simulate_vmap"):  # fmt: skip
        jax.grad(cost)(1.0)


@pytest.mark.parametrize("text", ['{"problems": {"a": 3}}', '{"problems": {"a": {"methods": '
                                  '{"random": {"runs": [{"J": 1}]}}}}}', "[]",
                                  '{"problems": {"a": {"budget": "5", "methods": {}}}}',
                                  '{"problems": {"a": {"chatter_weight": "x"}}}'])  # fmt: skip
def test_tune_study_resume_of_another_structure_is_one_line(work, capsys, no_simulation, text):
    (work / "s.json").write_text(text)
    line = error_line(["tune-study", "--json", "s.json", "--resume"], capsys)
    assert "--json s.json: not a tune-study file" in line and "without --resume" in line


def test_tune_study_resume_with_fewer_seeds_is_refused(work, capsys, no_simulation):
    runs = [{"seed": s, "J": 1.5} for s in range(3)]
    data = {"problems": {"nominal_pd_mu": {"methods": {"random": {"runs": runs}}}}}
    fj.write_json_atomic(work / "s.json", data)
    argv = ["tune-study", "--json", "s.json", "--resume", "--seeds", "1",
            "--problems", "nominal_pd_mu", "--methods", "random"]  # fmt: skip
    line = error_line(argv, capsys)
    assert "--seeds 1: s.json holds seeds up to 2 of nominal_pd_mu random" in line
    assert "--seeds >= 3" in line


def test_start_processes_fails_in_one_line_on_a_bad_coordinator(tmp_path):
    """An unresolvable host and a coordinator nobody runs: ConnectionError within the
    timeout (not JAX's native abort), in a fresh process (JAX must not have started)."""
    code = (
        "import sys, flexjax as fj\n"
        "try:\n"
        "    fj.start_processes(sys.argv[1], num_processes=2, process_id=1, timeout_s=2)\n"
        "except ConnectionError as exc:\n"
        "    print('ConnectionError:', exc); sys.exit(3)\n"
    )
    import socket

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    for address, said in (("no-such-host.invalid:1234", "does not resolve"),
                          (f"127.0.0.1:{port}", "no coordinator at")):  # fmt: skip
        proc = subprocess.run([sys.executable, "-c", code, address], capture_output=True,
                              text=True, timeout=60, env=env)  # fmt: skip
        assert proc.returncode == 3, proc.stderr
        assert said in proc.stdout and "Traceback" not in proc.stderr, proc.stdout


@pytest.mark.slow
def test_ctrl_c_to_the_launcher_is_one_line(tmp_path):
    """Ctrl-C at a terminal (SIGINT to the whole process group: the launcher and its
    workers) while two local processes run: exit 130, one line, no traceback."""
    import signal
    import time

    env = {**os.environ, "PYTHONPATH": str(ROOT), "XLA_PYTHON_CLIENT_PREALLOCATE": "false"}
    argv = ["robustness", "--n", "64", "--out", "r.json", "--no-progress", "--local-processes", "2"]
    proc = subprocess.Popen([sys.executable, "-m", "experiments", *argv], cwd=tmp_path, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)  # fmt: skip
    time.sleep(6.0)  # the workers are importing, compiling or simulating
    assert proc.poll() is None
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert "interrupted" in err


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


@pytest.mark.slow
@pytest.mark.parametrize("after_s", [0.2, 1.0, 3.0])
def test_ctrl_c_at_any_moment_is_one_line_and_130(tmp_path, after_s):
    """Ctrl-C while flexjax and JAX import (0.2 s, 1 s) and while XLA compiles (3 s): exit
    130 with one line, never a traceback or a crash (a segmentation fault at 1 s before)."""
    import signal
    import time

    cache = tmp_path / "xla"  # a fresh compilation cache: the compile happens in this run
    env = {**os.environ, "PYTHONPATH": str(ROOT), "JAX_COMPILATION_CACHE_DIR": str(cache)}
    argv = ["simulate", "--horizon", "0.7", "--surface", "pi_lambda_d_mu"]
    proc = subprocess.Popen([sys.executable, "-m", "experiments", *argv], cwd=tmp_path, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)  # fmt: skip
    time.sleep(after_s)
    if proc.poll() is not None:
        pytest.skip(f"the command ended within {after_s} s (rc {proc.returncode})")
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert "interrupted (Ctrl-C)" in err
