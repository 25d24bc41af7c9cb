"""Batch inputs, JSON files, integer types, memory and checkpoints: every bad input is a
ValueError naming the field, path or option, raised before any simulation starts."""

import json

import jax
import numpy as np
import pytest

import flexjax as fj

BASE = fj.preset("paper")
SHORT = fj.Config(surface="pd", horizon=0.5, t_c=0.1, t_p=0.2, t_steady=0.3)


def _no_simulation(monkeypatch):
    """Make any compile of the closed loop fail: errors must come before it."""

    def refuse(*args, **kwargs):
        raise AssertionError("a simulation started")

    monkeypatch.setattr(fj._loop.simulate, "_run_jit", refuse)
    monkeypatch.setattr(fj._batch.batch, "_compiled", refuse)


def _mass(values):
    return BASE.replace(plant=BASE.plant.replace(m=values))


# point 6: messages built from key paths name the field
def test_paths_name_the_field(monkeypatch):
    _no_simulation(monkeypatch)
    with pytest.raises(ValueError, match=r"Params\.plant\.m has shape \(2,\)"):
        fj.simulate(_mass(np.array([0.04, 0.05])), SHORT)
    mismatched = _mass(np.array([0.04, 0.05])).replace(
        environment=BASE.environment.replace(k_e=np.array([10.0, 20.0, 30.0]))
    )
    for call in (fj.batch_axes, lambda p: fj.simulate_batch(p, SHORT), fj.simulate_vmap):
        with pytest.raises(ValueError, match=r"Params\.plant\.m: 2, Params\.environment\.k_e: 3"):
            call(mismatched)
    paths = [jax.tree_util.keystr(p) for p, _ in jax.tree_util.tree_leaves_with_path(BASE)]
    assert paths[4] == ".plant.m" and ".gains.mu" in paths and ".band.omega_h" in paths


# point 7: empty batches are refused at construction, naming the field
def test_empty_batches_are_refused(tmp_path, monkeypatch):
    _no_simulation(monkeypatch)
    with pytest.raises(ValueError, match=r"Plant\.m is an empty batch"):
        BASE.plant.replace(m=np.array([]))
    with pytest.raises(ValueError, match=r"Gains\.mu is an empty batch"):
        BASE.gains.replace(mu=[])
    path = tmp_path / "run.json"
    path.write_text(json.dumps({"params": {"gains": {"mu": []}}}))
    with pytest.raises(ValueError, match=r"run\.json: Gains\.mu is an empty batch"):
        fj.load_json(str(path))
    with pytest.raises(ValueError, match=r"grid values for 'plant\.m' must be a non-empty"):
        fj.grid(BASE, {"plant.m": []})
    # built around the constructors (a tree map): the empty-batch message, not chunk_size's
    empty = jax.tree.map(lambda leaf: np.zeros(0), BASE)
    with pytest.raises(ValueError, match=r"Params\.plant\.J is an empty batch") as info:
        fj.simulate_batch(empty, SHORT, checkpoint=str(tmp_path / "c.npz"))
    assert "chunk_size" not in str(info.value)


# point 8: a list of numbers is a batch (a 1-D float array), every element checked
def test_lists_become_batches():
    gains = BASE.gains.replace(mu=[0.5, 0.9])
    assert isinstance(gains.mu, np.ndarray) and gains.mu.dtype == np.float64
    np.testing.assert_array_equal(gains.mu, [0.5, 0.9])
    assert isinstance(fj.Plant(m=(0.04, 0.05)).m, np.ndarray)  # a tuple too
    with pytest.raises(ValueError, match=r"Gains\.mu = 1\.5 \(element 1 of the batch\)"):
        BASE.gains.replace(mu=[0.5, 1.5])
    # the same batch as a list or as an array: the same results, bit for bit
    from_list = fj.simulate_batch(BASE.replace(gains=gains), SHORT)
    from_array = fj.simulate_batch(
        BASE.replace(gains=BASE.gains.replace(mu=np.array([0.5, 0.9]))), SHORT
    )
    for a, b in zip(from_list.metrics, from_array.metrics):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


# point 9 (and tests/test_validation.py: elements of lists and arrays)
def test_strings_in_grids_samples_and_json_keep_the_field(tmp_path):
    with pytest.raises(ValueError, match=r"'plant\.m' = \['a'\]: element 0 = 'a' is not a number"):
        fj.grid(BASE, {"plant.m": ["a"]})
    with pytest.raises(ValueError, match=r"'plant\.m' = array\(\['a'\].*dtype <U1"):
        fj.grid(BASE, {"plant.m": np.array(["a"])})
    with pytest.raises(ValueError, match=r"range for 'k_e': low = 'a' is not a real number"):
        fj.sample(BASE, {"k_e": ("a", 10.0)}, n=2)
    path = tmp_path / "run.json"
    path.write_text(json.dumps({"params": {"gains": {"mu": ["a"]}}}))
    with pytest.raises(ValueError, match=r"run\.json: Gains\.mu = \['a'\]: element 0 = 'a'"):
        fj.load_json(str(path))
    path.write_text(json.dumps({"params": {"gains": {"mu": [0.5, 0.9]}}}))
    params, _ = fj.load_json(str(path))
    np.testing.assert_array_equal(params.gains.mu, [0.5, 0.9])


# point 10: unreadable JSON files are named
def test_load_json_names_the_path(tmp_path):
    path = tmp_path / "latin1.json"
    path.write_bytes('{"params": {"plant": {"m": 0.04}}, "note": "\xe9"}'.encode("latin-1"))
    with pytest.raises(ValueError, match=r"latin1\.json: not UTF-8 text"):
        fj.load_json(str(path))
    with pytest.raises(ValueError, match=r"missing\.json: cannot be read \(No such file"):
        fj.load_json(str(tmp_path / "missing.json"))
    with pytest.raises(ValueError, match=r"cannot be read \(Is a directory\)"):
        fj.load_json(str(tmp_path))
    path.write_text(json.dumps({"config": {"dt": "1e-3"}}))
    with pytest.raises(ValueError, match=r"latin1\.json: Config\.dt = '1e-3' has type str"):
        fj.load_json(str(path))


# point 11: NumPy integers wherever integers are, stored as Python ints
def test_numpy_integers_are_integers():
    config = fj.Config(
        horizon=0.5,
        t_c=0.1,
        t_p=0.2,
        t_steady=0.3,
        history_length=np.int64(10),
        block_size=np.int32(50),
        oustaloup_order=np.int64(3),
        observer=np.True_,
    )
    plain = fj.Config(
        horizon=0.5, t_c=0.1, t_p=0.2, t_steady=0.3, history_length=10, block_size=50,
        oustaloup_order=3, observer=True,
    )  # fmt: skip
    assert config == plain and hash(config) == hash(plain)
    assert type(config.history_length) is int and type(config.block_size) is int
    assert type(config.observer) is bool
    assert fj.config_from_dict({"history_length": np.int64(10)}).history_length == 10
    with pytest.raises(ValueError, match=r"Config\.history_length = 10\.0"):
        fj.Config(history_length=np.float64(10.0))
    one = fj.sample(BASE, {"k_e": (10.0, 100.0)}, n=np.int64(3), seed=np.int64(2))
    two = fj.sample(BASE, {"k_e": (10.0, 100.0)}, n=3, seed=2)
    np.testing.assert_array_equal(one.values["environment.k_e"], two.values["environment.k_e"])
    with pytest.raises(ValueError, match=r"seed = -1"):
        fj.sample(BASE, {"k_e": (10.0, 100.0)}, n=3, seed=-1)
    assert fj.use_host_devices(np.int64(2)) is False  # the backend is up: nothing changes
    batch = fj.grid(BASE, {"k_e": [10.0, 20.0, 30.0]})
    by_numpy = fj.simulate_batch(batch, SHORT, chunk_size=np.int64(2))
    by_int = fj.simulate_batch(batch, SHORT, chunk_size=2)
    for a, b in zip(by_numpy.metrics, by_int.metrics):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


@pytest.mark.parametrize("chunk_size", [0, -1, True, 1.5, "2"])
def test_bad_chunk_size_is_named(chunk_size, monkeypatch):
    _no_simulation(monkeypatch)
    batch = fj.grid(BASE, {"k_e": [10.0, 20.0]})
    with pytest.raises(ValueError, match=rf"chunk_size = {chunk_size!r}; allowed: an integer"):
        fj.simulate_batch(batch, SHORT, chunk_size=chunk_size)


# point 11: a memory estimate before a run whose series or batch will not fit
def test_memory_estimate_refuses_before_any_work(monkeypatch):
    _no_simulation(monkeypatch)
    huge = fj.Config(horizon=1e7)  # 10^10 samples: terabytes
    with pytest.raises(ValueError, match=r"simulate would need about .* TB \(\d+ bytes\)") as info:
        fj.simulate(BASE, huge)
    message = str(info.value)
    for word in ("bytes) are available", "series=False", "Config.horizon", "fractional='soe'"):
        assert word in message, (word, message)
    monkeypatch.setenv("FLEXJAX_AVAILABLE_MEMORY", "10000")  # 10 kB
    with pytest.raises(ValueError, match=r"10000 bytes\) are available \(FLEXJAX_AVAILABLE"):
        fj.simulate(BASE, SHORT)
    batch = fj.grid(BASE, {"k_e": np.linspace(10.0, 100.0, 64)})
    with pytest.raises(
        ValueError, match=r"simulate_batch would need.*a smaller chunk_size \(now 8\)"
    ):
        fj.simulate_batch(batch, SHORT, series=True, chunk_size=8)
    with pytest.raises(ValueError, match=r"simulate_vmap would need.*fewer scenarios"):
        fj.simulate_vmap(batch.params, SHORT)
    monkeypatch.setenv("FLEXJAX_AVAILABLE_MEMORY", "lots")
    with pytest.raises(ValueError, match=r"FLEXJAX_AVAILABLE_MEMORY = 'lots'"):
        fj.simulate(BASE, SHORT)


def test_memory_estimate_counts_the_gl_slab_and_series():
    shared, per_scenario = fj._loop.memory.run_bytes(
        fj.Config(surface="pd_mu"), series_values=14, batched_orders=False
    )
    n_total, n_old = 10_100, 10_000  # 10,001 samples padded to blocks of 100
    assert per_scenario["series"] == 2 * 14 * n_total * 8
    assert shared["gl operator weights"] >= 2 * 100 * n_old * 8  # mu and 1 - mu slabs
    # per signal: the carried history (n_total + one block) and the zero-padded history
    # that begin_block reads (n_total + n_old)
    assert per_scenario["gl operator state"] >= 2 * ((n_total + 100) + (n_total + n_old)) * 8
    _, batched = fj._loop.memory.run_bytes(fj.Config(surface="pd_mu"), series_values=0,
                                      batched_orders=True)  # fmt: skip
    assert batched["series"] == 0 and batched["gl operator weights"] > 0
    _, soe = fj._loop.memory.run_bytes(fj.Config(fractional="soe"), series_values=0,
                                  batched_orders=True)  # fmt: skip
    assert soe["soe operator weights"] == 0


def test_valid_run_under_a_generous_estimate_is_unchanged(monkeypatch):
    reference = fj.simulate(BASE, SHORT)
    monkeypatch.setenv("FLEXJAX_AVAILABLE_MEMORY", str(10**12))
    again = fj.simulate(BASE, SHORT)
    for a, b in zip((*reference.metrics, *reference.series), (*again.metrics, *again.series)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


# checkpoints of simulate_batch: the path checked first, corrupt and foreign files named
def test_checkpoint_path_is_checked_before_any_work(tmp_path, monkeypatch):
    _no_simulation(monkeypatch)
    batch = fj.grid(BASE, {"k_e": [10.0, 20.0]})
    with pytest.raises(ValueError, match=rf"checkpoint {tmp_path}: is a folder"):
        fj.simulate_batch(batch, SHORT, checkpoint=str(tmp_path))
    (tmp_path / "f").write_text("")
    with pytest.raises(ValueError, match=r"checkpoint .*f[/\\]x\.npz: .*f is not a folder"):
        fj.simulate_batch(batch, SHORT, checkpoint=str(tmp_path / "f" / "x.npz"))
    with pytest.raises(ValueError, match=r"fresh = 1; allowed: True or False"):
        fj.simulate_batch(batch, SHORT, checkpoint=str(tmp_path / "c.npz"), fresh=1)


CORRUPT = [("text (NumPy's pickled data)", b"x\n"), ("truncated zip", b"PK\x03\x04x")]


@pytest.mark.parametrize("label,content", CORRUPT, ids=[c[0] for c in CORRUPT])
def test_corrupt_checkpoint_is_named(label, content, tmp_path, monkeypatch):
    _no_simulation(monkeypatch)
    path = tmp_path / "g.npz"
    path.write_bytes(content)
    batch = fj.grid(BASE, {"k_e": [10.0, 20.0]})
    with pytest.raises(
        ValueError, match=r"checkpoint .*g\.npz: not a readable .*fresh=True"
    ) as info:
        fj.simulate_batch(batch, SHORT, checkpoint=str(path))
    assert "pickle" not in str(info.value)


def test_foreign_checkpoints_are_named_and_fresh_starts_over(tmp_path):
    batch = fj.grid(BASE, {"k_e": [10.0, 20.0, 30.0]})
    path = tmp_path / "sweep.npz"
    np.savez(path, something=np.zeros(3))  # an NPZ, not of simulate_batch
    with pytest.raises(ValueError, match=r"sweep\.npz: not a checkpoint of simulate_batch"):
        fj.simulate_batch(batch, SHORT, checkpoint=str(path))
    plain = fj.simulate_batch(batch, SHORT, chunk_size=2)
    started_over = fj.simulate_batch(batch, SHORT, chunk_size=2, checkpoint=path, fresh=True)
    # another config (or series, or chunking) than the checkpoint's: refused, named
    other = SHORT.replace(surface="pd_mu")
    with pytest.raises(ValueError, match=r"sweep\.npz was written for another batch/config"):
        fj.simulate_batch(batch, other, chunk_size=2, checkpoint=path)
    with pytest.raises(ValueError, match=r"sweep\.npz was written for another batch/config"):
        fj.simulate_batch(batch, SHORT, chunk_size=1, checkpoint=path)
    resumed = fj.simulate_batch(batch, SHORT, chunk_size=2, checkpoint=path)
    for a, b, c in zip(plain.metrics, started_over.metrics, resumed.metrics):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
        np.testing.assert_array_equal(np.asarray(a), np.asarray(c))


def test_progress_on_a_non_terminal_is_a_few_lines():
    """Redirected to a file, 1,000 updates print one line per tenth (and the last), not 1,000;
    a slow run adds one every LOG_EVERY_S."""
    import io

    stream = io.StringIO()  # not a terminal
    with fj.Progress(1000, "run", stream=stream) as bar:
        for _ in range(1000):
            bar.update(1)
    lines = stream.getvalue().splitlines()
    assert len(lines) == 11 and lines[-1].startswith("run [" + "#" * 24 + "] 1000/1000")
    stream = io.StringIO()
    bar = fj.Progress(1000, "slow", stream=stream)
    bar.update(1)
    bar.update(1)  # same tenth, at once: no line
    bar._logged = (bar._logged[0], bar._logged[1] - fj.Progress.LOG_EVERY_S)  # 10 s later
    bar.update(1)
    assert len(stream.getvalue().splitlines()) == 2
