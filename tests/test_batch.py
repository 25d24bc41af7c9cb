"""Batches: vmap equals a loop of single runs, one compile, isolated divergence, chunks."""

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from helpers import rel_err

import flexjax as fj

# A 5 s run still contains contact (3 s) and the e_f window; it halves the cost.
SHORT = dict(horizon=5.0, t_c=3.0, t_p=4.5, t_steady=4.8)


def _single(params, batch, i):
    values = {name: v[i] for name, v in batch.values.items()}
    return fj._batch.scenarios.set_values(params, values)


@pytest.fixture(scope="module")
def mixed_batch():
    base = fj.preset("paper")
    # k_e* = 0.5 diverges (the force loop runs away); the others regulate or settle low.
    batch = fj.grid(base, {"impedance.k_e_star": [10.0, 0.5, 20.0], "plant.m": [0.04, 0.05]})
    return base, batch


def test_batched_equals_loop_of_single_runs(mixed_batch):
    base, batch = mixed_batch
    config = fj.Config(surface="pd_mu", **SHORT)
    result = fj.simulate_batch(batch, config, series=True)
    for i in range(batch.size):
        single = fj.simulate(_single(base, batch, i), config)
        for name in ("theta_l", "theta_t", "theta_r", "F_e", "Gamma_l", "u", "delta_hat"):
            got = np.asarray(getattr(result.series, name))[i]
            want = np.asarray(getattr(single.series, name))
            assert rel_err(got, want) <= 1e-12, (name, i, rel_err(got, want))
        # sigma = S_p e + S_d D^mu e is a difference of GL terms whose absolute sum is ~170x
        # larger than sigma (measured: 24 vs 0.14); batched and single runs sum them in a
        # different order, so sigma's roundoff scales with that absolute sum.
        e = np.asarray(single.series.theta_l - single.series.theta_r)
        weights = np.abs(np.asarray(fj.gl_weights(0.9, e.size)))
        term_scale = config.dt**-0.9 * np.max(np.convolve(weights, np.abs(e))[: e.size])
        sigma_err = np.max(np.abs(np.asarray(result.series.sigma)[i] - single.series.sigma))
        assert sigma_err <= 1e-12 * term_scale
        for name in ("e_p_deg", "e_f_N", "rmsv_V", "f_steady_N", "status"):
            np.testing.assert_allclose(
                np.asarray(getattr(result.metrics, name))[i],
                np.asarray(getattr(single.metrics, name)),
                rtol=1e-12,
            )


def test_divergence_is_flagged_and_isolated(mixed_batch):
    base, batch = mixed_batch
    config = fj.Config(surface="pd")  # the full 10 s: k_e* = 0.5 has diverged by then
    result = fj.simulate_batch(batch, config, series=True)
    status = np.asarray(result.metrics.status)
    k_star = batch.values["impedance.k_e_star"]
    assert np.all(status[k_star == 0.5] == fj.DIVERGED)
    assert np.all(status[k_star != 0.5] != fj.DIVERGED)
    # nothing non-finite anywhere, in the diverged rows or their neighbours
    for leaf in (*result.series, *result.metrics[:-2]):
        arr = np.asarray(leaf, dtype=float)
        if arr is result.metrics.t_contact_s:
            continue
        assert np.all(np.isfinite(arr))
    # the same neighbours without the diverging scenario give the same numbers
    clean = fj.grid(base, {"impedance.k_e_star": [10.0, 20.0], "plant.m": [0.04, 0.05]})
    clean_result = fj.simulate_batch(clean, config)
    keep = k_star != 0.5
    np.testing.assert_array_equal(
        np.asarray(result.metrics.e_f_N)[keep], np.asarray(clean_result.metrics.e_f_N)
    )
    summary = fj.summarize(result.metrics, F_d=20.0)
    assert summary["n_diverged"] == 2 and summary["n"] == 6
    expected_mean = float(np.mean(np.asarray(clean_result.metrics.e_f_N)))
    assert summary["e_f_N"]["mean"] == pytest.approx(expected_mean, rel=1e-12)
    json.dumps(summary)  # plain types only


def test_second_batch_of_same_size_does_not_recompile():
    base = fj.preset("paper")
    config = fj.Config(surface="pd", horizon=0.5, t_c=0.3, t_p=0.4, t_steady=0.45)
    first = fj.grid(base, {"environment.k_e": [50.0, 100.0, 200.0]})
    second = fj.grid(base, {"environment.k_e": [60.0, 110.0, 210.0]})
    fj.simulate_batch(first, config)
    axes, axes_key, _ = fj.batch_axes(first.params)
    import jax

    treedef = jax.tree_util.tree_structure(first.params)
    compiled = fj._batch.batch._compiled(axes_key, treedef, config.primal(), False, ("g", "alpha"))
    before = compiled._cache_size()
    fj.simulate_batch(second, config)
    assert compiled._cache_size() == before == 1


def test_one_compile_for_batches_of_100_256_and_1000():
    """Every batch runs in chunks of one shape (padded), so batches of 100, 256 and 1,000
    scenarios share one executable; and the padded scenarios change nothing."""
    import jax

    base = fj.preset("paper")
    config = fj.Config(surface="pd", horizon=0.05, t_c=0.03, t_p=0.04, t_steady=0.045)
    ranges = {"environment.k_e": (10.0, 1000.0), "plant.m": (0.0375, 0.0625)}
    batches = [fj.sample(base, ranges, n=n, seed=n) for n in (100, 256, 1000)]
    results = [fj.simulate_batch(b, config) for b in batches]
    axes, axes_key, _ = fj.batch_axes(batches[0].params)
    treedef = jax.tree_util.tree_structure(batches[0].params)
    compiled = fj._batch.batch._compiled(axes_key, treedef, config.primal(), False, ("g", "alpha"))
    assert compiled._cache_size() == 1
    for batch, result in zip(batches, results):
        assert result.metrics.rmse.shape == (batch.size,)
    values = {k: v[99] for k, v in batches[0].values.items()}
    alone = fj.simulate(fj._batch.scenarios.set_values(base, values), config)
    assert results[0].metrics.rmse[99] == pytest.approx(float(alone.metrics.rmse), rel=1e-12)


def test_chunked_equals_unchunked():
    base = fj.preset("paper")
    config = fj.Config(surface="pi_lambda_d_mu", horizon=1.0, t_c=0.5, t_p=0.7, t_steady=0.9)
    batch = fj.sample(base, {"plant.m": (0.03, 0.06), "plant.v": (0.8e-3, 1.3e-3)}, n=7, seed=3)
    whole = fj.simulate_batch(batch, config)
    chunked = fj.simulate_batch(batch, config, chunk_size=3)
    # a batch of 7 and chunks of 3 run different matrix-product shapes: last-bit differences
    for a, b in zip(whole.metrics, chunked.metrics):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12)


def test_checkpointed_sweep_resumes_from_finished_chunks(tmp_path):
    base = fj.preset("paper")
    config = fj.Config(surface="pd", horizon=1.0, t_c=0.5, t_p=0.7, t_steady=0.9)
    batch = fj.sample(base, {"environment.k_e": (10.0, 1000.0, "log")}, n=5, seed=1)
    path = str(tmp_path / "sweep.npz")
    full = fj.simulate_batch(batch, config, chunk_size=2, checkpoint=path)
    assert os.path.exists(path)
    # a rerun reads the three finished chunks back instead of recomputing them
    with np.load(path) as data:
        assert int(data["n_chunks"]) == 3
    again = fj.simulate_batch(batch, config, chunk_size=2, checkpoint=path)
    for a, b in zip(full.metrics, again.metrics):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_mismatched_batch_lengths_are_rejected():
    base = fj.preset("paper")
    params = base.replace(
        plant=base.plant.replace(m=np.array([0.04, 0.05])),
        environment=base.environment.replace(k_e=np.array([10.0, 20.0, 30.0])),
    )
    with pytest.raises(ValueError, match="different lengths") as info:
        fj.simulate_batch(params, fj.Config(horizon=0.5, t_c=0.1, t_p=0.2, t_steady=0.3))
    assert "Params.plant.m: 2" in str(info.value)
    assert "Params.environment.k_e: 3" in str(info.value)


def test_sharded_over_four_host_devices_equals_unsharded():
    script = textwrap.dedent(
        """
        import jax, numpy as np
        jax.config.update("jax_enable_x64", True)
        import flexjax as fj
        assert len(jax.devices()) == 4, jax.devices()
        base = fj.preset("paper")
        config = fj.Config(surface="pd_mu", horizon=1.0, t_c=0.5, t_p=0.7, t_steady=0.9)
        batch = fj.sample(base, {"plant.m": (0.03, 0.06), "environment.k_e": (10, 1000)},
                          n=6, seed=0)
        sharded = fj.simulate_batch(batch, config)
        single = fj.simulate_batch(batch, config, devices=jax.devices()[:1])
        for a, b in zip(sharded.metrics, single.metrics):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12)
        print("OK", len(jax.devices()))
        """
    )
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4")
    out = subprocess.run(
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=600
    )
    assert out.returncode == 0, out.stderr[-3000:]
    assert "OK 4" in out.stdout


def test_checkpoint_of_another_batch_is_not_reused(tmp_path):
    base = fj.preset("paper")
    config = fj.Config(surface="pd", horizon=1.0, t_c=0.5, t_p=0.7, t_steady=0.9)
    path = str(tmp_path / "sweep.npz")
    first = fj.sample(base, {"environment.k_e": (10.0, 1000.0, "log")}, n=4, seed=1)
    second = fj.sample(base, {"environment.k_e": (10.0, 1000.0, "log")}, n=4, seed=2)
    fj.simulate_batch(first, config, chunk_size=2, checkpoint=path)
    # refused, naming the file and the way out, instead of silently overwritten
    with pytest.raises(ValueError, match=r"sweep\.npz was written for another batch.*fresh=True"):
        fj.simulate_batch(second, config, chunk_size=2, checkpoint=path)
    resumed = fj.simulate_batch(second, config, chunk_size=2, checkpoint=path, fresh=True)
    fresh = fj.simulate_batch(second, config, chunk_size=2)
    for a, b in zip(resumed.metrics, fresh.metrics):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # the checkpoint now holds the second batch, and a rerun resumes from it
    again = fj.simulate_batch(second, config, chunk_size=2, checkpoint=path)
    for a, b in zip(again.metrics, fresh.metrics):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_use_host_devices_in_a_fresh_process():
    code = (
        "import flexjax as fj, jax\n"
        "assert fj.use_host_devices(3)\n"
        "assert len(jax.devices()) == 3\n"
        "assert not fj.use_host_devices(2)  # backend already up: nothing changes\n"
        "print('OK')\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=300)  # fmt: skip
    assert "OK" in out.stdout, out.stderr[-2000:]
