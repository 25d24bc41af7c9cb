"""Several processes, one batch: JAX's multi-controller runtime (``jax.distributed``).

Every process runs the same program on the same inputs; :func:`simulate_batch` gives each
process its own contiguous share of the chunks, runs them on its local devices with the
executable a one-process run uses for the same chunk, and gathers every process's rows in
scenario order onto every process (``jax.experimental.multihost_utils.process_allgather``).
Only process 0 should write reports (:func:`is_main_process`); each process keeps its own
checkpoint (:func:`process_checkpoint`).
"""

from __future__ import annotations

import contextlib
import itertools
import os
import socket
import time
from pathlib import Path

import jax
import numpy as np

from .._base.pytree import is_integer

LOOPBACK = ("127.0.0.1", "localhost", "::1", "[::1]")


def check_coordinator(address: str, *, what: str = "coordinator") -> tuple[str, int]:
    """``(host, port)`` of ``HOST:PORT``; ``ValueError`` naming ``what`` otherwise."""
    host, _, port = str(address).rpartition(":")
    if not host or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise ValueError(
            f"{what} {address!r}; allowed: HOST:PORT with a port in 1-65535 "
            "(e.g. 127.0.0.1:12345, node001:12345)"
        )
    return host, int(port)


def check_processes(num_processes, process_id) -> tuple[int, int]:
    """``(num_processes, process_id)`` checked: ``num_processes >= 1`` and
    ``0 <= process_id < num_processes``; ``ValueError`` naming them otherwise."""
    if not is_integer(num_processes) or num_processes < 1:
        raise ValueError(f"num_processes = {num_processes!r}; allowed: an integer >= 1")
    if not is_integer(process_id) or not 0 <= process_id < num_processes:
        raise ValueError(
            f"process_id = {process_id!r}; allowed: an integer in 0-{int(num_processes) - 1} "
            f"(num_processes = {num_processes})"
        )
    return int(num_processes), int(process_id)


def _reach(host: str, port: int, process_id: int, num_processes: int, timeout_s) -> None:
    """Before JAX's own wait (a native one that ignores Ctrl-C and aborts the process at its
    timeout): the coordinator's host must resolve, and a process other than 0 waits here,
    interruptibly, until the coordinator accepts connections; ``ConnectionError`` in one line
    otherwise (within ``timeout_s``)."""
    who = f"process {process_id} of {num_processes}"
    try:
        socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except OSError as exc:
        raise ConnectionError(
            f"{who}: the coordinator {host}:{port} does not resolve ({exc.strerror or exc}); "
            "allowed: a host name or address every process can reach"
        ) from None
    if process_id == 0:  # process 0 starts the coordinator service itself
        return
    deadline = time.monotonic() + float(timeout_s)
    while True:
        try:
            with socket.create_connection((host, port), timeout=1.0):
                return
        except OSError:
            if time.monotonic() >= deadline:
                raise ConnectionError(
                    f"{who}: no coordinator at {host}:{port} within {timeout_s} s (is process 0 "
                    "running?)"
                ) from None
            time.sleep(0.2)


def start_processes(
    coordinator: str,
    *,
    num_processes: int,
    process_id: int,
    timeout_s: int = 300,
) -> bool:
    """Join the ``num_processes`` processes of one run (``jax.distributed.initialize``).

    Call it first in every process, before any JAX computation, with the same
    ``coordinator`` (``HOST:PORT`` of process 0, reachable from every process) and each
    process's own ``process_id``. On CPUs the collectives are Gloo's (TCP). A loopback
    coordinator (``127.0.0.1``) is also bound on loopback only. Returns False (and does
    nothing) for one process. Raises ``ValueError`` for bad values or when JAX has already
    started, and ``ConnectionError`` when the processes do not meet within ``timeout_s``.
    """
    host, port = check_coordinator(coordinator)
    num_processes, process_id = check_processes(num_processes, process_id)
    if num_processes == 1:
        return False
    from jax._src import xla_bridge

    if jax.distributed.is_initialized() or xla_bridge.backends_are_initialized():
        raise ValueError(
            "jax.distributed must start before the first JAX computation; allowed: call "
            "flexjax.start_processes first in the process"
        )
    if jax.config.jax_cpu_collectives_implementation is None:
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
    _reach(host, port, process_id, num_processes, timeout_s)
    bind = f"{host}:{port}" if host in LOOPBACK else None
    try:
        jax.distributed.initialize(
            f"{host}:{port}", num_processes=num_processes, process_id=process_id,
            initialization_timeout=int(timeout_s), coordinator_bind_address=bind,
        )  # fmt: skip
    except Exception as exc:  # JAX raises its own runtime errors
        reason = " ".join(str(exc).split())[:300] or type(exc).__name__
        raise ConnectionError(
            f"process {process_id} of {num_processes} could not join the coordinator "
            f"{host}:{port} ({reason})"
        ) from None
    return True


def process_share(n_chunks: int) -> range:
    """The chunks of a run shared by every process that this process runs: process i of N
    takes i m, ..., (i + 1) m - 1 with m = ceil(n_chunks / N) (indices past n_chunks are the
    caller's padding); ``range(n_chunks)`` for one process."""
    per = -(-n_chunks // jax.process_count())
    first = jax.process_index() * per
    return range(first, first + per)


def is_main_process() -> bool:
    """Whether this is process 0 (the one that prints and writes reports)."""
    return jax.process_index() == 0


def process_checkpoint(path: str | os.PathLike) -> Path:
    """The checkpoint file this process reads and writes for ``path``: ``path`` itself in
    a one-process run, else ``<stem>.process<i>-of-<n><suffix>`` beside it."""
    path = Path(path)
    if jax.process_count() == 1:
        return path
    name = f"{path.stem}.process{jax.process_index()}-of-{jax.process_count()}{path.suffix}"
    return path.with_name(name)


_ARRIVALS = itertools.count()  # collectives so far: every process makes them in one order


def _wait_for_peers(poll_s: float = 0.05) -> None:
    """Until every process has reached this collective, through the coordinator's key-value
    store, polled (Ctrl-C works): the collectives library gives a peer only 30 s to arrive,
    and a process with less work (a resumed study) may wait far longer for a busy one."""
    from jax._src import distributed

    client = getattr(distributed.global_state, "client", None)
    if client is None or jax.process_count() == 1:
        return
    prefix = f"flexjax/arrived/{next(_ARRIVALS)}"
    client.key_value_set(f"{prefix}/{jax.process_index()}", "1")
    for rank in range(jax.process_count()):
        while True:
            try:
                client.key_value_try_get(f"{prefix}/{rank}")
                break
            except Exception:  # noqa: BLE001 - not there yet (JAX raises its runtime error)
                time.sleep(poll_s)


@contextlib.contextmanager
def _collective(what: str):
    """A collective whose peer process died is an expected failure: one ``ConnectionError``
    (printed as one line by the command line), not a runtime traceback. Every process
    arrives first (:func:`_wait_for_peers`)."""
    _wait_for_peers()
    try:
        yield
    except jax.errors.JaxRuntimeError as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ConnectionError(
            f"process {jax.process_index()} lost another process during {what} ({first})"
        ) from None


def sync_processes(name: str) -> None:
    """Wait until every process has reached ``sync_processes(name)`` (no-op for one)."""
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        with _collective(name):
            multihost_utils.sync_global_devices(name)


def check_same_everywhere(digest: str, *, what: str) -> None:
    """``ValueError`` on every process unless every process passed the same ``digest``
    (a :func:`fingerprint` of what ``what`` names); no-op for one process."""
    if jax.process_count() == 1:
        return
    from jax.experimental import multihost_utils

    mine = np.frombuffer(digest.encode().ljust(64)[:64], dtype=np.uint8)
    with _collective("the check that every process runs the same batch"):
        rows = multihost_utils.process_allgather(mine)
    digests = [bytes(row).decode().strip() for row in rows]
    other = next((i for i, d in enumerate(digests) if d != digests[0]), None)
    if other is not None:
        raise ValueError(
            f"process {other} has another {what} than process 0 (fingerprint "
            f"{digests[other]}, process 0: {digests[0]}); allowed: the same command, code "
            "and inputs in every process"
        )


def gather_rows(tree):
    """Every process's rows of ``tree`` (NumPy leaves with the same shapes on every
    process), concatenated along axis 0 in process order, on every process."""
    if jax.process_count() == 1:
        return tree
    from jax.experimental import multihost_utils

    with _collective("the gathering of the results"):
        return multihost_utils.process_allgather(tree, tiled=True)


def gather_objects(obj) -> list:
    """Every process's ``obj`` (anything ``json`` writes: dicts, lists, numbers, strings),
    in process order, on every process; ``[obj]`` for one process. For small results
    (runs of a study, not arrays of scenarios: :func:`gather_rows` is for those); no shared
    file system is needed."""
    if jax.process_count() == 1:
        return [obj]
    import json

    from jax.experimental import multihost_utils

    data = np.frombuffer(json.dumps(obj).encode(), dtype=np.uint8)
    with _collective("the gathering of the results"):
        sizes = multihost_utils.process_allgather(np.array([data.size], np.int64))
        padded = np.zeros(int(np.max(sizes)), np.uint8)
        padded[: data.size] = data
        rows = multihost_utils.process_allgather(padded)
    return [json.loads(bytes(row[: int(n)]).decode()) for row, n in zip(rows, sizes.ravel())]
