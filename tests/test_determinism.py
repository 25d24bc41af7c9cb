"""The same inputs and seed give bitwise-identical results, in-process and across processes."""

import subprocess
import sys

import numpy as np
import pytest

import flexjax as fj

SCRIPT = """
import jax, numpy as np
jax.config.update("jax_enable_x64", True)
import flexjax as fj
batch = fj.sample(fj.preset("paper"), {"k_e": (10, 1000, "log"), "plant.m": (0.033, 0.055)},
                  n=4, seed=7)
config = fj.Config(surface="pi_lambda_d_mu", horizon=4.0, t_c=3.0, t_p=3.5, t_steady=3.8)
r = fj.simulate_batch(batch, config, series=True)
np.save(__import__("sys").argv[1], np.stack([np.asarray(r.series.u), np.asarray(r.series.F_e)]))
"""


@pytest.mark.slow
def test_bitwise_identical_across_processes(tmp_path):
    outputs = []
    for i in range(2):
        path = tmp_path / f"run{i}.npy"
        done = subprocess.run(
            [sys.executable, "-c", SCRIPT, str(path)], capture_output=True, text=True, timeout=600
        )
        assert done.returncode == 0, done.stderr[-2000:]
        outputs.append(np.load(path))
    assert outputs[0].tobytes() == outputs[1].tobytes()


def test_seeded_sampling_is_reproducible_and_seed_dependent():
    base = fj.preset("paper")
    ranges = {"k_e": (10, 1000, "log"), "v_e": (0.1, 10.0)}
    a, b = fj.sample(base, ranges, n=16, seed=3), fj.sample(base, ranges, n=16, seed=3)
    c = fj.sample(base, ranges, n=16, seed=4)
    for name in a.values:
        assert a.values[name].tobytes() == b.values[name].tobytes()
        assert not np.array_equal(a.values[name], c.values[name])
    assert np.all((a.values["environment.k_e"] >= 10) & (a.values["environment.k_e"] <= 1000))


def test_repeated_call_is_bitwise_identical():
    config = fj.Config(surface="pd_mu", horizon=3.0, t_c=2.0, t_p=2.5, t_steady=2.8)
    first = fj.simulate(fj.preset("paper"), config)
    second = fj.simulate(fj.preset("paper"), config)
    for a, b in zip(first.series, second.series):
        assert np.asarray(a).tobytes() == np.asarray(b).tobytes()
