"""Batches of scenarios: grids (products of value lists) and seeded random samples.

A parameter is named by its path, ``"environment.k_e"``, ``"plant.m"``, ``"gains.mu"``, or by
its bare field name when that is unambiguous outside the nominal model (``"k_e"``, ``"m"``
means the TRUE plant's m: the controller's nominal model changes only when named,
``"nominal.m"``).
"""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np

from .._base.pytree import is_integer, is_real_number, list_to_batch
from .._plant.params import Params

GROUPS = ("plant", "nominal", "environment", "impedance", "gains", "band")
_BARE_SEARCH = ("plant", "environment", "impedance", "gains")


def resolve(name: str) -> tuple[str, str]:
    """``"k_e"`` -> ``("environment", "k_e")``; ``"nominal.m"`` -> ``("nominal", "m")``."""
    if not isinstance(name, str):
        raise ValueError(f"parameter name {name!r} must be a string like 'environment.k_e'")
    if "." in name:
        group, field = name.split(".", 1)
        if group not in GROUPS:
            raise ValueError(
                f"parameter {name!r}: unknown group {group!r}; allowed: {list(GROUPS)}"
            )
        cls = type(getattr(Params(), group))
        if field not in cls.field_names:
            raise ValueError(
                f"parameter {name!r}: {cls.__name__} has no field {field!r}; "
                f"allowed: {list(cls.field_names)}"
            )
        return group, field
    hits = [g for g in _BARE_SEARCH if name in type(getattr(Params(), g)).field_names]
    if not hits:
        raise ValueError(
            f"unknown parameter {name!r}; allowed: a field of "
            f"{', '.join(_BARE_SEARCH)} (or nominal.<field>), e.g. 'k_e', 'plant.m', 'gains.mu'"
        )
    return hits[0], name


def set_values(base: Params, values: dict) -> Params:
    """``base`` with the named parameters replaced (scalars or 1-D batches), validated."""
    groups = {g: {} for g in GROUPS}
    for name, value in values.items():
        group, field = resolve(name)
        groups[group][field] = value
    changes = {g: getattr(base, g).replace(**fields) for g, fields in groups.items() if fields}
    return base.replace(**changes) if changes else base


@dataclasses.dataclass(frozen=True)
class Batch:
    """A batch of scenarios: batched ``params`` and the table of varied values."""

    params: Params  # varied leaves have shape (size,), the others are scalars
    values: dict  # parameter path -> np.ndarray of shape (size,)

    @property
    def size(self) -> int:
        return len(next(iter(self.values.values()))) if self.values else 1


def _as_list(name, values):
    label = f"grid values for {name!r}"
    if isinstance(values, (list, tuple)):
        arr = list_to_batch(label, values, "a real number")
    else:
        arr = np.asarray(values)
    if arr.dtype.kind not in "fiu":
        raise ValueError(f"{label} = {values!r} has dtype {arr.dtype}; allowed: real numbers")
    if arr.ndim != 1 or arr.size == 0:
        raise ValueError(f"{label} must be a non-empty 1-D list, got {values!r}")
    return arr.astype(float)


def _real(name: str, which: str, value) -> float:
    if not is_real_number(value):
        raise ValueError(f"range for {name!r}: {which} = {value!r} is not a real number")
    return float(value)


def grid(base: Params, values: dict) -> Batch:
    """The product of value lists, e.g. ``grid(p, {"plant.m": [..], "plant.v": [..]})``.

    The first name varies slowest.
    """
    if not values:
        raise ValueError("grid needs at least one parameter with a list of values")
    names = [".".join(resolve(n)) for n in values]
    lists = [_as_list(n, v) for n, v in zip(names, values.values())]
    combos = np.array(list(itertools.product(*lists)), dtype=float)
    table = {n: combos[:, i] for i, n in enumerate(names)}
    return Batch(set_values(base, table), table)


def _check_room(n: int, columns: int) -> None:
    """``ValueError`` with the estimate if ``n`` scenarios of ``columns`` drawn parameters
    (float64; drawn, then set in the parameters: twice) would not fit in host memory."""
    from .._loop.memory import _size, available_bytes

    needed = 2 * n * columns * 8
    available, source = available_bytes()
    if available is not None and needed > available:
        raise ValueError(
            f"n = {n} scenarios of {columns} drawn parameter(s) would need about "
            f"{_size(needed)} of memory but {_size(available)} are available ({source}); "
            f"allowed: n <= {available // (2 * columns * 8)} here (or fewer in chunks of "
            "separate runs)"
        )


def sample(base: Params, ranges: dict, n: int, seed: int = 0) -> Batch:
    """``n`` seeded random scenarios; ``ranges[name] = (low, high)`` (uniform) or
    ``(low, high, "log")`` (log-uniform)."""
    if not is_integer(n) or n < 1:
        raise ValueError(f"n = {n!r} scenarios; allowed: an integer >= 1")
    if not is_integer(seed) or seed < 0:
        raise ValueError(f"seed = {seed!r}; allowed: an integer >= 0")
    n, seed = int(n), int(seed)
    if not ranges:
        raise ValueError("sample needs at least one parameter range")
    _check_room(n, len(ranges))
    rng = np.random.default_rng(seed)
    table = {}
    for name, spec in ranges.items():
        path = ".".join(resolve(name))
        if not isinstance(spec, (tuple, list)) or len(spec) not in (2, 3):
            raise ValueError(
                f"range for {name!r} = {spec!r}; allowed: (low, high) or (low, high, 'log')"
            )
        low, high = _real(name, "low", spec[0]), _real(name, "high", spec[1])
        kind = spec[2] if len(spec) == 3 else "uniform"
        if kind not in ("uniform", "log"):
            raise ValueError(f"range kind for {name!r} = {kind!r}; allowed: 'uniform' or 'log'")
        if not (math.isfinite(low) and math.isfinite(high)) or low > high:
            raise ValueError(
                f"range for {name!r} = ({low!r}, {high!r}); allowed: finite low <= high"
            )
        if kind == "log":
            if low <= 0:
                raise ValueError(f"log-uniform range for {name!r} needs low > 0, got {low!r}")
            table[path] = np.exp(rng.uniform(np.log(low), np.log(high), n))
        else:
            table[path] = rng.uniform(low, high, n)
    return Batch(set_values(base, table), table)


def relative_range(base: Params, name: str, low: float, high: float, log: bool = False):
    """``(base*(1+low), base*(1+high))`` for a parameter, e.g. m +/- 25 %."""
    group, field = resolve(name)
    value = float(getattr(getattr(base, group), field))
    spec = (value * (1 + low), value * (1 + high))
    return (*spec, "log") if log else spec
