"""Compiled programs kept on disk, so a warm run neither traces, lowers nor compiles them:
the executable is serialised after its first compile
(``jax.experimental.serialize_executable``) and loaded by the next run.

An executable is stored under ``cache_root() / "programs"``, keyed by everything it depends
on: its name and static settings (the caller's ``key`` and static arguments, hashed by
value), the shapes, dtypes and weak types of its arguments, the JAX and jaxlib versions and
the x64 switch, the device kind, the CPU's model and instruction-set flags, and the source
of every module of the packages it is built from (flexjax's, and e.g. tuning's: a changed
line is a new key). An entry that cannot be read or loaded, or whose arguments do not
match, is compiled again and rewritten (atomically), never used; one that loads but fails
at its first call is compiled afresh and rewritten. What is stored is compiled by XLA, never
taken from JAX's compilation cache (see ``cache.cache_unread``). Like JAX's own compilation
cache, the folder holds executables this user's runs compiled: load nothing from a folder
others can write. ``FLEXJAX_PROGRAM_CACHE=0`` turns it off.

Calls with traced arguments (inside ``jit``, ``grad``, ``vmap``), with arrays sharded over
several devices, and in a run of several processes (``jax.distributed``: the executable
would be placed on the global devices) go to the plain ``jax.jit`` of the same function.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import importlib.util
import os
import pickle
import threading
from pathlib import Path

import jax

from .cache import cache_root, cache_unread, compilation_cache_wanted
from .files import atomic_path
from .fingerprint import fingerprint

FOLDER = "programs"
OFF = "FLEXJAX_PROGRAM_CACHE"  # "0" / "off": never store or load executables


@functools.lru_cache(maxsize=8)
def source_digest(packages: tuple[str, ...] = ("flexjax",)) -> str:
    """A digest of the source of every module of ``packages`` (their .py files)."""
    digest = hashlib.sha256()
    for package in packages:
        spec = importlib.util.find_spec(package)
        for root in spec.submodule_search_locations or ():
            root = Path(root)
            for path in sorted(root.rglob("*.py")):
                digest.update(f"{package}/{path.relative_to(root)}".encode())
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
    def one(x):
        aval = jax.typeof(x)
        return (tuple(aval.shape), str(aval.dtype), bool(getattr(aval, "weak_type", False)))

    return tuple(one(x) for x in leaves)


def _sharded(leaf) -> bool:
    return isinstance(leaf, jax.Array) and len(leaf.sharding.device_set) > 1


class StoredProgram:
    """``jax.jit(program)`` whose executables are compiled once per argument signature and
    machine, then loaded from disk by later runs (module doc).

    Args:
        name: the program's name (its files are ``programs/<name>-<key>``).
        program: a function of arrays (pytrees of arrays) and ``static_argnames`` keywords.
        key: every static setting ``program`` closes over (hashed by value, like a
            checkpoint's fingerprint: Configs, tuples, numbers, arrays).
        static_argnames: keyword arguments that are settings, not arrays (hashed likewise).
        packages: the packages whose source the program is built from.
        compiler_options: as ``jax.jit``'s.

    ``loads`` counts executables loaded from disk, ``traces`` the traces of ``program``.
    """

    def __init__(self, name: str, program, key=None, *, static_argnames=(),
                 packages=("flexjax",), compiler_options=None):  # fmt: skip
        self.name, self.program, self.key = name, program, key
        self.static_argnames = tuple(static_argnames)
        self.packages = tuple(packages)
        self.compiler_options = compiler_options or None
        self.jitted = jax.jit(program, static_argnames=self.static_argnames,
                              compiler_options=self.compiler_options)  # fmt: skip
        self.traces = self.loads = 0
        self._calls: dict = {}
        self._lock = threading.Lock()
        self._building: dict = {}  # a lock per signature being built

    def __call__(self, *args, **kwargs):
        static = {k: kwargs.pop(k) for k in self.static_argnames if k in kwargs}
        leaves, treedef = jax.tree.flatten((args, kwargs))
        if (not wanted() or jax.process_count() > 1
                or any(isinstance(x, jax.core.Tracer) or _sharded(x) for x in leaves)):  # fmt: skip
            return self.jitted(*args, **kwargs, **static)
        signature = (str(treedef), _signature(leaves), fingerprint(static, length=32))
        call = self._calls.get(signature)
        if call is None:
            with self._lock:
                building = self._building.setdefault(signature, threading.Lock())
            with building:  # one build per signature: another thread's call waits for it
                call = self._calls.get(signature)
                if call is None:
                    call = self._calls[signature] = self._build(leaves, treedef, static, signature)
        return call(*leaves)

    def _cache_size(self) -> int:
        """Executables this program holds, stored path and plain ``jax.jit`` together (as
        ``jax.jit``'s own ``_cache_size``: one per signature)."""
        return len(self._calls) + self.jitted._cache_size()

    def lower(self, *args, **kwargs):
        """``jax.jit(program).lower``: the program traced and lowered, nothing stored."""
        return self.jitted.lower(*args, **kwargs)

    def _build(self, leaves, treedef, static, signature):
        def flat(*xs):
            self.traces += 1
            args, kwargs = jax.tree.unflatten(treedef, list(xs))
            return self.program(*args, **kwargs, **static)

        jitted = jax.jit(flat, compiler_options=self.compiler_options)
        path = cache_root() / FOLDER / f"{self.name}-{self._key(signature)}"
        loaded = _load(path, leaves, signature)
        if loaded is not None:
            self.loads += 1
            return self._checked(loaded, jitted, signature, path)
        with cache_unread():  # an executable JAX's cache gave cannot be stored again
            compiled = jitted.lower(*leaves).compile()
        _store(path, compiled, signature)
        return compiled

    def _key(self, signature) -> str:
        import jaxlib

        parts = [self.name, fingerprint(self.key, length=32), repr(signature), jax.__version__,
                 jaxlib.__version__, str(jax.config.jax_enable_x64), repr(self.compiler_options),
                 source_digest(self.packages), machine_digest()]  # fmt: skip
        return hashlib.sha256("\n".join(parts).encode()).hexdigest()[:32]

    def _checked(self, loaded, jitted, signature, path):
        """``loaded`` on its first call, or, should it fail there, a fresh compile that
        replaces the entry (an entry stored by an older flexjax from an executable of JAX's
        compilation cache fails so: "NOT_FOUND: Function ... not found")."""

        def first(*leaves):
            try:
                out = jax.block_until_ready(loaded(*leaves))
                call = loaded
            except jax.errors.JaxRuntimeError:
                with cache_unread():
                    call = jitted.lower(*leaves).compile()
                _store(path, call, signature)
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
        stored_signature, out_tree, payload = pickle.loads(blob)
        if stored_signature != signature:
            return None
        in_tree = jax.tree.structure((tuple(leaves), {}))
        return deserialize_and_load(payload, in_tree, out_tree)
    except Exception:  # noqa: BLE001 - a corrupt, foreign or stale entry: compiled again
        return None


def _store(path: Path, compiled, signature) -> None:
    """Write ``compiled`` at ``path`` atomically; what cannot be serialised or written is
    skipped (the run goes on with its executable)."""
    from jax.experimental.serialize_executable import serialize

    with contextlib.suppress(Exception):
        payload, _, out_tree = serialize(compiled)
        blob = pickle.dumps((signature, out_tree, payload))
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as tmp:
            Path(tmp).write_bytes(blob)
