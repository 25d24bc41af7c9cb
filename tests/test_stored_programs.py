"""Compiled programs kept on disk (flexjax._batch.exported): a loaded executable gives what
the compiled one gave, bit for bit; a corrupt or foreign entry is compiled again and
rewritten, never used; the key follows the static settings and the argument shapes; the
switch turns it off."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from flexjax._batch import exported


def _program(x, params):
    return (jnp.sin(x) * params["a"] + params["b"], jnp.cumsum(x) ** 2)


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("FLEXJAX_CACHE_DIR", str(tmp_path))
    monkeypatch.delenv(exported.OFF, raising=False)
    monkeypatch.delenv("FLEXJAX_COMPILATION_CACHE", raising=False)
    return tmp_path / exported.FOLDER


ARGS = (np.linspace(0.0, 1.0, 7), {"a": np.float64(2.0), "b": np.float64(-0.5)})


def test_a_loaded_executable_gives_the_compiled_ones_output(cache):
    first = exported.StoredProgram("toy", _program, key=("k", 1))(*ARGS)
    (entry,) = cache.iterdir()
    again = exported.StoredProgram("toy", _program, key=("k", 1))  # a new run's program
    second = again(*ARGS)
    for a, b in zip(first, second):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    np.testing.assert_allclose(np.asarray(first[0]), np.sin(ARGS[0]) * 2.0 - 0.5, rtol=1e-15)
    assert list(cache.iterdir()) == [entry]  # loaded, not written again


def test_a_corrupt_entry_is_compiled_again_and_rewritten(cache):
    exported.StoredProgram("toy", _program, key="k")(*ARGS)
    (entry,) = cache.iterdir()
    for junk in (b"", b"not a program", entry.read_bytes()[:100]):
        entry.write_bytes(junk)
        out = exported.StoredProgram("toy", _program, key="k")(*ARGS)
        np.testing.assert_allclose(np.asarray(out[1]), np.cumsum(ARGS[0]) ** 2, rtol=1e-15)
        assert entry.stat().st_size > 1000  # rewritten with a good entry


def test_a_loaded_executable_that_fails_at_its_first_call_is_compiled_afresh(cache, monkeypatch):
    """XLA's CPU runtime can refuse a loaded executable in a process that compiled others
    first (NOT_FOUND at the call, seen in the test suite): the run compiles it instead."""
    expected = exported.StoredProgram("toy", _program, key="k")(*ARGS)
    import jax

    class Refused:
        def __call__(self, *args):
            raise jax.errors.JaxRuntimeError("NOT_FOUND: Function fusion not found")

    monkeypatch.setattr("jax.experimental.serialize_executable.deserialize_and_load",
                        lambda *args, **kwargs: Refused())  # fmt: skip
    program = exported.StoredProgram("toy", _program, key="k")
    for _ in range(2):
        out = program(*ARGS)
        np.testing.assert_array_equal(np.asarray(out[0]), np.asarray(expected[0]))


def test_the_key_follows_settings_and_shapes(cache):
    exported.StoredProgram("toy", _program, key="k")(*ARGS)
    exported.StoredProgram("toy", _program, key="other")(*ARGS)
    longer = (np.linspace(0.0, 1.0, 9), ARGS[1])
    out = exported.StoredProgram("toy", _program, key="k")(*longer)
    assert np.asarray(out[0]).shape == (9,)
    assert len(list(cache.iterdir())) == 3


def test_the_switch_turns_it_off(cache, monkeypatch):
    monkeypatch.setenv(exported.OFF, "0")
    out = exported.StoredProgram("toy", _program, key="k")(*ARGS)
    assert np.asarray(out[0]).shape == (7,) and not cache.exists()
