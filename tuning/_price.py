"""A gradient's price in simulations, measured on the machine that tunes, cached per machine.

The budget unit is one simulation of a batched population (16 members x n scenarios in one
call: what CMA-ES and random search pay). A gradient of J is charged

    price = ceil(t_gradient / t_simulation),

both timed here through the objective's own compiled calls (``objective.jitted``: the calls
the tuners make), compile excluded, best of ``repeats``. The fixed cost model of
``tuning/_cost.py`` was measured once on one machine and on the paper integration; on another
machine or another plant its charge and the real wall clock part (a gradient CMA-ES charged
1,001 simulations took twice CMA-ES's 1,024 on a 2-core AMD EPYC). :func:`priced` measures
once per machine and problem shape and caches the result in a JSON file (default
``~/.cache/flexjax/gradient_prices.json``, or ``$FLEXJAX_CACHE_DIR``), so every later run on
the same machine is charged the same price and stays deterministic. The key holds the CPU
model, the core count, the JAX version and backend, the simulation's config, d, n and the
gradient mode; the gains and scenarios do not change the price and are not in it.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import os
import time
from pathlib import Path

import jax
import numpy as np

import flexjax as fj

from ._threads import parts_of
from ._threads import population as threaded_population

POPSIZE = 16  # members of the population that defines one simulation's time
PRICES_FILE = "gradient_prices.json"


def cache_path() -> Path:
    """The cache file: ``$FLEXJAX_CACHE_DIR/gradient_prices.json`` or under ~/.cache/flexjax."""
    return fj.cache_root() / PRICES_FILE


def machine() -> dict:
    """What the price depends on beside the problem: CPU model, cores, JAX, backend."""
    model, _ = fj.cpu_info()
    return {
        "cpu": model,
        "cores": fj.available_cores(),
        "jax": jax.__version__,
        "backend": jax.default_backend(),
    }


def price_key(objective, popsize: int = POPSIZE) -> str:
    """The cache key of ``objective``'s price on this machine (a hex digest)."""
    shape = {
        "machine": machine(),
        "config": fj.config_to_dict(objective.config),
        "dim": objective.space.dim,
        "n_scenarios": objective.n_scenarios,
        "mode": objective.mode,
        "popsize": popsize,
        "threads": parts_of(popsize),  # the population as the searches evaluate it
    }
    text = json.dumps(shape, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def _seconds(fn, arg) -> float:
    start = time.perf_counter()
    jax.block_until_ready(fn(arg))
    return time.perf_counter() - start


def measure_price(objective, z, repeats: int = 5, popsize: int = POPSIZE) -> dict:
    """Time a population of ``popsize`` (default :data:`POPSIZE`; a search that evaluates
    wider calls passes their width, so the price is measured on the program it runs) and one
    gradient at ``z`` through the objective's compiled calls, alternately (so that other load
    on the machine meets both), best of ``repeats`` each: ``{"simulation_s", "gradient_s",
    "sims", "popsize"}`` (compile excluded; a simulation is one member's share of the call)."""
    if not fj.is_integer(popsize) or popsize < 1:
        raise ValueError(f"popsize = {popsize!r}; allowed: an integer >= 1")
    popsize = int(popsize)
    z = np.asarray(z, dtype=np.float64)
    Z = np.repeat(z[None], popsize, axis=0)
    # the population as the searches evaluate it (in threads where it is wide)
    calls = ((functools.partial(threaded_population, objective), Z),
             (objective.jitted.value_and_grad, z))  # fmt: skip
    for fn, arg in calls:
        jax.block_until_ready(fn(arg))  # compile and warm
    times = [[_seconds(fn, arg) for fn, arg in calls] for _ in range(repeats)]
    population, gradient = np.min(np.array(times), axis=0)
    unit = float(population) / (popsize * objective.n_scenarios)
    gradient = float(gradient)
    sims = max(math.ceil(gradient / unit), 1)
    return {"simulation_s": unit, "gradient_s": gradient, "sims": sims, "popsize": popsize}


def _read(path: Path) -> dict:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError):
        return {}
    return data if isinstance(data, dict) else {}


def _cache_file(cache) -> Path | None:
    return cache_path() if cache is True else (Path(cache) if cache else None)


def _usable(stored) -> bool:
    return isinstance(stored, dict) and fj.is_integer(stored.get("sims")) and stored["sims"] >= 1


def cached_price(
    objective, *, cache: bool | str | os.PathLike = True, popsize: int = POPSIZE
) -> dict | None:
    """The price this machine measured for ``objective``'s problem shape (and population
    width), or None (no simulation either way: what a resumed run checks its checkpoints
    with)."""
    path = _cache_file(cache)
    stored = _read(path).get(price_key(objective, popsize)) if path else None
    return {**stored, "cached": True, "cache": str(path)} if _usable(stored) else None


def unwritable(path: Path) -> str | None:
    """Why the cache file ``path`` cannot be written (None: it can), found before any work:
    the file is a folder, or the nearest existing folder above it is a file or not
    writable."""
    path = Path(path)
    if path.exists() and not path.is_file():
        return f"{path} is not a file"
    folder = path.parent
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    if not folder.is_dir():
        return f"{folder} is not a folder"
    if not os.access(folder, os.W_OK | os.X_OK):
        return f"{folder} is not writable"
    return None


def priced(
    objective, z, *, cache: bool | str | os.PathLike = True, repeats: int = 5,
    popsize: int = POPSIZE,
):  # fmt: skip
    """``objective`` with ``gradient_price`` measured on this machine (:func:`measure_price`
    with a population of ``popsize``), read from the cache when this machine has measured
    this problem shape before.

    Returns ``(objective, record)``; ``record`` holds the price, its times, whether it came
    from the cache and the cache file. ``cache=False`` measures without reading or writing;
    a path names another cache file. A cache that cannot be written (a folder in the file's
    place, an unwritable folder) is checked before the measurement: the price is measured and
    not cached, and ``record["cache_note"]`` says why."""
    path = _cache_file(cache)
    record = cached_price(objective, cache=path, popsize=popsize) if path else None
    note = unwritable(path) if path and record is None else None
    if note:  # measured, not cached; said in the record (flexjax tune prints it)
        path = None
    if record is None:
        record = {**measure_price(objective, z, repeats, popsize), "machine": machine()}
        if path:
            data = _read(path)
            data[price_key(objective, popsize)] = record
            path.parent.mkdir(parents=True, exist_ok=True)
            fj.write_json_atomic(path, data)
        record = {**record, "cached": False, "cache": str(path) if path else None}
    if note:
        record["cache_note"] = f"not cached ({note}): measured for this run only"
    return objective.replace(gradient_price=int(record["sims"])), record
