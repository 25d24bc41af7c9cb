"""What the benchmarks measure: the fractional methods, the gradient modes, the surfaces'
fractional orders and the Config of a row."""

from __future__ import annotations

import re

import flexjax as fj

from ..options import make_config

METHODS = ("gl-full", "gl-1000", "soe")
GRADIENT_MODES = ("primal", "grad", "jacfwd")
DTYPE = "float64"


def n_ops(surface: str) -> tuple[int, ...]:
    """The number of fractional orders the surface applies to e and to e' (one GL weight
    slab each), or () for a surface without any."""
    s = fj.get_surface(surface)
    orders = (len(s.error_orders), len(s.rate_orders))
    return orders if any(orders) else ()


FRACTIONAL_SURFACES = tuple(s for s in fj.SURFACES if n_ops(s))


def label(surface: str) -> str:
    """The surface's name in plain text (``PD^mu``)."""
    return fj.get_surface(surface).label


def parse_method(method: str) -> tuple[str, int | None]:
    """``gl-full`` / ``gl-<N>`` / ``soe`` -> (Config.fractional, Config.history_length)."""
    if method == "soe":
        return "soe", None
    if method == "gl-full":
        return "gl", None
    match = re.fullmatch(r"gl-(\d+)", method)
    if match is None or int(match.group(1)) < 1:
        raise ValueError(f"method {method!r}; allowed: gl-full, gl-<N> (N >= 1) or soe")
    return "gl", int(match.group(1))


def bench_config(
    surface: str,
    *,
    dtype: str = DTYPE,
    history: int | None = None,
    fractional: str = "gl",
    horizon: float | None = None,
    integration: str = "hybrid",
) -> fj.Config:
    """The Config of a row: the metric windows clipped to a short ``horizon`` (as
    :func:`experiments.options.make_config`) and ``history`` clipped to the run's samples."""
    config = make_config(surface, dtype=dtype, horizon=horizon)
    if history is not None:
        history = min(int(history), config.n_samples)
    return config.replace(history_length=history, fractional=fractional, integration=integration)
