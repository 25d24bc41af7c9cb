"""tuning: gradients against central differences, bounds for any z, a short optimisation,
bitwise resume (in process and after SIGKILL of a subprocess), no recompilation, divergence
handling, and the derivative-free baselines within their budget.

Short horizons keep it fast: 1 s with the wall moved to theta_d(0.45 s) = 1 deg, so contact,
detection and force regulation all happen inside the run (t_c = 0.5, t_p = 0.7 s).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import flexjax as fj
import tuning as tu

ROOT = Path(__file__).resolve().parents[1]
SHORT = dict(horizon=1.0, t_c=0.5, t_p=0.7, t_steady=0.9)
WALL = math.radians(1.0)  # theta_d(0.45 s): contact detected at ~0.6 s


def short_base() -> fj.Params:
    base = fj.preset("paper")
    return base.replace(environment=base.environment.replace(theta_c=WALL))


@pytest.fixture(scope="module")
def smooth():
    """PD^mu on the smoothed model (short memory: 200 samples), the six default tunables."""
    config = tu.smoothed(fj.Config(surface="pd_mu", history_length=200, **SHORT))
    space = tu.Space.create()
    base = short_base()
    return tu.Objective(space, config, base), space.from_params(base)


def test_gradient_matches_central_differences(smooth):
    """Forward-mode autodiff against central differences in z, on the smoothed model.

    Central differences err by h^2 J'''/6 (truncation) + eps J / h (roundoff). Measured on this
    objective: relative error 3e-6 at h = 1e-3 and 3e-8 at h = 1e-4 (the h^2 law), roundoff
    ~1e-11 at h = 1e-4. So 1e-6 at h = 1e-4 leaves a 30x margin, while an error in the
    derivative of any block (a dropped term of 1e-4 relative) would fail it.
    """
    objective, z0 = smooth
    value, grad, aux = objective.jitted.value_and_grad(z0)
    assert int(aux["n_invalid"]) == 0 and int(aux["status"][0]) == fj.OK
    assert 0.45 < float(aux["t_contact_s"][0]) < 0.7  # contact inside the run, before t_p
    grad = np.asarray(grad)
    assert np.all(grad != 0)

    def J(z):
        return float(objective.jitted.value(z)[0])

    assert J(z0) == pytest.approx(float(value), rel=1e-14)
    for h, rtol in ((1e-4, 1e-6), (1e-3, 1e-4)):
        fd = np.array([(J(z0 + h * e) - J(z0 - h * e)) / (2 * h) for e in np.eye(z0.size)])
        np.testing.assert_allclose(grad, fd, rtol=rtol, atol=1e-12)


def test_bounds_hold_for_any_z():
    """Extreme unconstrained values stay in the boxes: Lyapunov (46), (0, 1) orders,
    dp/dsigma * T <= 0.5, and flexjax's own validation accepts them."""
    dt = 1e-3
    space = tu.Space.create(extras=tu.EXTRA_NAMES, tie_L=False, dt=dt)
    rng = np.random.default_rng(0)
    zs = [np.full(space.dim, v) for v in (-np.inf, -1e300, -800.0, -40.0, 0.0, 40, 1e300, np.inf)]
    zs += list(rng.normal(scale=1e3, size=(20, space.dim)))
    base = fj.preset("paper")
    for z in zs:
        values = space.values_float(z)
        for b in space.bounds:
            assert b.low <= values[b.name] <= b.high, (b.name, z[0], values[b.name])
        assert values["k_s"] > 0.5
        assert values["L_free"] > 1 and values["L_contact"] > 1
        assert values["L_free"] * dt <= 0.5 and values["L_contact"] * dt <= 0.5
        assert 0 < values["mu"] < 1 and 0 < values["lam"] < 1
        params = space.apply(z, base)
        fj.check_lyapunov(params.gains)
        # Rebuilding from plain floats runs flexjax's range validation.
        fj.Gains(**{f: float(getattr(params.gains, f)) for f in fj.Gains.field_names})
        fj.Impedance(**{f: float(getattr(params.impedance, f)) for f in fj.Impedance.field_names})
    # Inverse map: Table II round-trips; a value outside its box is refused.
    z0 = space.from_params(base)
    assert space.values_float(z0)["S_p"] == pytest.approx(5.0, rel=1e-14)
    with pytest.raises(ValueError, match="k_s"):
        space.from_values({"k_s": 0.5})
    with pytest.raises(ValueError, match="max_LT"):
        tu.Space.create(max_LT=2.0)
    with pytest.raises(ValueError, match="Lyapunov"):
        tu.Space.create(boxes={"k_s": (0.4, 10.0)})


def test_short_optimisation_decreases_J_without_recompiling(smooth, tmp_path):
    objective, z0 = smooth
    start = float(objective.jitted.value(z0)[0])
    result = tu.optimize(objective, z0, tu.Settings(iters=8), progress=False)
    assert result.n_iters == 8 and result.stopped == "iterations"
    assert result.J < start * (1 - 1e-3), (result.J, start)
    assert result.history[0]["J"] == pytest.approx(start, rel=1e-14)
    # One trace of the gradient for the module (shared with the FD test), one of the update
    # per optimize call, whatever the number of iterations.
    assert objective.jitted.builds["value_and_grad"] == 1
    assert result.n_traces <= 2
    again = tu.optimize(objective, z0, tu.Settings(iters=3), progress=False)
    assert again.n_traces == 1  # the update only: the gradient was not traced again
    assert objective.jitted.builds["value_and_grad"] == 1


def test_resume_equals_uninterrupted_run(smooth, tmp_path):
    objective, z0 = smooth
    settings = tu.Settings(iters=6)
    full = tu.optimize(objective, z0, settings, checkpoint=tmp_path / "a.npz", progress=False)

    def interrupt(row):
        if row["iter"] == 2:
            raise KeyboardInterrupt  # as Ctrl-C right after the checkpoint of iteration 2

    with pytest.raises(KeyboardInterrupt):
        tu.optimize(objective, z0, settings, checkpoint=tmp_path / "b.npz",
                    progress=False, on_iteration=interrupt)  # fmt: skip
    _, record = tu.load_checkpoint(tmp_path / "b.npz")
    assert record["it"] == 3
    resumed = tu.optimize(objective, z0, settings, checkpoint=tmp_path / "b.npz", resume=True,
                          progress=False)  # fmt: skip
    assert resumed.z.tobytes() == full.z.tobytes()
    assert resumed.z_last.tobytes() == full.z_last.tobytes()
    assert resumed.J == full.J and resumed.n_sims == full.n_sims
    strip = [{k: v for k, v in r.items() if k != "wall_s"} for r in full.history]
    assert [{k: v for k, v in r.items() if k != "wall_s"} for r in resumed.history] == strip
    # A finished run resumes to the same result without new iterations.
    done = tu.optimize(objective, z0, settings, checkpoint=tmp_path / "b.npz", resume=True,
                       progress=False)  # fmt: skip
    assert done.z.tobytes() == full.z.tobytes() and len(done.history) == 6
    # A checkpoint of another run is refused.
    with pytest.raises(ValueError, match="another run"):
        tu.optimize(objective, z0, tu.Settings(iters=7), checkpoint=tmp_path / "b.npz",
                    resume=True, progress=False)  # fmt: skip


def test_interrupted_write_keeps_the_last_checkpoint(tmp_path, monkeypatch):
    path = tmp_path / "c.npz"
    tu.save_checkpoint(path, {"z": np.arange(3.0)}, {"it": 1})

    def broken(fh, **arrays):
        fh.write(b"partial")
        raise KeyboardInterrupt

    monkeypatch.setattr(np, "savez", broken)
    with pytest.raises(KeyboardInterrupt):
        tu.save_checkpoint(path, {"z": np.zeros(3)}, {"it": 2})
    monkeypatch.undo()
    arrays, record = tu.load_checkpoint(path)
    assert record["it"] == 1 and arrays["z"].tolist() == [0.0, 1.0, 2.0]
    assert [p.name for p in tmp_path.iterdir()] == ["c.npz"]  # no temporary file left


SCRIPT = textwrap.dedent(
    """
    import json, sys, time
    import jax
    jax.config.update("jax_enable_x64", True)
    import flexjax as fj, tuning as tu
    checkpoint, resume, pause = sys.argv[1], sys.argv[2] == "1", float(sys.argv[3])
    config = fj.Config(surface="pd", horizon=1.0, t_c=0.5, t_p=0.7, t_steady=0.9)
    space = tu.Space.create(["S_p", "S_d", "k_s"])
    base = fj.preset("paper")
    objective = tu.Objective(space, config, base)
    z0 = space.from_params(base)
    r = tu.optimize(objective, z0, tu.Settings(iters=8), checkpoint=checkpoint, resume=resume,
                    progress=False, on_iteration=lambda row: time.sleep(pause))
    print(json.dumps({"z": [v.hex() for v in r.z.tolist()], "J": r.J.hex(),
                      "J_hist": [row["J"].hex() for row in r.history], "n_sims": r.n_sims}))
    """
)


def _script(args, cache, **kwargs):
    env = {**os.environ, "JAX_COMPILATION_CACHE_DIR": str(cache),
           "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0",
           "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES": "0",
           "XLA_PYTHON_CLIENT_PREALLOCATE": "false"}  # fmt: skip
    return subprocess.Popen([sys.executable, "-c", SCRIPT, *args], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            **kwargs)  # fmt: skip


@pytest.mark.slow
def test_resume_after_killing_a_subprocess(tmp_path):
    """SIGKILL a tuning process right after its first checkpoint; the resumed run equals an
    uninterrupted one bit for bit. (The persistent compilation cache only saves compile time
    in the second and third processes.)"""
    cache, ckpt = tmp_path / "jax_cache", tmp_path / "killed.npz"
    proc = _script([str(ckpt), "0", "0.4"], cache)
    deadline = time.monotonic() + 240
    while not ckpt.exists():
        assert proc.poll() is None, proc.communicate()[1][-2000:]
        assert time.monotonic() < deadline, "no checkpoint within 240 s"
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate()
    _, record = tu.load_checkpoint(ckpt)
    assert 1 <= record["it"] < 8  # killed mid-run
    outs = []
    for args in ([str(ckpt), "1", "0"], [str(tmp_path / "whole.npz"), "0", "0"]):
        p = _script(args, cache)
        out, err = p.communicate(timeout=240)
        assert p.returncode == 0, err[-2000:]
        outs.append(json.loads(out.strip().splitlines()[-1]))
    resumed, whole = outs
    assert resumed == whole


def test_divergent_scenarios_are_penalised_not_averaged():
    """A batch where one scenario diverges (a tiny divergence angle that only the moving arm
    passes): J uses the penalty for it, the count is reported, the gradient stays finite and
    is the other scenario's alone."""
    config = fj.Config(surface="pd", divergence_angle=0.05, **SHORT)
    space = tu.Space.create(["S_p", "k_s"])
    base = short_base()
    batch = fj.grid(base, {"plant.K": [0.21, 1e-4]})  # K = 1e-4 V: the arm barely moves
    objective = tu.Objective(space, config, batch.params, penalty=50.0)
    z0 = space.from_params(base)
    value, grad, aux = objective.jitted.value_and_grad(z0)
    assert np.asarray(aux["status"])[0] == fj.DIVERGED != np.asarray(aux["status"])[1]
    assert int(aux["n_invalid"]) == 1
    assert np.all(np.isfinite(np.asarray(grad))) and np.any(np.asarray(grad) != 0)
    # The same compiled function on two copies of the valid scenario: its J and gradient.
    twice = tu.Objective(
        space, config, fj.grid(base, {"plant.K": [1e-4, 1e-4]}).params, penalty=50.0
    )
    assert twice.jitted.shared is objective.jitted.shared
    v1, g1, aux1 = twice.jitted.value_and_grad(z0)
    assert int(aux1["n_invalid"]) == 0
    assert float(value) == pytest.approx(0.5 * (50.0 + float(v1)), rel=1e-12)
    np.testing.assert_allclose(np.asarray(grad), 0.5 * np.asarray(g1), rtol=1e-10)


def test_baselines_respect_the_budget(smooth):
    pytest.importorskip("cma")
    objective, z0 = smooth
    calls = []
    jitted = objective.jitted
    population = jitted.population

    def counting(Z):
        calls.append(np.shape(Z)[0] * objective.n_scenarios)
        return population(Z)

    jitted.population = counting
    try:
        for method in (tu.CMAES(popsize=4, seed=3), tu.RandomSearch(popsize=4, seed=3)):
            calls.clear()
            r = tu.search(objective, z0, 30, method, progress=False)
            assert sum(calls) == r.n_sims == 28  # 7 populations of 4; an 8th would exceed 30
            assert r.J <= r.history[0]["J"] and len(r.history) == 7
            again = tu.search(objective, z0, 30, method, progress=False)
            assert again.z.tobytes() == r.z.tobytes()  # deterministic for a seed
        # a budget below one population is refused, not a run of no simulation
        with pytest.raises(ValueError, match=r"budget = 3: cma-es needs at least 4 simulations"):
            tu.search(objective, z0, 3, tu.CMAES(popsize=4), progress=False)
    finally:
        jitted.population = population


def test_aggregations():
    costs = jnp.asarray([1.0, 2.0, 4.0, 3.0])
    assert float(tu.aggregate(costs, "mean")) == 2.5
    assert float(tu.aggregate(costs, "cvar", alpha=0.5)) == 3.5  # mean of the worst two
    soft = [float(tu.aggregate(costs, "smoothmax", tau=t)) for t in (100.0, 1.0, 0.01)]
    assert 2.5 < soft[0] < soft[1] < soft[2] <= 4.0  # from the mean (tau -> inf) to the max
    assert soft[0] == pytest.approx(2.5, rel=1e-2) and soft[2] == pytest.approx(4.0, rel=1e-2)
    with pytest.raises(ValueError, match="aggregation"):
        tu.Objective(tu.Space.create(), fj.Config(), fj.preset(), aggregation="median")


@pytest.mark.parametrize(
    "content", [b"PK\003\004x", b"x\n", b"", b"\x93NUMPY"], ids=["zip", "text", "empty", "npy"]
)
def test_corrupt_checkpoint_is_a_value_error_naming_it(smooth, tmp_path, content):
    objective, z0 = smooth
    path = tmp_path / "bad.npz"
    path.write_bytes(content)
    for call in (
        lambda: tu.load_checkpoint(path),
        lambda: tu.optimize(objective, z0, tu.Settings(iters=2), checkpoint=path, resume=True,
                            progress=False),
        lambda: tu.search(objective, z0, 8, tu.RandomSearch(popsize=4), checkpoint=path,
                          resume=True, progress=False),
    ):  # fmt: skip
        with pytest.raises(ValueError, match="bad.npz") as info:
            call()
        assert "start over" in str(info.value)
    # An NPZ that is not a tuning checkpoint (no record) is refused the same way.
    np.savez(path, z=np.zeros(3))
    with pytest.raises(ValueError, match="bad.npz.*not a tuning checkpoint"):
        tu.load_checkpoint(path)


def test_search_checkpoint_of_another_search_is_refused(smooth, tmp_path):
    """The CMA-ES checkpoint carries the fingerprint of the method's settings (popsize, step,
    seed), the objective and the start, and the budget: any change is refused, naming the
    file; the same search resumes to the uninterrupted result."""
    pytest.importorskip("cma")
    objective, z0 = smooth
    path = tmp_path / "cma.npz"
    whole = tu.search(objective, z0, 12, tu.CMAES(popsize=4, seed=3), progress=False)
    first = tu.search(objective, z0, 8, tu.CMAES(popsize=4, seed=3), checkpoint=path,
                      progress=False)  # fmt: skip
    assert first.n_sims == 8
    for method, budget in (
        (tu.CMAES(popsize=8, seed=3), 12),
        (tu.CMAES(popsize=4, seed=4), 12),
        (tu.CMAES(popsize=4, sigma0=0.3, seed=3), 12),
        (tu.RandomSearch(popsize=4, seed=3), 12),
        (tu.CMAES(popsize=4, seed=3), 12),  # the budget differs from the checkpoint's 8
    ):
        with pytest.raises(ValueError, match="cma.npz belongs to another run") as info:
            tu.search(objective, z0, budget, method, checkpoint=path, resume=True,
                      progress=False)  # fmt: skip
        assert "--fresh" in str(info.value)
    other = tu.Objective(objective.space, objective.config, objective.params, weight=2.0)
    with pytest.raises(ValueError, match="another run"):
        tu.search(other, z0, 8, tu.CMAES(popsize=4, seed=3), checkpoint=path, resume=True,
                  progress=False)  # fmt: skip
    with pytest.raises(ValueError, match="another run"):
        tu.check_checkpoint(path, objective, z0, tu.CMAES(popsize=8, seed=3))
    tu.check_checkpoint(path, objective, z0, tu.CMAES(popsize=4, seed=3))  # the same: fine
    again = tu.search(objective, z0, 8, tu.CMAES(popsize=4, seed=3), checkpoint=path,
                      resume=True, progress=False)  # fmt: skip
    assert again.z.tobytes() == first.z.tobytes() and again.history == first.history

    def timeless(rows):  # the rows' wall_s differ between runs
        return [{k: v for k, v in row.items() if k != "wall_s"} for row in rows]

    assert len(whole.history) == 3 and timeless(whole.history[:2]) == timeless(first.history)


def test_search_methods_validate_their_settings():
    for bad, field in (
        (lambda: tu.CMAES(popsize=0), "CMAES.popsize"),
        (lambda: tu.CMAES(popsize=1), "CMAES.popsize"),
        (lambda: tu.CMAES(seed=-1), "CMAES.seed"),
        (lambda: tu.CMAES(sigma0=0.0), "CMAES.sigma0"),
        (lambda: tu.RandomSearch(popsize=0), "RandomSearch.popsize"),
        (lambda: tu.RandomSearch(step=float("nan")), "RandomSearch.step"),
    ):
        with pytest.raises(ValueError, match=field):
            bad()
    assert tu.CMAES(popsize=np.int64(4)).popsize == 4


def test_step_check_halves_the_plant_step_and_reports_the_controller_period():
    """The plant step halved is the same arm (the hybrid plant converged: J moves by ~1e-10,
    well within the 1e-4 every tuned set must pass); the controller period halved is another
    controller, whose J differs by more (reported, not required)."""
    space = tu.Space.create()
    config = fj.Config(fractional="soe", horizon=4.0, t_c=3.0, t_p=3.5, t_steady=3.8)
    check = tu.step_check(space, space.from_params(fj.preset("paper")), fj.preset("paper"), config)
    assert check["passed"] and check["tolerance"] == tu.PLANT_STEP_TOLERANCE == 1e-4
    assert check["plant"]["rel_change"] < 1e-8
    assert check["max_rel_change"] == check["plant"]["rel_change"]
    assert check["controller"]["rel_change"] > 100 * check["plant"]["rel_change"]


def test_a_later_run_loads_the_objectives_programs_and_gets_the_same_bits(smooth):
    """The population program is stored on disk by its first build; a later run (a new
    shared entry, as in a new process) loads it, traces nothing, and gives the same values
    bit for bit."""
    from tuning import _objective

    objective, z0 = smooth
    Z = np.stack([z0, z0 + 0.05])
    first = objective.jitted.population(Z)
    _objective._SHARED.clear()
    later = dataclasses.replace(objective)  # a new objective: a new cached ``jitted``
    again = later.jitted.population(Z)
    assert later.jitted.shared._traces["population"] == 0
    assert later.jitted.builds["population"] == 1  # loaded
    for a, b in zip(jax.tree.leaves(first), jax.tree.leaves(again)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_a_population_is_split_in_parts_of_at_least_16_rows_one_per_core():
    from tuning import _threads

    assert _threads.parts_of(32, cores=2) == 2 and _threads.parts_of(24, cores=2) == 1
    assert _threads.parts_of(48, cores=4) == 3 and _threads.parts_of(31, cores=2) == 1


@pytest.mark.slow  # compiles widths 16 and 32 of its own (8.8 s on 2 cores)
def test_a_wide_population_in_threads_is_the_one_call_bit_for_bit(smooth):
    """tuning/_threads.py: the rows of a population split over two threads give what one
    call of all the rows gives (each part by the same program at the part's width)."""
    from tuning import _threads

    objective, z0 = smooth
    rng = np.random.default_rng(0)
    Z = z0 + 0.05 * rng.standard_normal((32, z0.size))
    one = jax.device_get(objective.jitted.population(Z))
    values, aux = _threads.population(objective, Z, parts=2)
    np.testing.assert_array_equal(values, np.asarray(one[0]))
    for key in aux:
        np.testing.assert_array_equal(aux[key], np.asarray(one[1][key]))
