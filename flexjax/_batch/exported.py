"""Compiled programs kept on disk, so a warm run neither traces, lowers nor compiles them:
the executable is serialised after its first compile
(``jax.experimental.serialize_executable``) and loaded by the next run.

An executable is stored under ``cache_root() / "programs"``, keyed by everything it depends
on: its name and static settings (the caller's ``key``, e.g. the Config and the free
parameters), the shapes and dtypes of its arguments, the JAX and jaxlib versions, the
device kind, the CPU's model and instruction-set flags, and the source of every flexjax
module (a changed line is a new key). An entry that cannot be read or loaded, or whose
arguments do not match, is compiled again and rewritten (atomically), never used; one that
loads but fails at its first call is replaced in this run by a fresh compile. Like
JAX's own compilation cache, the folder holds executables this user's runs compiled: load
nothing from a folder others can write. ``FLEXJAX_PROGRAM_CACHE=0`` turns it off.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import os
import pickle
from pathlib import Path

import jax
import numpy as np

from .._io.files import atomic_path
from .compile import cache_root, compilation_cache_wanted

FOLDER = "programs"
OFF = "FLEXJAX_PROGRAM_CACHE"  # "0" / "off": never store or load executables


@functools.lru_cache(maxsize=1)
def source_digest() -> str:
    """A digest of the source of every flexjax module (the package's .py files)."""
    root = Path(__file__).resolve().parents[1]
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        digest.update(str(path.relative_to(root)).encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


@functools.lru_cache(maxsize=1)
def machine_digest() -> str:
    """The CPU's model and flags, and the devices' kinds (an executable is theirs)."""
    text = ""
    with contextlib.suppress(OSError):
        lines = Path("/proc/cpuinfo").read_text().splitlines()
        text = "\n".join(sorted({ln for ln in lines if ln.startswith(("model name", "flags"))}))
    devices = ",".join(sorted({f"{d.platform}:{getattr(d, 'device_kind', '')}"
                               for d in jax.devices()}))  # fmt: skip
    return hashlib.sha256(f"{text}\n{devices}".encode()).hexdigest()


def wanted() -> bool:
    """Whether executables are stored and loaded (``FLEXJAX_PROGRAM_CACHE``, and the
    compilation cache's own switch ``FLEXJAX_COMPILATION_CACHE``)."""
    if os.environ.get(OFF, "").strip().lower() in ("0", "off", "false", "no"):
        return False
    return compilation_cache_wanted()


def _signature(leaves) -> tuple:
    return tuple((tuple(np.shape(x)), str(np.asarray(x).dtype)) for x in leaves)


def _key(name: str, key, signature) -> str:
    import jaxlib

    parts = [name, repr(key), repr(signature), jax.__version__, jaxlib.__version__,
             source_digest(), machine_digest()]  # fmt: skip
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()[:32]


class StoredProgram:
    """``program(*args)`` compiled once per argument signature and machine, then loaded from
    disk by later runs (module doc). ``program`` returns a flat tuple of arrays."""

    def __init__(self, name: str, program, key):
        self.name, self.program, self.key = name, program, key
        self._calls: dict = {}

    def __call__(self, *args):
        leaves, treedef = jax.tree.flatten(args)
        signature = (str(treedef), _signature(leaves))
        call = self._calls.get(signature)
        if call is None:
            call = self._calls[signature] = self._build(leaves, treedef, signature)
        return call(*leaves)

    def _build(self, leaves, treedef, signature):
        def flat(*xs):
            return tuple(self.program(*jax.tree.unflatten(treedef, list(xs))))

        jitted = jax.jit(flat)
        if not wanted():
            return jitted
        path = cache_root() / FOLDER / f"{self.name}-{_key(self.name, self.key, signature)}"
        loaded = _load(path, leaves, signature)
        if loaded is not None:
            return self._checked(loaded, jitted, signature)
        compiled = jitted.lower(*leaves).compile()
        _store(path, compiled, signature)
        return compiled

    def _checked(self, loaded, jitted, signature):
        """``loaded`` on its first call, or, should it fail there, a fresh compile: XLA's CPU
        runtime can refuse a loaded executable in a process that compiled others first
        ("NOT_FOUND: Function ... not found"); the entry stays for a fresh process."""

        def first(*leaves):
            try:
                out = jax.block_until_ready(loaded(*leaves))
                call = loaded
            except jax.errors.JaxRuntimeError:
                call = jitted.lower(*leaves).compile()
                out = call(*leaves)
            self._calls[signature] = call
            return out

        return first


def _load(path: Path, leaves, signature):
    """The executable stored at ``path`` if it reads, loads and takes ``leaves``; else None."""
    from jax.experimental.serialize_executable import deserialize_and_load

    try:
        blob = path.read_bytes()
    except OSError:
        return None
    try:
        stored_signature, n_out, payload = pickle.loads(blob)
        if stored_signature != signature:
            return None
        in_tree = jax.tree.structure((tuple(leaves), {}))
        out_tree = jax.tree.structure(tuple(range(n_out)))
        return deserialize_and_load(payload, in_tree, out_tree)
    except Exception:  # noqa: BLE001 - a corrupt, foreign or stale entry: compiled again
        return None


def _store(path: Path, compiled, signature) -> None:
    """Write ``compiled`` at ``path`` atomically; what cannot be serialised or written is
    skipped (the run goes on with its executable)."""
    from jax.experimental.serialize_executable import serialize

    with contextlib.suppress(Exception):
        payload, _, out_tree = serialize(compiled)
        blob = pickle.dumps((signature, out_tree.num_leaves, payload))
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as tmp:
            Path(tmp).write_bytes(blob)
