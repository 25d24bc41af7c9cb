"""The command line's expected failures (issue 14, points 1-5): bad output paths, corrupt and
foreign checkpoints, counts out of range. Each exits with code 2 and one stderr line naming
the path or option, without a traceback, BEFORE any simulation: the simulation entry points
are replaced by a function that fails the test, and no output file may appear. The tuning
commands' own failures are in tests/test_cli_errors_tune.py."""

from __future__ import annotations

import json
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


def test_chunk_size_zero_in_the_library(work, no_simulation):
    from experiments.robustness import run_robustness

    for bad in (0, -1, 2.5):
        with pytest.raises(ValueError, match="chunk_size"):
            run_robustness(4, chunk_size=bad, out=work / "r.json")


# Point 4: a checkpoint of another run (other popsize, seed, ...) is never reused.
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


# The third reliability pass: API misuse.
def test_schedule_knot_count_may_be_a_numpy_integer():
    assert fj.Schedule.uniform(np.int64(4)).times == fj.Schedule.uniform(4).times
    with pytest.raises(ValueError, match=r"n_knots = True; allowed: an integer >= 1"):
        fj.Schedule.uniform(True)


def test_bench_suite_option_before_a_table_is_an_error(work, capsys, no_simulation):
    line = error_line(["bench", "--json", "b.json", "batch", "--sizes", "1"], capsys)
    assert "--json given before 'batch'" in line and "flexjax bench batch --json" in line
    assert not (work / "b.json").exists()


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


def test_ctrl_c_swallowed_by_a_collector_callback_still_interrupts(monkeypatch, capsys):
    """Ctrl-C that lands while a garbage-collector callback runs (JAX registers one) is not
    lost: Python would print it as "Exception ignored in ..." and go on; the command line
    prints nothing for it, sends SIGINT again, and the command ends with 130 and one line."""
    import gc
    import threading
    import time
    import types

    if threading.current_thread() is not threading.main_thread():
        pytest.skip("signals reach the main thread only")
    ran = []

    def run(args):
        def callback(phase, info):
            if phase == "start":
                raise KeyboardInterrupt  # as Ctrl-C arriving inside the callback

        gc.callbacks.append(callback)
        try:
            gc.collect()
        finally:
            gc.callbacks.remove(callback)
        for _ in range(300):  # the command goes on: the interrupt must come back here
            time.sleep(0.01)
        ran.append("to the end")

    fake = types.SimpleNamespace(add_arguments=lambda parser: None, run=run)
    monkeypatch.setattr(cli, "load", lambda name: fake)
    try:
        assert cli.main(["simulate"]) == 130
    finally:
        import signal

        signal.signal(signal.SIGINT, signal.default_int_handler)
    assert ran == []
    err = capsys.readouterr().err
    assert "Traceback" not in err and "ignored" not in err, err
    assert err.strip().splitlines() == [
        "flexjax simulate: interrupted (Ctrl-C); the files it wrote are complete"
    ]


@pytest.mark.slow
def test_ctrl_c_while_exiting_is_one_line_and_130(tmp_path):
    """Ctrl-C after the command returned, while the interpreter runs its exit handlers (JAX's
    included): 130 and one line, not an "Exception ignored in atexit callback" and exit 0."""
    script = (
        "import atexit, os, signal, sys, time\n"
        "def late():\n"  # registered first, so it runs after every other exit handler
        "    os.kill(os.getpid(), signal.SIGINT)\n"
        "    time.sleep(2.0)\n"
        "atexit.register(late)\n"
        "sys.argv = ['flexjax', 'simulate', '--horizon', '0.7']\n"
        "from experiments.entry import main\n"
        "main()\n"
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT), "JAX_COMPILATION_CACHE_DIR": str(tmp_path)}
    proc = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    assert proc.returncode == 130, proc.stderr
    assert "Traceback" not in proc.stderr and "ignored" not in proc.stderr, proc.stderr
    assert proc.stderr.strip().splitlines() == [
        "flexjax: interrupted (Ctrl-C) while exiting; the files it wrote are complete"
    ]
