"""Memory estimates: a run whose series, histories or batch will not fit is refused before
anything is allocated, with the bytes it needs, the bytes free and how to reduce them.

The estimate is arithmetic on the shapes a run will allocate (nothing is traced): the
per-sample scan inputs, the series (n_samples x 14 values per scenario, stacked by blocks
then trimmed: counted twice), each fractional operator's state and constants
(``FractionalOperator.memory_bytes``; GL: the history and its weight slab), times the
scenarios on a device, and for ``simulate_batch`` the results gathered on the host. It
counts the main buffers only, so a refused run would not have fitted.
"""

from __future__ import annotations

import math
import os

import jax
import numpy as np

from .._control.surfaces import get_surface
from .._fractional.operators import get_operator
from .config import Config

# Free bytes to assume instead of measuring (tests; or to overrule a wrong measurement).
OVERRIDE = "FLEXJAX_AVAILABLE_MEMORY"
SCAN_INPUTS = 6  # per-sample scan inputs: k, offset, t, theta_d and its two derivatives


def _host_available() -> tuple[int | None, str]:
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024, "MemAvailable of /proc/meminfo"
    except (OSError, ValueError, IndexError):
        pass
    try:
        pages = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None, "unknown"
    return int(pages), "free physical pages"


def available_bytes(device=None) -> tuple[int | None, str]:
    """Free bytes for a run on ``device`` and where the number comes from.

    ``FLEXJAX_AVAILABLE_MEMORY`` (bytes) if set; else a device with its own memory (a GPU)
    reports ``bytes_limit - bytes_in_use``; else the host's MemAvailable (/proc/meminfo, or
    the free physical pages of ``os.sysconf``). ``None`` when nothing can tell.
    """
    override = os.environ.get(OVERRIDE, "").strip()
    if override:
        try:
            number = float(override)
        except ValueError:
            number = math.nan
        if not (math.isfinite(number) and number >= 0):  # nan, inf, 1e999, -1, abc
            raise ValueError(f"{OVERRIDE} = {override!r}; allowed: a finite number of bytes >= 0")
        value = int(number)
        return value, OVERRIDE
    stats = None
    if device is not None and device.platform != "cpu":
        try:
            stats = device.memory_stats()
        except Exception:  # pragma: no cover - backends without statistics
            stats = None
    if stats and "bytes_limit" in stats:
        free = int(stats["bytes_limit"]) - int(stats.get("bytes_in_use", 0))
        return free, f"free memory of {device}"
    return _host_available()


def run_bytes(
    config: Config, *, series_values: int, batched_orders: bool, knots: int = 1
) -> tuple[dict, dict]:
    """Bytes of one run by part: ``(shared, per_scenario)``.

    ``shared`` is allocated once per device whatever the batch, ``per_scenario`` once per
    scenario; ``series_values`` values are recorded per sample (0: no series), and the
    operators' constants are per scenario when ``batched_orders`` (the gains are batched);
    scheduled gains of ``knots`` knots hold every order at every knot.
    """
    itemsize = np.dtype(config.dtype).itemsize
    index = 8 if jax.config.jax_enable_x64 else 4
    block = config.block_size
    n_total = -(-config.n_samples // block) * block
    shared = {"scan inputs": n_total * (2 * index + (SCAN_INPUTS - 2) * itemsize)}
    per_scenario = {"series": 2 * series_values * n_total * itemsize}
    surface, operator = get_surface(config.surface), get_operator(config.fractional)
    state = constants = 0
    for orders in (surface.error_orders, surface.rate_orders):
        if orders:
            s, c = operator.memory_bytes(
                len(orders) * knots, config=config, n_total=n_total, itemsize=itemsize
            )
            state, constants = state + int(s), constants + int(c)
    per_scenario[f"{config.fractional} operator state"] = state
    weights = f"{config.fractional} operator weights"
    (per_scenario if batched_orders else shared)[weights] = constants
    return shared, per_scenario


def _size(n: int) -> str:
    for unit, scale in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= scale:
            return f"{n / scale:.3g} {unit}"
    return f"{n} B"


def _hints(config: Config, parts: dict, more: tuple) -> list[str]:
    hints = []
    if parts.get("series", 0) > 0:
        hints.append("series=False")
    hints.append(
        f"a shorter Config.horizon ({config.horizon:g} s at dt = {config.dt:g} s is "
        f"{config.n_samples} samples)"
    )
    hints.extend(more)
    if any(v > 0 for k, v in parts.items() if k.startswith("gl ")):
        hints.append("Config(fractional='soe') (no GL weight slab)")
        hints.append("a shorter Config.history_length")
    return hints


def check_fits(
    what: str,
    config: Config,
    *,
    series_values: int,
    scenarios: int = 1,
    batched_orders: bool = False,
    devices=None,
    host_bytes: int = 0,
    hints: tuple = (),
    knots: int = 1,
    state_bytes: int = 0,
) -> None:
    """Raise ``ValueError`` if ``what`` (a run of ``scenarios`` scenarios split over
    ``devices``, plus ``host_bytes`` of results gathered on the host) will not fit.

    The message names the bytes needed and available, the largest parts, and how to
    reduce them (``hints`` adds the caller's own, e.g. a smaller chunk_size).
    """
    devices = list(jax.local_devices()[:1] if devices is None else devices) or [None]
    shared, per_scenario = run_bytes(
        config, series_values=series_values, batched_orders=batched_orders, knots=knots
    )
    on_device = -(-scenarios // len(devices))
    parts = dict(shared)
    for name, value in per_scenario.items():
        parts[name] = parts.get(name, 0) + value * on_device
    if state_bytes:  # a caller's own estimate of each scenario's parameters and state
        parts["parameters and state"] = state_bytes * on_device
    device_bytes = sum(parts.values())
    available, source = available_bytes(devices[0])
    own_memory = source.startswith("free memory of")
    if own_memory:  # a GPU: its own memory per device; the results come back to the host
        needed = device_bytes
    else:  # host devices share the host's memory
        parts = {name: value * len(devices) for name, value in parts.items()}
        needed = device_bytes * len(devices) + host_bytes
    if host_bytes:
        parts["results on the host"] = host_bytes
    if available is not None and needed > available:
        _refuse(what, config, needed, available, source, parts, hints)
    if own_memory and host_bytes:
        host_available, host_source = _host_available()
        if host_available is not None and host_bytes > host_available:
            host_parts = {"results on the host": host_bytes}
            _refuse(what, config, host_bytes, host_available, host_source, host_parts, hints)


def _refuse(what, config, needed, available, source, parts, hints) -> None:
    largest = sorted(((v, k) for k, v in parts.items() if v > 0), reverse=True)[:4]
    breakdown = ", ".join(f"{k} {_size(v)}" for v, k in largest)
    raise ValueError(
        f"{what} would need about {_size(needed)} ({needed} bytes) of memory but "
        f"{_size(available)} ({available} bytes) are available ({source}): {breakdown}; "
        f"to reduce it: {', '.join(_hints(config, parts, hints))}"
    )


# A batched scenario's parameters, carry and metrics, float64, at least (measured: a
# batch of 1e8 PD^mu scenarios asked XLA for 1,454 bytes each in one buffer)
SCENARIO_BYTES = 2048


def check_memory(config: Config, scenarios: int, *, what: str = "the run",
                 batched_gains: bool = False, hints: tuple = ()) -> None:  # fmt: skip
    """``ValueError`` naming ``what``, the bytes needed and available, unless ``scenarios``
    10 s runs of ``config`` without series (gains batched: ``batched_gains``) fit in this
    machine's memory: for a caller that builds its own batched programs (benchmarks)."""
    check_fits(what, config, series_values=0, scenarios=int(scenarios),
               batched_orders=batched_gains, state_bytes=SCENARIO_BYTES,
               hints=tuple(hints))  # fmt: skip
