"""Fault injection: a checkpointed sweep (``flexjax robustness``) and a tuning run
(``tuning.optimize`` then ``tuning.search`` with CMA-ES) are killed with SIGKILL at several
seeded random moments -- while compiling, between and inside checkpoint writes, while writing
the report -- and rerun until they complete. The results must equal an uninterrupted run's
bit for bit, and no temporary file may be left in the folder.

The moments: wait until this process has (re)written its checkpoints ``after`` times
(0: not yet), then a random delay, then SIGKILL. A persistent compilation cache keeps the
reruns short (it changes compile time only, never results).
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

import tuning as tu

ROOT = Path(__file__).resolve().parents[1]
TIMEOUT = 240  # s, per process

SWEEP = ["-m", "experiments", "robustness", "--n", "12", "--chunk-size", "2", "--horizon", "2"]
SWEEP += ["--checkpoint", "ck.npz", "--out", "r.json", "--no-progress"]

TUNING = textwrap.dedent(
    """
    import json, sys
    import jax
    jax.config.update("jax_enable_x64", True)
    import flexjax as fj, tuning as tu
    config = fj.Config(surface="pd", horizon=1.0, t_c=0.5, t_p=0.7, t_steady=0.9)
    space = tu.Space.create(["S_p", "S_d", "k_s"])
    base = fj.preset("paper")
    objective = tu.Objective(space, config, base)
    z0 = space.from_params(base)
    r = tu.optimize(objective, z0, tu.Settings(iters=8), checkpoint="tuned.npz", resume=True,
                    progress=False)
    c = tu.search(objective, z0, r.n_sims, tu.CMAES(popsize=4, seed=1),
                  checkpoint="cmaes.npz", resume=True, progress=False)
    hexed = lambda values: [float(v).hex() for v in values]
    strip = lambda rows: [{k: v for k, v in row.items() if k != "wall_s"} for row in rows]
    json.dump({"z": hexed(r.z), "z_last": hexed(r.z_last), "J": float(r.J).hex(),
               "history": strip(r.history), "cma_z": hexed(c.z), "cma_J": float(c.J).hex(),
               "cma_history": strip(c.history), "n_sims": [r.n_sims, c.n_sims]},
              open("result.json", "w"))
    """
)
TUNING_CHECKPOINTS = ("tuned.npz", "cmaes.npz")


def _start(args: list[str], folder: Path, cache: Path, session: bool = False) -> subprocess.Popen:
    """``python args`` in ``folder`` with the shared compilation cache (``session``: in a
    process group of its own, so that it and the processes it starts can be killed at once)."""
    env = {**os.environ, "JAX_COMPILATION_CACHE_DIR": str(cache),
           "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0",
           "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES": "0",
           "XLA_PYTHON_CLIENT_PREALLOCATE": "false", "PYTHONPATH": str(ROOT)}  # fmt: skip
    return subprocess.Popen([sys.executable, *args], cwd=folder, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=session)  # fmt: skip


def _stamps(folder: Path, names) -> tuple:
    return tuple(os.stat(folder / n).st_mtime_ns if (folder / n).exists() else None for n in names)


def _kill_when(proc, written, delay: float, *, poll_s: float, what: str, group=False) -> bool:
    """Once ``written()`` (checked every ``poll_s`` s; ``what``: the failure if it is not
    within ``TIMEOUT``), wait ``delay`` s and SIGKILL ``proc`` (``group``: its whole process
    group) and wait for it. Returns whether it was still running (False: it finished first)."""
    deadline = time.monotonic() + TIMEOUT
    while not written() and proc.poll() is None:
        assert time.monotonic() < deadline, what
        time.sleep(poll_s)
    time.sleep(delay)
    running = proc.poll() is None
    if running:
        (os.killpg if group else os.kill)(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=TIMEOUT)
    return running


def _run_and_kill(args, folder, cache, checkpoints, *, after: int, delay: float) -> bool:
    """Start a run; once it has written its checkpoints ``after`` times, wait ``delay`` s and
    SIGKILL it. Returns whether it was still running (False: it finished first)."""
    proc = _start(args, folder, cache)
    last, writes = _stamps(folder, checkpoints), 0

    def written() -> bool:
        nonlocal last, writes
        now = _stamps(folder, checkpoints)
        writes += sum(a != b for a, b in zip(now, last))
        last = now
        return writes >= after

    running = _kill_when(proc, written, delay, poll_s=0.001, what="no checkpoint in time")
    assert running or proc.returncode == 0, proc.stderr
    return running


def _complete(args, folder, cache) -> None:
    proc = _start(args, folder, cache)
    _, err = proc.communicate(timeout=TIMEOUT)
    assert proc.returncode == 0, err.decode()[-3000:]


def _kill_plan(rng: random.Random, phases: int) -> list[tuple[int, float]]:
    """(checkpoint writes to wait for, then seconds) of each kill: while importing or
    compiling, twice in the checkpointed loop (inside or between two writes), once more later
    (in the loop, or while the run writes its results); with two checkpointed ``phases``,
    once more after the second phase's first write."""
    plan = [
        (0, rng.uniform(0.3, 2.0)),
        (1, rng.uniform(0.0, 0.03)),
        (1, rng.uniform(0.0, 0.03)),
        (1, rng.uniform(0.05, 1.0)),
    ]
    return plan + [(2, rng.uniform(0.0, 0.03))] * (phases - 1)


def _interrupted_then_completed(tmp_path, args, checkpoints, seed) -> Path:
    """Kill a run as :func:`_kill_plan` draws, rerun it to completion; returns its folder
    after checking that at least three kills hit a running process."""
    cache, folder = tmp_path / "jax_cache", tmp_path / "killed"
    folder.mkdir()
    plan = _kill_plan(random.Random(seed), len(checkpoints))
    hits = [_run_and_kill(args, folder, cache, checkpoints, after=a, delay=d) for a, d in plan]
    assert sum(hits) >= 3, (plan, hits)
    _complete(args, folder, cache)
    return folder


def _reference(tmp_path, args) -> Path:
    folder = tmp_path / "whole"
    folder.mkdir()
    _complete(args, folder, tmp_path / "jax_cache")
    return folder


def _no_temporaries(folder: Path) -> None:
    assert not [p.name for p in folder.rglob(".*.tmp")], sorted(os.listdir(folder))


@pytest.mark.slow
def test_killed_sweep_resumes_bit_for_bit(tmp_path):
    whole = _reference(tmp_path, SWEEP)
    killed = _interrupted_then_completed(tmp_path, SWEEP, ["ck.npz"], seed=14)
    for name in ("r.json", "r.csv"):
        assert (killed / name).read_bytes() == (whole / name).read_bytes(), name
    with np.load(killed / "ck.npz") as a, np.load(whole / "ck.npz") as b:
        assert sorted(a.files) == sorted(b.files)
        for key in a.files:
            assert a[key].dtype == b[key].dtype and a[key].tobytes() == b[key].tobytes(), key
    _no_temporaries(killed)


@pytest.mark.slow
def test_killed_tuning_resumes_bit_for_bit(tmp_path):
    args = ["-c", TUNING]
    whole = _reference(tmp_path, args)
    killed = _interrupted_then_completed(tmp_path, args, TUNING_CHECKPOINTS, seed=41)
    result = json.loads((killed / "result.json").read_text())
    assert result == json.loads((whole / "result.json").read_text())
    grad = tu.gradient_sims("forward", 1, 3)  # the measured cost model's charge
    assert result["n_sims"] == [8 * grad, 8 * grad // 4 * 4]
    assert len(result["cma_history"]) == 8 * grad // 4
    _no_temporaries(killed)


STUDY = ["-m", "experiments", "tune-study", "--json", "s.json", "--seeds", "2", "--problems",
         "nominal_pd_mu", "--methods", "random", "--budget-scale", "0.02",
         "--reference-factor", "0", "--price", "model", "--no-progress"]  # fmt: skip


def _study_runs(folder: Path) -> list:
    """The runs of the study in ``folder`` without their wall clocks."""
    data = json.loads((folder / "s.json").read_text())
    runs = data["problems"]["nominal_pd_mu"]["methods"]["random"]["runs"]
    return [{k: [[row[0], row[2]] for row in v] if k == "trace" else v
             for k, v in r.items() if k != "wall_s"} for r in runs]  # fmt: skip


def _kill_group_after_write(args, folder, cache, watched, delay: float) -> bool:
    """Start ``args`` in a session of its own; once one of the ``watched`` files (a glob) is
    written, wait ``delay`` s and SIGKILL the whole group (launcher and workers alike)."""
    proc = _start(args, folder, cache, session=True)
    return _kill_when(
        proc,
        lambda: bool(list(folder.glob(watched))),
        delay,
        poll_s=0.005,
        what="nothing written in time",
        group=True,
    )


@pytest.mark.slow
def test_killed_tune_study_resumes_with_another_process_count(tmp_path):
    """tune-study killed (SIGKILL to every process) after its first run was saved, then
    resumed with the other process count: one process after two, two after one. The runs
    equal an uninterrupted study's, and no part file or temporary is left."""
    cache = tmp_path / "jax_cache"
    whole = _reference(tmp_path, STUDY)
    rng = random.Random(23)
    for first, then, watched in ((["--local-processes", "2"], [], "s.process*-of-2.json"),
                                 ([], ["--local-processes", "2"], "s.json")):  # fmt: skip
        folder = tmp_path / f"killed{len(first)}"
        folder.mkdir()
        _kill_group_after_write([*STUDY, *first], folder, cache, watched, rng.uniform(0, 0.5))
        _complete([*STUDY, *then, "--resume"], folder, cache)
        assert _study_runs(folder) == _study_runs(whole), first
        assert not list(folder.glob("s.process*")), sorted(os.listdir(folder))
        _no_temporaries(folder)
