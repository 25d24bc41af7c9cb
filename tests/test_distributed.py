"""Several processes, one run (``jax.distributed`` on local CPU processes): the per-scenario
files equal one process's byte for byte; a killed worker is one error line (exit 2), no
process is left behind, and the rerun resumes from the per-process checkpoints; the
options of a run over processes are checked before any process starts."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np
import pytest

import flexjax as fj
from experiments import cli, options

TIMEOUT = 420  # s, per command (a tune-study with gradients compiles for minutes on 2 busy cores)
TARGET = ["robustness", "--n", "64", "--horizon", "4", "--seed", "3", "--no-progress"]
TARGET += ["--checkpoint", "none", "--out", "r.json"]
REPORT = ("r.json", "r.csv", "r_hist.png", "r_scatter.png")
# k_e* down to 0.5 N/m with a stiff wall: by t = 5 s some scenarios have diverged, some
# saturated, the rest ok. 8 chunks per process.
STATUSES = ["robustness", "--n", "32", "--chunk-size", "2", "--horizon", "5", "--seed", "1"]
STATUSES += ["--surface", "pd", "--k-e", "500", "1000", "--range", "impedance.k_e_star", "0.5"]
STATUSES += ["10", "log", "--out", "r.json"]


def flexjax(args, folder: Path, **kwargs) -> subprocess.Popen:
    """``python -m experiments ARGS`` in ``folder``."""
    return subprocess.Popen(
        [sys.executable, "-m", "experiments", *args], cwd=folder, text=True,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, **kwargs,
    )  # fmt: skip


def finish(proc: subprocess.Popen) -> tuple[int, str, str]:
    out, err = proc.communicate(timeout=TIMEOUT)
    return proc.returncode, out, err


def folder(tmp_path: Path, name: str) -> Path:
    path = tmp_path / name
    path.mkdir()
    return path


@pytest.mark.slow
def test_two_local_processes_write_the_same_files_as_one(tmp_path):
    one, two = folder(tmp_path, "one"), folder(tmp_path, "two")
    single = flexjax(TARGET, one)
    code, out, err = finish(single)
    assert code == 0, err
    code, out2, err2 = finish(flexjax([*TARGET, "--local-processes", "2"], two))
    assert code == 0, err2
    assert out2 == out  # process 0 prints the report, once
    for name in REPORT:  # metrics, statuses, the sampled values, the figures
        assert (two / name).read_bytes() == (one / name).read_bytes(), name
    assert sorted(p.name for p in two.iterdir()) == sorted(REPORT)  # no checkpoint left


SETUP = """
import flexjax as fj
base = fj.preset("paper")
CONFIG = fj.Config(surface="pd_mu", horizon=0.5, t_c=0.2, t_p=0.3, t_steady=0.4)
BATCH = fj.sample(base, {"plant.m": (0.03, 0.06), "environment.k_e": (10, 1e3)}, n=5, seed=2)
"""
WORKER = (
    SETUP
    + """
import sys, jax, numpy as np, pytest
folder = sys.argv[3]
fj.start_processes(sys.argv[1], num_processes=2, process_id=int(sys.argv[2]))
jax.config.update("jax_enable_x64", True)
with pytest.raises(ValueError, match="devices of other processes"):
    fj.simulate_batch(BATCH, CONFIG, devices=jax.devices())
other = fj.sample(base, {"plant.m": (0.03, 0.06)}, n=5, seed=int(sys.argv[2]))  # not the same
with pytest.raises(ValueError, match="process 1 has another batch, config or chunking"):
    fj.simulate_batch(other, CONFIG)
result = fj.simulate_batch(BATCH, CONFIG, series=True, chunk_size=2, checkpoint=folder + "/c.npz")
np.savez(f"{folder}/r{jax.process_index()}.npz", *jax.tree_util.tree_leaves(result))
"""
)


@pytest.mark.slow
def test_every_process_gets_every_row_of_a_batch_with_series(tmp_path):
    # 5 scenarios in chunks of 2: process 0 runs chunks 0, 1; process 1 chunk 2 (padded)
    # and a chunk of copies of the last scenario, dropped.
    address, batch = fj.local_coordinator(), {}
    exec(SETUP, batch)
    fj.run_local_processes(
        [[sys.executable, "-c", WORKER, address, str(i), str(tmp_path)] for i in range(2)]
    )
    single = fj.simulate_batch(batch["BATCH"], batch["CONFIG"], series=True, chunk_size=2)
    want = [np.asarray(leaf) for leaf in jax.tree_util.tree_leaves(single)]
    for rank in range(2):
        with np.load(tmp_path / f"r{rank}.npz") as got:
            for i, leaf in enumerate(want):
                assert got[f"arr_{i}"].tobytes() == leaf.tobytes(), (rank, i)
                assert got[f"arr_{i}"].dtype == leaf.dtype and got[f"arr_{i}"].shape == leaf.shape
        with np.load(tmp_path / f"c.process{rank}-of-2.npz") as checkpoint:
            assert int(checkpoint["n_chunks"]) == 2


SEARCH = """
import flexjax as fj, tuning as tu
base = fj.preset("paper")
CONFIG = fj.Config(surface="pd_mu", fractional="soe", horizon=0.5, t_c=0.2, t_p=0.3,
                   t_steady=0.4)
SCENARIOS = fj.sample(base, {"plant.m": (0.03, 0.06), "environment.k_e": (10, 1e3)}, n=3,
                      seed=2).params
SPACE = tu.Space.create()
OBJECTIVE = tu.Objective(SPACE, CONFIG, SCENARIOS)

def run(checkpoint=None, share=False):
    return tu.search(OBJECTIVE, SPACE.from_params(base), 90, tu.CMAES(popsize=10, seed=1),
                     members_per_call=3, share_processes=share, progress=False,
                     checkpoint=checkpoint)
"""
SEARCH_WORKER = (
    """
import sys, json, jax
import flexjax as fj
fj.start_processes(sys.argv[1], num_processes=2, process_id=int(sys.argv[2]))
jax.config.update("jax_enable_x64", True)
"""
    + SEARCH
    + """
r = run(sys.argv[3] + "/c.npz", share=True)
json.dump({"z": r.z.tolist(), "J": r.J, "history": [h["J"] for h in r.history]},
          open(f"{sys.argv[3]}/s{jax.process_index()}.json", "w"))
"""
)


@pytest.mark.slow
def test_search_population_over_two_processes_equals_one_process(tmp_path):
    """A robust CMA-ES population of 10 members x 3 scenarios in calls of 3 members: over
    two processes (calls 0, 1 and 2, 3 (padded)) every step equals the one-process run with
    the same members_per_call, bit for bit; each process keeps its own checkpoint."""
    address, space = fj.local_coordinator(), {}
    fj.run_local_processes(
        [[sys.executable, "-c", SEARCH_WORKER, address, str(i), str(tmp_path)] for i in range(2)]
    )
    exec(SEARCH, space)
    single = space["run"]()
    assert len(single.history) == 3  # 90 simulations: 3 populations of 30
    for rank in range(2):
        got = json.loads((tmp_path / f"s{rank}.json").read_text())
        assert got["J"] == single.J and got["z"] == single.z.tolist()
        assert got["history"] == [h["J"] for h in single.history]
        assert (tmp_path / f"c.process{rank}-of-2.npz").exists()
    with pytest.raises(ValueError, match="members_per_call = 0; allowed"):
        tu = space["tu"]
        tu.search(space["OBJECTIVE"], np.zeros(6), 90, tu.CMAES(), members_per_call=0)


def children(pid: int, n: int) -> dict[int, int]:
    """``{process id: pid}`` of the ``n`` workers that the launcher ``pid`` started."""
    listing = Path(f"/proc/{pid}/task/{pid}/children")
    deadline = time.monotonic() + TIMEOUT
    roles: dict[int, int] = {}
    while len(roles) < n and time.monotonic() < deadline:
        for child in map(int, listing.read_text().split()):
            argv = Path(f"/proc/{child}/cmdline").read_bytes().decode().split("\0")
            if "--process-id" in argv:  # exec'ed: the worker's own command line
                roles[int(argv[argv.index("--process-id") + 1])] = child
        time.sleep(0.005)
    return roles


def gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


@pytest.mark.slow
@pytest.mark.skipif(not Path(f"/proc/{os.getpid()}/task").is_dir(), reason="needs Linux /proc")
def test_killed_worker_is_one_error_line_and_the_rerun_resumes(tmp_path, monkeypatch):
    work, ref = folder(tmp_path, "work"), folder(tmp_path, "ref")
    argv = [*STATUSES, "--checkpoint", "ck.npz", "--local-processes", "2"]
    # the rerun loads the executables compiled by the first run (compile time only)
    env = {**os.environ, "JAX_COMPILATION_CACHE_DIR": str(tmp_path / "cache")}
    with flexjax([*argv, "--no-progress"], work, env=env) as launcher:
        workers = children(launcher.pid, 2)
        checkpoints = [work / f"ck.process{i}-of-2.npz" for i in range(2)]
        while not all(c.exists() for c in checkpoints) and launcher.poll() is None:
            time.sleep(0.005)
        os.kill(workers[1], signal.SIGKILL)  # it cannot have exited: process 0 is not done
        code, out, err = finish(launcher)
    assert (code, out) == (2, "")
    assert err == "flexjax robustness: error: process 1 of 2 was killed by SIGKILL\n"
    assert all(gone(pid) for pid in workers.values())  # process 0 was killed too
    for checkpoint in checkpoints:
        with np.load(checkpoint) as data:
            assert int(data["n_chunks"]) >= 1
    # the rerun reads back what each process had finished
    code, out, err = finish(flexjax(argv, work, env=env))
    assert code == 0, err
    assert "(from checkpoint)" in err
    # one process, no checkpoint: the same files
    monkeypatch.chdir(ref)
    assert cli.main([*STATUSES, "--checkpoint", "none", "--no-progress"]) == 0
    for name in ("r.json", "r.csv"):
        assert (work / name).read_bytes() == (ref / name).read_bytes(), name
    statuses = (ref / "r.csv").read_text()
    assert ",ok," in statuses and ",saturated," in statuses and ",diverged," in statuses


STUDY = ["tune-study", "--json", "s.json", "--problems", "nominal_pd_mu", "--methods", "random",
         "adam", "--seeds", "2", "--budget-scale", "0.02", "--reference-factor", "0",
         "--no-progress"]  # fmt: skip


@pytest.mark.slow
def test_tune_study_seeds_over_two_processes_equal_one_process(tmp_path):
    """The runs of a study are shared out (run r to process r % N) and gathered: every run
    of two processes equals the run of one process bit for bit (J, gains, simulations);
    process 0 writes the study, the per-process files are gone, and a rerun with --resume
    runs nothing again."""
    one, two = folder(tmp_path, "one"), folder(tmp_path, "two")
    code, _, err = finish(flexjax(STUDY, one))
    assert code == 0, err
    code, _, err = finish(flexjax([*STUDY, "--local-processes", "2"], two))
    assert code == 0, err
    a, b = (json.loads((f / "s.json").read_text()) for f in (one, two))
    assert b["run"]["processes"] == 2 and a["run"]["processes"] == 1
    runs_a = a["problems"]["nominal_pd_mu"]["methods"]
    runs_b = b["problems"]["nominal_pd_mu"]["methods"]
    assert set(runs_a) == set(runs_b) == {"random", "adam"}
    for method, slot in runs_a.items():
        assert [r["seed"] for r in slot["runs"]] == [0, 1]
        for ra, rb in zip(slot["runs"], runs_b[method]["runs"]):
            assert (ra["J"], ra["sims"], ra["gains"]) == (rb["J"], rb["sims"], rb["gains"])
    assert not list(two.glob("s.process*"))
    code, _, err = finish(flexjax([*STUDY, "--local-processes", "2", "--resume"], two))
    assert code == 0, err
    again = json.loads((two / "s.json").read_text())["problems"]["nominal_pd_mu"]["methods"]
    assert [r["wall_s"] for r in again["random"]["runs"]] == [
        r["wall_s"] for r in runs_b["random"]["runs"]
    ]


def test_launcher_kills_the_others_and_names_the_failed_process(tmp_path, capsys):
    waiting = f"import os, time; open({str(tmp_path / 'p')!r}, 'w').write(str(os.getpid()))"
    waiting += "; print('started', flush=True); time.sleep(120)"
    failing = "import os, sys, time\nwhile not os.path.exists(sys.argv[1]): time.sleep(0.01)\n"
    failing += "print('noise', file=sys.stderr); sys.exit('process-specific trouble')"
    start = time.monotonic()
    with pytest.raises(ChildProcessError) as info:
        fj.run_local_processes(
            [[sys.executable, "-c", waiting], [sys.executable, "-c", failing, str(tmp_path / "p")]]
        )
    assert str(info.value) == "process 1 of 2 exited with code 1: process-specific trouble"
    assert time.monotonic() - start < 60  # the sleeper was not waited for
    assert gone(int((tmp_path / "p").read_text()))
    captured = capsys.readouterr()
    assert captured.out == "started\n" and "noise" not in captured.err  # process 0's only


def test_sigterm_to_the_launcher_kills_its_processes(tmp_path):
    sleeper = (
        "import os, sys, time; open(sys.argv[1], 'w').write(str(os.getpid())); time.sleep(120)"
    )
    script = "import sys, flexjax as fj\n"
    script += f"fj.run_local_processes([[sys.executable, '-c', {sleeper!r}, sys.argv[1]]])"
    pid_file = tmp_path / "p"
    with subprocess.Popen([sys.executable, "-c", script, str(pid_file)]) as launcher:
        while not pid_file.exists() or not pid_file.read_text():
            time.sleep(0.01)
        launcher.send_signal(signal.SIGTERM)
        assert launcher.wait(timeout=60) == 128 + signal.SIGTERM
    assert gone(int(pid_file.read_text()))


def test_launcher_passes_process_0_output_through(capsys):
    speak = "import sys; print('out', sys.argv[1]); print('err', sys.argv[1], file=sys.stderr)"
    fj.run_local_processes([[sys.executable, "-c", speak, str(i)] for i in range(3)])
    captured = capsys.readouterr()
    assert (captured.out, captured.err) == ("out 0\n", "err 0\n")


def test_process_0_error_is_reported_once(capsys):
    fail = "import sys; print('progress', file=sys.stderr); sys.exit('bad input')"
    with pytest.raises(ChildProcessError, match="^process 0 of 2 exited with code 1: bad input$"):
        fj.run_local_processes([[sys.executable, "-c", fail]] * 2)
    assert capsys.readouterr().err == "progress\n"


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--local-processes", "2", "--coordinator", "127.0.0.1:1"], "--local-processes with"),
        (["--coordinator", "127.0.0.1:1"], "--coordinator without --num-processes"),
        (["--num-processes", "2", "--process-id", "0"], "--num-processes without --coordinator"),
        (["--coordinator", "127.0.0.1:1", "--num-processes", "2", "--process-id", "2"],
         "--process-id 2; allowed: 0-1"),
        (["--coordinator", "127.0.0.1", "--num-processes", "2", "--process-id", "0"],
         "argument --coordinator: '127.0.0.1'; allowed: HOST:PORT"),
        (["--coordinator", "h:0", "--num-processes", "2", "--process-id", "0"],
         "port in 1-65535"),
        (["--local-processes", "0"], "argument --local-processes: '0'"),
        (["--local-processes", "2", "--surface", "nope"], "Config.surface = 'nope'"),
        (["--local-processes", "2", "--out", "{tmp}"], ": is a folder; allowed: a file path"),
    ],
)  # fmt: skip
def test_bad_process_options_fail_before_any_process(extra, message, capsys, tmp_path):
    extra = [str(tmp_path) if a == "{tmp}" else a for a in extra]
    argv = ["robustness", "--n", "4", "--horizon", "0.1", "--checkpoint", "none", *extra]
    if "--out" not in extra:
        argv += ["--out", str(tmp_path / "r.json")]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err
    assert not list(tmp_path.iterdir())


def test_figure_commands_take_the_process_options():
    args = cli.build_parser(["fig9"]).parse_args(["fig9", "--local-processes", "2"])
    assert args.local_processes == 2 and args.coordinator is None


def test_one_process_helpers():
    assert fj.process_checkpoint("a/ck.npz") == Path("a/ck.npz")
    assert fj.is_main_process()
    fj.sync_processes("nothing to wait for")
    tree = {"x": np.arange(3)}
    assert fj.gather_rows(tree) is tree
    assert fj.start_processes("127.0.0.1:1", num_processes=1, process_id=0) is False
    assert fj.check_coordinator("node-7.cluster:8476") == ("node-7.cluster", 8476)
    with pytest.raises(ValueError, match="process_id = 2; allowed: an integer in 0-1"):
        fj.start_processes("127.0.0.1:1", num_processes=2, process_id=2)
    with pytest.raises(ValueError, match="already|before the first JAX computation"):
        fj.start_processes("127.0.0.1:1", num_processes=2, process_id=0)  # JAX is running
    assert options.without_option(["a", "--local-processes", "2", "b"], "--local-processes") == [
        "a", "b"
    ]  # fmt: skip
    assert options.without_option(["--local-processes=2", "b"], "--local-processes") == ["b"]
