"""Compiled programs kept on disk (flexjax._base.programs): a loaded executable gives what
the compiled one gave, bit for bit; a corrupt or foreign entry is compiled again and
rewritten, never used; the key follows the static settings and the argument shapes; the
switch turns it off."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from flexjax._base import programs as exported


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


def _scaled(x, params, *, power):
    return {"y": jnp.sin(x) ** power * params["a"], "n": (jnp.sum(x), x[:2])}


def test_static_arguments_and_pytree_outputs_are_kept(cache):
    """A new run's program loads the stored executable (nothing traced) and returns the same
    pytree; a static argument of another value is another program."""
    first = exported.StoredProgram("pow", _scaled, static_argnames=("power",))
    a = first(*ARGS, power=2)
    assert (first.traces, first.loads) == (1, 0)
    again = exported.StoredProgram("pow", _scaled, static_argnames=("power",))
    b = again(*ARGS, power=2)
    assert (again.traces, again.loads) == (0, 1)
    assert jax.tree.structure(a) == jax.tree.structure(b)
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    np.testing.assert_allclose(np.asarray(b["y"]), np.sin(ARGS[0]) ** 2 * 2.0, rtol=1e-15)
    c = again(*ARGS, power=3)
    assert again.traces == 1 and len(list(cache.iterdir())) == 2
    np.testing.assert_allclose(np.asarray(c["y"]), np.sin(ARGS[0]) ** 3 * 2.0, rtol=1e-15)


def test_traced_calls_go_to_the_plain_jit_and_differentiate(cache):
    program = exported.StoredProgram("pow", _scaled, static_argnames=("power",))

    def f(x):
        return jnp.sum(program(x, ARGS[1], power=2)["y"])

    x = ARGS[0]
    grad = jax.grad(f)(x)
    np.testing.assert_allclose(np.asarray(grad), 2.0 * 2.0 * np.sin(x) * np.cos(x), rtol=1e-14)
    assert not cache.exists()  # nothing stored for traced calls
    np.testing.assert_allclose(float(jax.jit(f)(x)), float(f(x)), rtol=1e-15)


def test_weak_and_strong_scalars_are_other_signatures(cache):
    program = exported.StoredProgram("toy", _program, key="k")
    weak = program(ARGS[0], {"a": 2.0, "b": -0.5})  # Python floats: weakly typed
    strong = program(*ARGS)
    np.testing.assert_array_equal(np.asarray(weak[0]), np.asarray(strong[0]))
    assert len(list(cache.iterdir())) == 2


def test_threads_calling_one_signature_build_it_once(cache):
    import threading

    program = exported.StoredProgram("pow", _scaled, static_argnames=("power",))
    outs = []
    threads = [threading.Thread(target=lambda: outs.append(program(*ARGS, power=2)))
               for _ in range(4)]  # fmt: skip
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert program.traces == 1 and len(outs) == 4
    for out in outs:
        np.testing.assert_array_equal(np.asarray(out["y"]), np.asarray(outs[0]["y"]))


_WARM_XLA_CACHE = """
import json, sys
import jax, jax.numpy as jnp, numpy as np
jax.config.update("jax_enable_x64", True)
jax.config.update("jax_compilation_cache_dir", sys.argv[1])
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
from flexjax._base import programs
def f(x, p):
    y = jnp.sin(x) * p["a"] + jnp.cumsum(jnp.exp(-x)) ** 2
    return jax.lax.fori_loop(0, 50, lambda i, v: jnp.tanh(v) * 1.01 + p["b"], y)
program = programs.StoredProgram("afresh", f, key="k")
out = program(np.linspace(0, 1, 64), {"a": np.float64(2.0), "b": np.float64(0.1)})
print(json.dumps({"traces": program.traces, "loads": program.loads, "sum": float(np.sum(out))}))
"""


@pytest.mark.slow
def test_a_program_stored_while_the_xla_cache_is_warm_loads_in_a_later_process(tmp_path):
    """An executable JAX's compilation cache hands back serialises without its kernels: stored,
    it loaded in the next process and failed at its first call (NOT_FOUND), so that run traced
    and compiled again. Measured with the cache read left on (``cache_unread`` a no-op):
    the third process below traced once; stored programs compile without reading it."""
    import json
    import os
    import shutil
    import subprocess
    import sys

    env = {**os.environ, "FLEXJAX_CACHE_DIR": str(tmp_path / "fj")}
    env.pop(exported.OFF, None)

    def run():
        done = subprocess.run([sys.executable, "-c", _WARM_XLA_CACHE, str(tmp_path / "xla")],
                              capture_output=True, text=True, env=env, timeout=300)  # fmt: skip
        assert done.returncode == 0, done.stderr[-2000:]
        return json.loads(done.stdout.strip().splitlines()[-1])

    first = run()  # compiled and stored; JAX's cache written too
    shutil.rmtree(tmp_path / "fj" / exported.FOLDER)
    second = run()  # JAX's cache warm: compiled again and stored
    third = run()  # a later run: loads, runs, traces nothing
    assert (first["loads"], second["loads"], third["loads"]) == (0, 0, 1)
    assert third["traces"] == 0
    assert first["sum"] == second["sum"] == third["sum"]
