"""Frozen dataclasses registered as JAX pytrees, with range validation at construction.

Every field declared with :func:`bounded` is an array leaf (what can be batched and
differentiated): a scalar or a non-empty 1-D batch. A list or tuple of numbers is converted
to a 1-D float64 array (a batch) at construction, every element checked. Validation runs in
``__init__`` only, never when JAX rebuilds the pytree inside a transformation. The pytrees
are registered with keys, so a path names its fields (``Params.plant.m``).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import jax
import numpy as np


def is_integer(value) -> bool:
    """A Python or NumPy integer, not a bool (the one integer rule of flexjax and tuning)."""
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def is_real(value) -> bool:
    """A Python or NumPy real number (integers included), not a bool or a string."""
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(
        value, (bool, np.bool_)
    )


def bounded(
    default: float,
    *,
    low: float = -math.inf,
    high: float = math.inf,
    low_open: bool = False,
    high_open: bool = False,
    unit: str = "",
    doc: str = "",
) -> Any:
    """A float field with an allowed range, checked when the dataclass is constructed."""
    meta = dict(low=low, high=high, low_open=low_open, high_open=high_open, unit=unit, doc=doc)
    return dataclasses.field(default=default, metadata=meta)


def describe_range(meta: dict) -> str:
    """Human-readable interval, e.g. ``(0, inf)`` or ``[0.5, 1]``."""
    left = "(" if meta["low_open"] or meta["low"] == -math.inf else "["
    right = ")" if meta["high_open"] or meta["high"] == math.inf else "]"
    return f"{left}{meta['low']:g}, {meta['high']:g}{right}"


def _is_concrete(value: Any) -> bool:
    return not isinstance(value, jax.core.Tracer)


def _allowed(meta: dict) -> str:
    unit = f" {meta['unit']}" if meta["unit"] else ""
    return f"a real number in {describe_range(meta)}{unit}"


def is_real_number(value: Any) -> bool:
    """A real scalar (Python or NumPy int or float); not a bool, string, None or sequence."""
    if isinstance(value, (str, bytes, bool, np.bool_, list, tuple)) or value is None:
        return False
    try:
        arr = np.asarray(value)
    except Exception:  # pragma: no cover - exotic inputs
        return False
    return arr.ndim == 0 and arr.dtype.kind in "fiu"


def list_to_batch(label: str, values: list | tuple, allowed: str) -> np.ndarray:
    """A list (or tuple) of real numbers as a 1-D float64 batch; ``ValueError`` naming
    ``label`` and the first element that is not a number (a string, bool, None, a list)."""
    for i, item in enumerate(values):
        if not is_real_number(item):
            raise ValueError(
                f"{label} = {values!r}: element {i} = {item!r} is not a number; "
                f"allowed: {allowed} (or a flat list of such numbers, a 1-D batch)"
            )
    return np.asarray(values, dtype=np.float64)


def check_field(owner: str, name: str, value: Any, meta: dict) -> Any:
    """Raise ``ValueError`` naming ``owner.name``, its value and the allowed range.

    Returns the value, a list or tuple of numbers converted to a 1-D float64 array.
    """
    if not _is_concrete(value):
        return value
    label = f"{owner}.{name}"
    if isinstance(value, (str, bytes)) or value is None or isinstance(value, bool):
        raise ValueError(f"{label} = {value!r} is not a number; allowed: {_allowed(meta)}")
    if isinstance(value, (list, tuple)):
        value = list_to_batch(label, value, _allowed(meta))
    try:
        arr = np.asarray(value)
    except Exception as exc:  # pragma: no cover - exotic inputs
        raise ValueError(f"{label} = {value!r} cannot be read as a number") from exc
    if arr.dtype.kind not in "fiu":
        raise ValueError(
            f"{label} = {value!r} has dtype {arr.dtype}; allowed: a real float or int "
            f"in {describe_range(meta)}"
        )
    if arr.ndim > 1:
        raise ValueError(
            f"{label} has shape {arr.shape}; allowed: a scalar or a 1-D batch of values"
        )
    if arr.ndim == 1 and arr.size == 0:
        raise ValueError(
            f"{label} is an empty batch (shape (0,)); allowed: a scalar or a 1-D batch of "
            "at least one value"
        )
    arr = arr.astype(np.float64)
    unit = f" {meta['unit']}" if meta["unit"] else ""
    bad = ~np.isfinite(arr)
    low, high = meta["low"], meta["high"]
    bad |= (arr <= low) if meta["low_open"] else (arr < low)
    bad |= (arr >= high) if meta["high_open"] else (arr > high)
    if np.any(bad):
        shown = float(arr[bad].ravel()[0]) if arr.ndim else float(arr)
        where = "" if arr.ndim == 0 else f" (element {int(np.argmax(bad))} of the batch)"
        raise ValueError(
            f"{label} = {shown!r}{unit}{where} is out of range; allowed: a finite value "
            f"in {describe_range(meta)}{unit}"
        )
    return value


def pytree_dataclass(cls: type) -> type:
    """Make ``cls`` a frozen dataclass, a pytree of its fields, validated on construction."""
    user_post_init = getattr(cls, "__check__", None)

    def __post_init__(self):
        for f in dataclasses.fields(self):
            if "low" in f.metadata:
                value = check_field(cls.__name__, f.name, getattr(self, f.name), f.metadata)
                object.__setattr__(self, f.name, value)
        if user_post_init is not None:
            user_post_init(self)

    cls.__post_init__ = __post_init__  # before dataclass(), which wires it into __init__
    cls = dataclasses.dataclass(frozen=True, eq=False)(cls)
    names = tuple(f.name for f in dataclasses.fields(cls))

    keys = tuple(jax.tree_util.GetAttrKey(n) for n in names)

    def flatten(obj):
        return tuple(getattr(obj, n) for n in names), None

    def flatten_with_keys(obj):
        return tuple(zip(keys, (getattr(obj, n) for n in names))), None

    def unflatten(_, children):
        obj = object.__new__(cls)
        for n, c in zip(names, children):
            object.__setattr__(obj, n, c)
        return obj

    def replace(self, **changes):
        """A copy with some fields changed (validated like a new instance)."""
        unknown = set(changes) - set(names)
        if unknown:
            raise ValueError(
                f"{cls.__name__} has no field(s) {sorted(unknown)}; allowed: {list(names)}"
            )
        return dataclasses.replace(self, **changes)

    def __repr__(self):
        def fmt(v):
            if isinstance(v, float):
                return f"{v:g}"
            if isinstance(v, (np.ndarray, jax.Array)) and getattr(v, "ndim", 0) > 0:
                return f"array{tuple(v.shape)}"
            return repr(v)

        body = ", ".join(f"{n}={fmt(getattr(self, n))}" for n in names)
        return f"{cls.__name__}({body})"

    cls.replace = replace
    cls.__repr__ = __repr__
    cls.field_names = names
    # with keys, so that a path reads Params.plant.m (jax.tree_util.keystr)
    jax.tree_util.register_pytree_with_keys(cls, flatten_with_keys, unflatten, flatten)
    return cls
