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

from .._base.files import save_npz_atomic
from .._base.fingerprint import fingerprint
from .._base.programs import StoredProgram
from .._base.pytree import is_integer
from .._control.schedule import core_ndims, n_knots
from .._io.paths import check_checkpoint, load_npz
from .._io.progress import Progress
from .._loop.config import Config
from .._loop.memory import check_fits
from .._loop.simulate import Result, Series, _run, check_config
from .._plant.params import Params
from .._plant.zeros import known_zeros
from .compile import compiler_options
from .distributed import check_same_everywhere, gather_rows, process_checkpoint, process_share
from .scenarios import Batch

DEFAULT_CHUNK = 256  # scenarios per compiled call of simulate_batch
BATCH_AXIS = "scenarios"  # the vmap axis name of a batch


def batch_axes(params: Params):
    """Per-leaf vmap axes (0 for batched leaves, None otherwise) and the batch size.

    A leaf is batched when it has one axis more than one scenario's: a 1-D array for a
    scalar parameter, (n, K) for the K knots of a ``Schedule``.

    Raises ``ValueError`` naming the leaves (``Params.plant.m``) whose lengths disagree, or
    that are empty.
    """
    leaves, treedef = jax.tree_util.tree_flatten_with_path(params)
    sizes = {}
    axes = []
    for (path, leaf), core in zip(leaves, core_ndims(params)):
        ndim = jnp.ndim(leaf) - core
        if ndim > 1 or ndim < 0:
            k = n_knots(params.gains)
            allowed = (
                "a scalar or a 1-D batch"
                if core == 0
                else f"({k},) knots of the Schedule, or (n, {k}) for a batch of n scenarios"
            )
            raise ValueError(
                f"Params{jax.tree_util.keystr(path)} has shape {np.shape(leaf)}; allowed: {allowed}"
            )
        axes.append(0 if ndim == 1 else None)
        if ndim == 1:
            sizes[jax.tree_util.keystr(path)] = np.shape(leaf)[0]
    empty = [k for k, v in sizes.items() if v == 0]
    if empty:
        raise ValueError(
            f"Params{empty[0]} is an empty batch (length 0); allowed: a 1-D batch of at least "
            "one value"
        )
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


def batch_size(params: Params) -> int | None:
    """The number of scenarios of a batch (see :func:`batch_axes`), or None when ``params``
    is one scenario (no leaf batched). Raises ``ValueError`` like :func:`batch_axes`."""
    cores = core_ndims(params)
    if all(jnp.ndim(leaf) == core for leaf, core in zip(jax.tree.leaves(params), cores)):
        return None
    return batch_axes(params)[2]


@functools.lru_cache(maxsize=64)
def _compiled(
    axes_key, treedef, config: Config, series: bool, zeros: tuple[str, ...] = (), wide=True
):
    """The batched loop, jitted; ``wide``: with :func:`compiler_options` (only where the
    call is not itself traced: JAX takes compiler options on top-level jits only)."""
    axes = jax.tree_util.tree_unflatten(treedef, list(axes_key))
    batched = jax.vmap(
        lambda p: _run(p, config, series, zeros, BATCH_AXIS), in_axes=(axes,), axis_name=BATCH_AXIS
    )
    options = (compiler_options() or None) if wide else None
    key = (tuple(axes_key), str(treedef), config, series, zeros)
    return StoredProgram("batch", batched, key, compiler_options=options)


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


def _fingerprint(params: Params, config: Config, series: bool, chunk_size: int, *layout) -> str:
    """What a checkpoint's chunks depend on: every parameter value, the config, the layout
    (with several processes: this process's index, the process and local device counts)."""
    return fingerprint("simulate_batch", params, config, series, chunk_size, *layout)


def _save_chunks(path, chunks, fingerprint):
    """Write finished chunks atomically."""
    flat = {"fingerprint": np.array(fingerprint)}
    for i, chunk in enumerate(chunks):
        for j, leaf in enumerate(jax.tree_util.tree_leaves(chunk)):
            flat[f"c{i}_{j}"] = leaf
    save_npz_atomic(path, n_chunks=len(chunks), **flat)


_FIX = "allowed: a checkpoint of this batch; pass fresh=True (--fresh) to discard it and start over"


def _load_chunks(path, fingerprint, template):
    """Finished chunks of the checkpoint of this batch (``template()``: the shapes of one
    chunk); ``ValueError`` naming the file when it is corrupt or of another batch."""
    data = load_npz(path, what="checkpoint", fix=_FIX)
    if "fingerprint" not in data or data.get("n_chunks", np.zeros(0)).shape != ():
        raise ValueError(f"checkpoint {path}: not a checkpoint of simulate_batch; {_FIX}")
    found = str(data["fingerprint"])
    if found != fingerprint:
        raise ValueError(
            f"checkpoint {path} was written for another batch/config (fingerprint {found}, "
            f"this run {fingerprint}); {_FIX}"
        )
    leaves, treedef = jax.tree_util.tree_flatten(template())
    chunks = []
    for i in range(int(data["n_chunks"])):
        arrays = [data.get(f"c{i}_{j}") for j in range(len(leaves))]
        for got, want in zip(arrays, leaves):
            if got is None or got.shape != want.shape or got.dtype != want.dtype:
                raise ValueError(f"checkpoint {path}: chunk {i} has another layout; {_FIX}")
        chunks.append(jax.tree_util.tree_unflatten(treedef, arrays))
    return chunks


def _inputs(batch, config) -> tuple[Params, Config]:
    """The Params of a Batch (or Params) and a checked Config (default: ``Config()``)."""
    config = Config() if config is None else config
    params = batch.params if isinstance(batch, Batch) else batch
    if not isinstance(params, Params):
        raise ValueError(f"batch = {batch!r} must be a flexjax.Batch or flexjax.Params")
    check_config(config)
    return params, config


def _chunk_size(chunk_size) -> int:
    if not is_integer(chunk_size) or chunk_size < 1:
        raise ValueError(f"chunk_size = {chunk_size!r}; allowed: an integer >= 1")
    return int(chunk_size)


def _series_values(series: bool) -> int:
    return len(Series._fields) if series else 0


def _gains_batched(axes: Params) -> bool:
    """Whether a leaf of the gains (the fractional orders) is batched."""
    return any(ax == 0 for ax in jax.tree_util.tree_leaves(axes.gains))


def _check_chunks_fit(
    what, config, series, axes, chunk_size, devices, host_bytes, knots: int = 1
) -> None:
    """The memory estimate of chunks of ``chunk_size`` scenarios over ``devices``."""
    check_fits(
        what,
        config,
        series_values=_series_values(series),
        scenarios=chunk_size,
        batched_orders=_gains_batched(axes),
        knots=knots,
        devices=devices,
        host_bytes=host_bytes,
        hints=(f"a smaller chunk_size (now {chunk_size})",) if chunk_size > 1 else (),
    )


def simulate_batch(
    batch: Batch | Params,
    config: Config | None = None,
    *,
    series: bool = False,
    chunk_size: int | None = None,
    devices=None,
    progress: bool = False,
    checkpoint: str | os.PathLike | None = None,
    fresh: bool = False,
) -> Result:
    """Simulate a batch of scenarios: one ``vmap`` under one compile.

    Args:
        batch: a :class:`Batch` (from ``grid``/``sample``) or ``Params`` whose varied leaves
            are 1-D arrays of one common length.
        config: static choices, shared by the whole batch.
        series: also return time series (n_samples x 14 values per scenario).
        chunk_size: scenarios per compiled call (default 256, rounded up to a multiple of
            the devices). Every chunk has this shape, the last one (or a smaller batch)
            padded with copies of the last scenario, so batches of any size share one
            compile per configuration; a handful of expensive scenarios (exact full-memory
            GL) run faster with a smaller ``chunk_size``.
        devices: devices to shard the batch axis over (default: all local devices).
        progress: print a progress line per chunk (with several processes: process 0's).
        checkpoint: NPZ path; finished chunks are saved there atomically after each chunk and
            reloaded on a rerun of the same batch (same values, config, series and chunking:
            a fingerprint is stored with them), so an interrupted sweep loses nothing. The
            path is checked before any work; a corrupt checkpoint, or one written for
            another batch or config, raises ``ValueError`` naming the file.
        fresh: do not read an existing checkpoint: start over (the first finished chunk
            replaces it).

    With ``jax.distributed`` started (:func:`start_processes`, ``jax.process_count() > 1``),
    every process calls this with the same arguments: process ``i`` of ``n`` runs chunks
    ``i * m ... (i + 1) * m - 1`` (``m = ceil(chunks / n)``; past the last chunk, copies of
    the last scenario) on its local devices, each chunk exactly as a one-process run with
    as many local devices runs it, so every scenario's numbers are the same bit for bit.
    Each process checkpoints its own chunks (:func:`process_checkpoint`), and every process
    returns all the rows, in scenario order. A process given another batch, config or
    chunking than process 0 makes every process raise ``ValueError``.

    Returns:
        ``Result`` with a leading batch axis on every leaf (NumPy arrays); the per-scenario
        ``metrics.status`` says ok / saturated / diverged.

    Raises ``ValueError`` before any work for bad input, and when the estimated memory of a
    chunk (and of the gathered results) exceeds the memory available. It runs compiled
    chunks and returns NumPy arrays, so it cannot be traced: inside ``jax.grad``, ``jit`` or
    ``vmap`` it raises ``ValueError`` pointing to :func:`simulate_vmap`.
    """
    leaves = jax.tree.leaves(batch.params if isinstance(batch, Batch) else batch)
    if any(isinstance(leaf, jax.core.Tracer) for leaf in leaves):
        raise ValueError(
            "simulate_batch was given traced parameters (inside jax.grad, jit or vmap): it runs "
            "compiled chunks and returns NumPy arrays; allowed there: flexjax.simulate_vmap "
            "(the same loop, traceable and differentiable)"
        )
    params, config = _inputs(batch, config)
    axes, axes_key, size = batch_axes(params)
    devices = list(jax.local_devices() if devices is None else devices)
    chunk_size = DEFAULT_CHUNK if chunk_size is None else _chunk_size(chunk_size)
    chunk_size = -(-chunk_size // len(devices)) * len(devices)  # a multiple of the devices
    if not isinstance(fresh, bool):
        raise ValueError(f"fresh = {fresh!r}; allowed: True or False")
    processes, rank = jax.process_count(), jax.process_index()
    if any(d.process_index != rank for d in devices):
        raise ValueError(
            f"devices = {devices!r} include devices of other processes; allowed: devices of "
            "this process (jax.local_devices()): every process runs its own chunks"
        )
    n_chunks = -(-size // chunk_size)
    share = process_share(n_chunks)  # the chunks of this process
    own, first = len(share), share.start
    layout = () if processes == 1 else (rank, processes, len(devices))
    if processes > 1:
        batch_digest = _fingerprint(params, config, series, chunk_size, processes)
        check_same_everywhere(batch_digest, what="batch, config or chunking")
    if checkpoint is not None:
        checkpoint = str(check_checkpoint(process_checkpoint(checkpoint), what="checkpoint"))
    itemsize = np.dtype(config.dtype).itemsize
    host_values = _series_values(series) * config.n_samples  # chunks, then concatenated: 2x
    host_bytes = 2 * own * processes * chunk_size * host_values * itemsize
    _check_chunks_fit(
        "simulate_batch", config, series, axes, chunk_size, devices, host_bytes,
        n_knots(params.gains),
    )  # fmt: skip
    treedef = jax.tree_util.tree_structure(params)

    def compiled():  # results come back as NumPy arrays: never differentiated
        return _compiled(axes_key, treedef, config.primal(), series, known_zeros(params))

    def template():  # the shapes of one chunk's result, traced only to check a checkpoint
        return jax.eval_shape(compiled(), _take(params, axes_key, np.zeros(chunk_size, int)))

    chunks = []
    digest = _fingerprint(params, config, series, chunk_size, *layout) if checkpoint else ""
    if checkpoint and not fresh and os.path.exists(checkpoint):
        chunks = _load_chunks(checkpoint, digest, template)[:own]
    fn = compiled()
    label = "simulate_batch" + (f" (process {rank} of {processes})" if processes > 1 else "")
    start, end = first * chunk_size, min((first + own) * chunk_size, size)
    with Progress(own, label, enabled=progress and rank == 0) as bar:
        bar.update(len(chunks), "(from checkpoint)" if chunks else "")
        for c in range(first + len(chunks), first + own):
            index = np.arange(c * chunk_size, (c + 1) * chunk_size)
            index = np.minimum(index, size - 1)  # pad the last chunk by repeating a scenario
            part = _shard(_take(params, axes_key, index), axes_key, devices)
            out = jax.device_get(fn(part))
            chunks.append(out)
            if checkpoint:
                _save_chunks(checkpoint, chunks, digest)
            done = min((c + 1) * chunk_size, size) - start
            bar.update(1, f"{done}/{end - start} scenarios")
    rows = jax.tree.map(lambda *xs: np.concatenate(xs, axis=0), *chunks)
    result = jax.tree.map(lambda x: x[:size], gather_rows(rows))
    return result


def simulate_vmap(params: Params, config: Config | None = None, *, series: bool = False):
    """The batched closed loop as one differentiable JAX function (no chunking).

    Leaves of ``params`` with a leading axis are batched, the others shared. Use this
    inside ``jax.grad``/``jax.jit`` (e.g. for robust tuning); use :func:`simulate_batch` for
    large sweeps (chunks, sharding, progress, checkpoints). A batch whose estimated memory
    exceeds the memory available is refused (``ValueError``) before anything is traced.
    """
    params, config = _inputs(params, config)
    axes, axes_key, size = batch_axes(params)
    check_fits(
        "simulate_vmap",
        config,
        series_values=_series_values(series),
        scenarios=size,
        batched_orders=_gains_batched(axes),
        knots=n_knots(params.gains),
        hints=("fewer scenarios per call (simulate_batch runs them in chunks)",),
    )
    leaves, treedef = jax.tree_util.tree_flatten(params)
    top_level = not any(isinstance(leaf, jax.core.Tracer) for leaf in leaves)
    compiled = config.primal() if top_level else config  # concrete: never differentiated
    return _compiled(axes_key, treedef, compiled, series, known_zeros(params), top_level)(params)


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
        self.function = _compiled(
            self.axes_key, self.treedef, config.primal(), series, known_zeros(params)
        )
        start = time.perf_counter()
        lowered = self.function.lower(self.place(params))
        traced = time.perf_counter()
        self.compiled = lowered.compile()
        self.trace_s, self.compile_s = traced - start, time.perf_counter() - traced

    def place(self, params: Params, start: int = 0) -> Params:
        """Scenarios ``start, ..., start + chunk_size - 1`` of ``params`` on the devices
        (indices past the end repeat the last scenario)."""
        if isinstance(params, Batch):
            params = params.params
        if not isinstance(params, Params):
            raise TypeError(f"BatchProgram.place: params = {type(params).__name__}; allowed: "
                            "a flexjax.Batch or its batched flexjax.Params")  # fmt: skip
        _, axes_key, size = batch_axes(params)
        if tuple(axes_key) != tuple(self.axes_key):
            raise ValueError(
                "BatchProgram.place: these params are batched over other leaves than the "
                "batch the program was compiled for; allowed: a batch over the same fields "
                "(compile another program for this one)"
            )
        if not (is_integer(start) and 0 <= start < size):
            raise ValueError(f"BatchProgram.place: start = {start!r}; allowed: an integer in "
                             f"[0, {size}) (the batch's scenarios)")  # fmt: skip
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
    params, config = _inputs(batch, config)
    axes, _, _ = batch_axes(params)
    chunk_size = _chunk_size(chunk_size)
    devices = list(jax.local_devices() if devices is None else devices)
    chunk_size = -(-chunk_size // len(devices)) * len(devices)
    _check_chunks_fit(
        "compile_batch", config, series, axes, chunk_size, devices, 0, n_knots(params.gains)
    )
    return BatchProgram(params, config, chunk_size, series, devices)
