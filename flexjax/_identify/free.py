"""The parameters an identification fits: names, scales and bounds.

A free parameter is a numeric field of the true plant (``plant.J``), the environment
(``environment.k_e``) or the controller's nominal model (``nominal.m``, for a
controller-model fit). The fit works in z: a positive parameter (a field whose validity
range starts at 0) as z = log x, so it stays positive; any other as z = x / |start|,
projected onto its validity range (``Params`` enforces the same ranges).
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from .._base.pytree import is_real
from .._batch.scenarios import resolve
from .._plant.params import Params

DEFAULT_FREE = (
    "plant.J",
    "plant.v",
    "plant.gamma_c",
    "plant.m",
    "plant.K1",
    "plant.xi",
    "environment.k_e",
    "environment.v_e",
)
GROUPS = ("plant", "environment", "nominal")
# Where a search range is not given, these parameters are scanned over the robustness
# ranges (tuning's robust mode): nobody knows their wall in advance.
DEFAULT_RANGES = {"environment.k_e": (10.0, 1000.0), "environment.v_e": (0.1, 10.0)}
IDENTIFY_FREE = DEFAULT_FREE  # the public name (flexjax.IDENTIFY_FREE)


class FreeParameter(NamedTuple):
    """One fitted parameter and how the fit moves it."""

    name: str  # "plant.J"
    group: str
    field: str
    start: float  # its value in the starting params
    log: bool  # z = log x (else z = x / scale)
    scale: float  # 1 for log, else |start| (or 1 when start is 0)
    low: float  # validity range in natural units (open ends nudged inside)
    high: float
    unit: str

    def to_z(self, x):
        return np.log(x) if self.log else x / self.scale

    def from_z(self, z):
        return jnp.exp(z) if self.log else z * self.scale

    def z_bounds(self) -> tuple[float, float]:
        if self.log:
            low = math.log(self.low) if self.low > 0 else -math.inf
            return low, math.log(self.high) if math.isfinite(self.high) else math.inf
        return self.low / self.scale, self.high / self.scale


def free_parameters(names, params: Params) -> tuple[FreeParameter, ...]:
    """The :class:`FreeParameter` of each name (``"plant.J"``, or a bare ``"J"``: the true
    plant's), checked: ``ValueError`` for an unknown, repeated or non-fittable name or a
    start that is not one scalar value."""
    if isinstance(names, str) or not hasattr(names, "__iter__"):
        raise ValueError(
            f"free = {names!r}; allowed: a list of parameter names such as {list(DEFAULT_FREE[:3])}"
        )
    names = list(names)
    if not names:
        raise ValueError(f"free = []; allowed: at least one parameter, e.g. {list(DEFAULT_FREE)}")
    out, seen = [], {}
    for given in names:
        group, field = resolve(given)
        name = f"{group}.{field}"
        if group not in GROUPS:
            raise ValueError(
                f"free parameter {given!r}: {group} fields are the controller's settings, "
                f"known from the params, not fitted; allowed: fields of {', '.join(GROUPS)}"
            )
        if name in seen:
            raise ValueError(
                f"free parameter {given!r} is given twice (as {seen[name]!r}); allowed: each "
                "parameter once"
            )
        seen[name] = given
        owner = getattr(params, group)
        meta = next(f.metadata for f in dataclasses.fields(owner) if f.name == field)
        value = np.asarray(getattr(owner, field))
        if value.ndim != 0 or not is_real(value.item()):
            raise ValueError(
                f"free parameter {name}: its start has shape {value.shape}; allowed: one "
                "scalar value (identify fits one arm, not a batch)"
            )
        start = float(value)
        low, high = float(meta["low"]), float(meta["high"])
        positive = low == 0.0 and start > 0.0
        if meta["low_open"] and not positive:
            low += 1e-12 * max(abs(low), 1.0)
        if meta["high_open"]:
            high = high - 1e-12 * max(abs(high), 1.0)
        scale = 1.0 if positive else (abs(start) if start != 0.0 else 1.0)
        out.append(FreeParameter(name, group, field, start, positive, scale, low, high,
                                 meta["unit"]))  # fmt: skip
    return tuple(out)


def with_values(params: Params, free: tuple[FreeParameter, ...], values) -> Params:
    """``params`` with the free parameters set to ``values`` (natural units; traceable)."""
    groups: dict[str, dict] = {}
    for p, value in zip(free, values):
        groups.setdefault(p.group, {})[p.field] = value
    return params.replace(**{g: getattr(params, g).replace(**f) for g, f in groups.items()})


def with_z(params: Params, free: tuple[FreeParameter, ...], z) -> Params:
    """``params`` with the free parameters at the fit coordinates ``z`` (traceable)."""
    return with_values(params, free, [p.from_z(z[i]) for i, p in enumerate(free)])


def start_z(free: tuple[FreeParameter, ...]) -> np.ndarray:
    return np.array([p.to_z(p.start) for p in free], dtype=float)


def values_of(free: tuple[FreeParameter, ...], z) -> np.ndarray:
    """Natural values of the fit coordinates ``z`` (NumPy)."""
    return np.array([float(np.exp(z[i])) if p.log else float(z[i] * p.scale)
                     for i, p in enumerate(free)])  # fmt: skip


def bounds(free: tuple[FreeParameter, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds of z."""
    pairs = [p.z_bounds() for p in free]
    return np.array([a for a, _ in pairs]), np.array([b for _, b in pairs])


def check_ranges(ranges, free: tuple[FreeParameter, ...]) -> dict[str, tuple[float, float]]:
    """Search ranges by full name, for free parameters only, within their validity
    ranges; ``ValueError`` naming the first bad one."""
    by_name = {p.name: p for p in free}
    if ranges is None:
        return {k: v for k, v in DEFAULT_RANGES.items() if k in by_name}
    if not isinstance(ranges, dict):
        raise ValueError(f"ranges = {ranges!r}; allowed: a dict name -> (low, high)")
    out = {}
    for given, spec in ranges.items():
        group, field = resolve(given)
        name = f"{group}.{field}"
        if name not in by_name:
            raise ValueError(
                f"ranges[{given!r}]: {name} is not free; allowed: ranges of the free "
                f"parameters {list(by_name)}"
            )
        if not (isinstance(spec, (tuple, list)) and len(spec) == 2 and all(map(is_real, spec))):
            raise ValueError(f"ranges[{given!r}] = {spec!r}; allowed: (low, high), two numbers")
        low, high = float(spec[0]), float(spec[1])
        p = by_name[name]
        if not (math.isfinite(low) and math.isfinite(high) and low < high):
            raise ValueError(f"ranges[{given!r}] = {spec!r}; allowed: finite low < high")
        if low < p.low or high > p.high or (p.log and low <= 0):
            raise ValueError(
                f"ranges[{given!r}] = {spec!r} leaves {name}'s validity range "
                f"[{p.low:g}, {p.high:g}]; allowed: a range inside it"
                + (" (> 0: it is fitted on a log scale)" if p.log else "")
            )
        out[name] = (low, high)
    return out
