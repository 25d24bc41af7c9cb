"""Batches: one ``vmap`` of the closed loop under one compile, in chunks of bounded
memory, with the batch axis sharded over all local devices."""

from __future__ import annotations

import functools
import os
import time

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from ._config import Config
from ._files import save_npz_atomic
from ._fingerprint import fingerprint
from ._params import Params
from ._progress import Progress
from ._scenarios import Batch
from ._simulate import Result, _run, check_dtype


def batch_axes(params: Params):
    """Per-leaf vmap axes (0 for 1-D leaves, None for scalars) and the batch size.

    Raises ``ValueError`` naming the leaves whose lengths disagree.
    """
    leaves, treedef = jax.tree_util.tree_flatten_with_path(params)
    sizes = {}
    axes = []
    for path, leaf in leaves:
        ndim = jnp.ndim(leaf)
        if ndim > 1:
            raise ValueError(
                f"Params{jax.tree_util.keystr(path)} has shape {np.shape(leaf)}; "
                "allowed: a scalar or a 1-D batch"
            )
        axes.append(0 if ndim == 1 else None)
        if ndim == 1:
            sizes[jax.tree_util.keystr(path)] = np.shape(leaf)[0]
    if len(set(sizes.values())) > 1:
        raise ValueError(
            "batched parameters have different lengths: "
            + ", ".join(f"Params{k}: {v}" for k, v in sizes.items())
            + "; allowed: one common batch length"
        )
    if not sizes:
        raise ValueError(
            "no batched parameter: every leaf of Params is a scalar; allowed: at least one "
            "1-D leaf (build batches with flexjax.grid or flexjax.sample), or use simulate()"
        )
    size = next(iter(sizes.values()))
    return jax.tree_util.tree_unflatten(treedef, [a for a in axes]), tuple(axes), size


@functools.lru_cache(maxsize=64)
def _compiled(axes_key, treedef, config: Config, series: bool):
    axes = jax.tree_util.tree_unflatten(treedef, list(axes_key))
    return jax.jit(jax.vmap(lambda p: _run(p, config, series), in_axes=(axes,)))


def _take(params: Params, axes_key, index: np.ndarray) -> Params:
    leaves, treedef = jax.tree_util.tree_flatten(params)
    picked = [np.asarray(leaf)[index] if ax == 0 else leaf for leaf, ax in zip(leaves, axes_key)]
    return jax.tree_util.tree_unflatten(treedef, picked)


def _shard(params: Params, axes_key, devices):
    if len(devices) == 1:
        return params
    mesh = Mesh(np.asarray(devices), ("batch",))
    batched = NamedSharding(mesh, PartitionSpec("batch"))
    replicated = NamedSharding(mesh, PartitionSpec())
    leaves, treedef = jax.tree_util.tree_flatten(params)
    placed = [
        jax.device_put(np.asarray(leaf), batched if ax == 0 else replicated)
        for leaf, ax in zip(leaves, axes_key)
    ]
    return jax.tree_util.tree_unflatten(treedef, placed)


def _fingerprint(params: Params, config: Config, series: bool, chunk_size: int) -> str:
    """What a checkpoint's chunks depend on: every parameter value, the config, the layout."""
    return fingerprint("simulate_batch", params, config, series, chunk_size)


def _save_chunks(path, chunks, fingerprint):
    """Write finished chunks atomically."""
    flat = {"fingerprint": np.array(fingerprint)}
    for i, chunk in enumerate(chunks):
        for j, leaf in enumerate(jax.tree_util.tree_leaves(chunk)):
            flat[f"c{i}_{j}"] = leaf
    save_npz_atomic(path, n_chunks=len(chunks), **flat)


def _load_chunks(path, template, fingerprint):
    """Finished chunks of a checkpoint made for the same batch, or [] for any other."""
    leaves, treedef = jax.tree_util.tree_flatten(template)
    with np.load(path) as data:
        if "fingerprint" not in data or str(data["fingerprint"]) != fingerprint:
            return []
        n = int(data["n_chunks"])
        return [
            jax.tree_util.tree_unflatten(treedef, [data[f"c{i}_{j}"] for j in range(len(leaves))])
            for i in range(n)
        ]


def simulate_batch(
    batch: Batch | Params,
    config: Config | None = None,
    *,
    series: bool = False,
    chunk_size: int | None = None,
    devices=None,
    progress: bool = False,
    checkpoint: str | None = None,
) -> Result:
    """Simulate a batch of scenarios: one ``vmap`` under one compile.

    Args:
        batch: a :class:`Batch` (from ``grid``/``sample``) or ``Params`` whose varied leaves
            are 1-D arrays of one common length.
        config: static choices, shared by the whole batch.
        series: also return time series (n_samples x 14 values per scenario).
        chunk_size: scenarios per compiled call (default: all, at most 1024; 256 with
            series). Every chunk has the same shape, so there is one compile.
        devices: devices to shard the batch axis over (default: all local devices).
        progress: print a progress line per chunk.
        checkpoint: NPZ path; finished chunks are saved there atomically after each chunk and
            reloaded on a rerun of the same batch (same values, config and chunking: a
            fingerprint is stored with them; a checkpoint of another batch is ignored and
            overwritten), so an interrupted sweep loses nothing.

    Returns:
        ``Result`` with a leading batch axis on every leaf (NumPy arrays); the per-scenario
        ``metrics.status`` says ok / saturated / diverged.
    """
    config = Config() if config is None else config
    params = batch.params if isinstance(batch, Batch) else batch
    if not isinstance(params, Params):
        raise ValueError(f"batch = {batch!r} must be a flexjax.Batch or flexjax.Params")
    check_dtype(config)
    axes, axes_key, size = batch_axes(params)
    devices = list(jax.local_devices() if devices is None else devices)
    if chunk_size is None:
        chunk_size = min(size, 256 if series else 1024)
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1:
        raise ValueError(f"chunk_size = {chunk_size!r}; allowed: an integer >= 1")
    chunk_size = min(chunk_size, size)
    chunk_size = -(-chunk_size // len(devices)) * len(devices)  # a multiple of the devices
    treedef = jax.tree_util.tree_structure(params)
    fn = _compiled(axes_key, treedef, config, series)
    n_chunks = -(-size // chunk_size)

    chunks = []
    digest = _fingerprint(params, config, series, chunk_size) if checkpoint else ""
    if checkpoint and os.path.exists(checkpoint):
        template = jax.eval_shape(fn, _take(params, axes_key, np.zeros(chunk_size, int)))
        chunks = _load_chunks(checkpoint, template, digest)[:n_chunks]
    with Progress(n_chunks, "simulate_batch", enabled=progress) as bar:
        bar.update(len(chunks), "(from checkpoint)" if chunks else "")
        for c in range(len(chunks), n_chunks):
            index = np.arange(c * chunk_size, (c + 1) * chunk_size)
            index = np.minimum(index, size - 1)  # pad the last chunk by repeating a scenario
            part = _shard(_take(params, axes_key, index), axes_key, devices)
            out = jax.device_get(fn(part))
            chunks.append(out)
            if checkpoint:
                _save_chunks(checkpoint, chunks, digest)
            bar.update(1, f"{min((c + 1) * chunk_size, size)}/{size} scenarios")
    result = jax.tree.map(lambda *xs: np.concatenate(xs, axis=0)[:size], *chunks)
    return result


def simulate_vmap(params: Params, config: Config | None = None, *, series: bool = False):
    """The batched closed loop as one differentiable JAX function (no chunking).

    Leaves of ``params`` with a leading axis are batched, the others shared. Use this
    inside ``jax.grad``/``jax.jit`` (e.g. for robust tuning); use :func:`simulate_batch` for
    large sweeps (chunks, sharding, progress, checkpoints).
    """
    config = Config() if config is None else config
    check_dtype(config)
    _, axes_key, _ = batch_axes(params)
    treedef = jax.tree_util.tree_structure(params)
    return _compiled(axes_key, treedef, config, series)(params)


class BatchProgram:
    """A batch of ``chunk_size`` scenarios compiled ahead of time for one configuration.

    Made by :func:`compile_batch`. ``place(params)`` takes (and pads) ``chunk_size``
    scenarios of a batch and puts them on the devices as :func:`simulate_batch` does;
    calling the program runs the compiled executable on them (device arrays, not fetched).
    ``trace_s`` and ``compile_s`` are the measured lowering and compile times; ``compiled``
    is JAX's compiled object (``as_text()``, ``cost_analysis()``).
    """

    def __init__(self, params: Params, config: Config, chunk_size: int, series: bool, devices):
        _, self.axes_key, _ = batch_axes(params)
        self.treedef = jax.tree_util.tree_structure(params)
        self.config, self.chunk_size, self.series = config, chunk_size, series
        self.devices = devices
        self.function = _compiled(self.axes_key, self.treedef, config, series)
        start = time.perf_counter()
        lowered = self.function.lower(self.place(params))
        traced = time.perf_counter()
        self.compiled = lowered.compile()
        self.trace_s, self.compile_s = traced - start, time.perf_counter() - traced

    def place(self, params: Params, start: int = 0) -> Params:
        """Scenarios ``start, ..., start + chunk_size - 1`` of ``params`` on the devices
        (indices past the end repeat the last scenario)."""
        _, _, size = batch_axes(params)
        index = np.minimum(np.arange(start, start + self.chunk_size), size - 1)
        return _shard(_take(params, self.axes_key, index), self.axes_key, self.devices)

    def __call__(self, placed: Params) -> Result:
        return self.compiled(placed)


def compile_batch(
    batch: Batch | Params,
    config: Config | None = None,
    *,
    chunk_size: int,
    series: bool = False,
    devices=None,
) -> BatchProgram:
    """Compile the batched closed loop ahead of time for chunks of ``chunk_size`` scenarios.

    ``batch`` fixes which leaves are batched (its values are only used as the example
    arguments of the compile); ``devices`` defaults to all local devices, and ``chunk_size``
    is rounded up to a multiple of their number. The executable is the one
    :func:`simulate_batch` runs for the same configuration and chunk size.
    """
    config = Config() if config is None else config
    params = batch.params if isinstance(batch, Batch) else batch
    if not isinstance(params, Params):
        raise ValueError(f"batch = {batch!r} must be a flexjax.Batch or flexjax.Params")
    check_dtype(config)
    integer = isinstance(chunk_size, (int, np.integer)) and not isinstance(chunk_size, bool)
    if not integer or chunk_size < 1:
        raise ValueError(f"chunk_size = {chunk_size!r}; allowed: an integer >= 1")
    devices = list(jax.local_devices() if devices is None else devices)
    chunk_size = -(-int(chunk_size) // len(devices)) * len(devices)
    return BatchProgram(params, config, chunk_size, series, devices)
