"""Scheduled gains: every gain of Table II as K knot values instead of one constant.

Two kinds (``Schedule.by``):

* ``"time"``: each gain is piecewise linear in time through K knots at ``times``
  (constant before the first knot and after the last); K = 1 is a constant gain.
* ``"contact"``: two values, one in free motion and one in contact (the contact mode of
  Fig. 6, the same switch that selects dp/dsigma in (38)).

At sample t_k the controller uses g(t_k) = sum_i w_i(t_k) g_i, with the hat functions w_i
of the knots (or w = (1 - contact, contact)). The fractional orders are scheduled the same
way, by blending the operators: D^{mu(t)} e := sum_i w_i(t) D^{mu_i} e, one operator per
knot applied to the same error history. This is the interpolation of the fractional
controllers at the knots (it equals D^mu when all mu_i are equal), not a variable-order
derivative: that would need the GL weights of mu(t_k) re-derived at every sample.

Every w_i(t) >= 0 and sum_i w_i(t) = 1, so g(t) lies between the knot values: knots
inside a convex box (e.g. the Lyapunov-safe boxes of (46)) keep every instant inside it.

Shapes keep knots and scenarios apart: a leaf of a Schedule has the knots on its *last*
axis, shape (K,) for one scenario and (n, K) for a batch of n scenarios (a leaf of
``Gains`` is a scalar, or (n,) for a batch).
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from .._base.pytree import describe_range, is_integer
from .._plant.params import Gains, ScheduledGains

KINDS = ("time", "contact")
_METADATA = {f.name: f.metadata for f in dataclasses.fields(Gains)}


def _check_knots(name: str, value, n_knots: int | None):
    """The knot array of one gain, checked: (K,) or (n, K), finite, in Gains' range."""
    if isinstance(value, jax.core.Tracer):
        return value
    label = f"Schedule.{name}"
    if isinstance(value, (str, bytes, bool)) or value is None:
        raise ValueError(f"{label} = {value!r} is not an array of knot values")
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{label} = {value!r} cannot be read as an array of numbers") from exc
    want = "K" if n_knots is None else str(n_knots)
    if arr.ndim not in (1, 2) or arr.shape[-1] == 0:
        raise ValueError(
            f"{label} has shape {arr.shape}; allowed: ({want},) knots for one scenario or "
            f"(n, {want}) for a batch of n scenarios (the knots are the last axis)"
        )
    if n_knots is not None and arr.shape[-1] != n_knots:
        raise ValueError(
            f"{label} has {arr.shape[-1]} knots (shape {arr.shape}); allowed: the "
            f"{n_knots} knots of the schedule on the last axis, ({n_knots},) or (n, {n_knots})"
        )
    meta = _METADATA[name]
    low, high = meta["low"], meta["high"]
    bad = ~np.isfinite(arr)
    bad |= (arr <= low) if meta["low_open"] else (arr < low)
    bad |= (arr >= high) if meta["high_open"] else (arr > high)
    if np.any(bad):
        index = np.unravel_index(int(np.argmax(bad)), arr.shape)
        where = f"knot {index[-1]}" + (f" of scenario {index[0]}" if arr.ndim == 2 else "")
        raise ValueError(
            f"{label} = {float(arr[index])!r} ({where}) is out of range; allowed: finite "
            f"values in {describe_range(meta)}"
        )
    return arr


def _check_times(times, n_knots: int) -> tuple:
    label = "Schedule.times"
    try:
        values = tuple(float(t) for t in times)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{label} = {times!r}; allowed: a sequence of knot times in s") from exc
    if len(values) != n_knots:
        raise ValueError(
            f"{label} has {len(values)} entries but the gains have {n_knots} knots; allowed: "
            "one time per knot"
        )
    if not all(math.isfinite(t) and t >= 0 for t in values):
        raise ValueError(f"{label} = {values!r}; allowed: finite times >= 0 s")
    if any(b <= a for a, b in zip(values, values[1:])):
        raise ValueError(f"{label} = {values!r}; allowed: strictly increasing times")
    return values


class Schedule(ScheduledGains):
    """The gains of Table II as K knot values each (see the module docstring).

    Build one with :meth:`over_time`, :meth:`by_contact` or :meth:`constant`; pass it as
    ``Params(gains=schedule)``. Attributes: one knot array per field of ``Gains`` (``S_p``,
    ..., ``phi``: shape (K,) or (n, K)), ``times`` (knot times in s, ``by="time"``), ``by``.
    A pytree: the knot arrays are its leaves (differentiable, batchable); ``times`` and ``by``
    are static.
    """

    field_names = Gains.field_names

    def __init__(self, *, by: str = "time", times=None, **knots):
        if by not in KINDS:
            raise ValueError(f"Schedule.by = {by!r}; allowed: {list(KINDS)}")
        missing = [n for n in self.field_names if n not in knots]
        unknown = sorted(set(knots) - set(self.field_names))
        if unknown or missing:
            raise ValueError(
                f"Schedule needs knot values for every gain; unknown {unknown}, missing "
                f"{missing}; allowed: {list(self.field_names)} (Schedule.over_time fills "
                "missing gains from a Gains)"
            )
        n_knots = 2 if by == "contact" else None
        if by == "time" and isinstance(times, (tuple, list, np.ndarray)) and len(times):
            n_knots = len(times)
        checked = {}
        for name in self.field_names:
            checked[name] = _check_knots(name, knots[name], n_knots)
            if n_knots is None:
                n_knots = int(np.shape(checked[name])[-1])
        if by == "contact":
            if times is not None:
                raise ValueError(f"Schedule.times = {times!r}; allowed: None when by='contact'")
        else:
            times = _check_times(times, n_knots)
        batch = {np.shape(v)[0] for v in checked.values() if np.ndim(v) == 2}
        if len(batch) > 1:
            sizes = {n: np.shape(v) for n, v in checked.items() if np.ndim(v) == 2}
            raise ValueError(
                f"Schedule gains have different batch sizes {sizes}; allowed: one batch "
                "length n, shape (n, K)"
            )
        for name, value in checked.items():
            object.__setattr__(self, name, value)
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "by", by)

    def __setattr__(self, name, value):
        raise AttributeError("Schedule is immutable; use replace()")

    # -- construction -----------------------------------------------------------------------
    @classmethod
    def over_time(cls, times, gains: Gains | None = None, **knots) -> Schedule:
        """Gains piecewise linear in time through knots at ``times`` (s); the gains not given
        in ``knots`` are constant at their value in ``gains`` (default: Table II)."""
        gains = Gains() if gains is None else gains
        n_knots = len(tuple(times))
        filled = {
            name: knots[name] if name in knots else tile_knots(getattr(gains, name), n_knots)
            for name in cls.field_names
        }
        filled.update({k: v for k, v in knots.items() if k not in filled})
        return cls(by="time", times=times, **filled)

    @classmethod
    def uniform(cls, n_knots: int, horizon: float = 10.0, gains: Gains | None = None, **knots):
        """:meth:`over_time` with ``n_knots`` knots evenly spaced over [0, ``horizon``] s."""
        if not (is_integer(n_knots) and n_knots >= 1):
            raise ValueError(f"n_knots = {n_knots!r}; allowed: an integer >= 1")
        n_knots = int(n_knots)
        times = np.linspace(0.0, horizon, n_knots) if n_knots > 1 else np.zeros(1)
        return cls.over_time(tuple(times), gains, **knots)

    @classmethod
    def constant(cls, gains: Gains, times=(0.0,)) -> Schedule:
        """Every gain of ``gains`` held at all knots (the same controller as ``gains``)."""
        return cls.over_time(times, gains)

    @classmethod
    def by_contact(cls, free: Gains, contact: Gains) -> Schedule:
        """One value in free motion (``free``) and one in contact (``contact``)."""
        knots = {
            name: np.stack([np.asarray(getattr(free, name)), np.asarray(getattr(contact, name))])
            for name in cls.field_names
        }
        knots = {name: np.moveaxis(v, 0, -1) for name, v in knots.items()}
        return cls(by="contact", **knots)

    def replace(self, **changes) -> Schedule:
        """A copy with some knot arrays changed (validated like a new instance)."""
        unknown = set(changes) - set(self.field_names)
        if unknown:
            raise ValueError(
                f"Schedule has no field(s) {sorted(unknown)}; allowed: {list(self.field_names)}"
            )
        knots = {name: changes.get(name, getattr(self, name)) for name in self.field_names}
        return Schedule(by=self.by, times=self.times, **knots)

    # -- use --------------------------------------------------------------------------------
    @property
    def n_knots(self) -> int:
        return int(np.shape(self.S_p)[-1])

    def knot(self, i: int) -> Gains:
        """The gains at knot ``i`` (traceable; no validation)."""
        return _gains({name: getattr(self, name)[..., i] for name in self.field_names})

    def at(self, weights) -> Gains:
        """sum_i w_i g_i for knot weights ``weights`` (K,) (traceable; no validation)."""
        return _gains({name: getattr(self, name) @ weights for name in self.field_names})

    def time_weights(self, t):
        """The hat-function weights (..., K) of the knots at times ``t`` (``by="time"``)."""
        times = jnp.asarray(self.times, jnp.asarray(t).dtype)
        eye = jnp.eye(self.n_knots, dtype=times.dtype)
        return jnp.stack([jnp.interp(t, times, eye[i]) for i in range(self.n_knots)], axis=-1)

    def __repr__(self):
        when = f"times={self.times}" if self.by == "time" else "free/contact"
        return f"Schedule(by={self.by!r}, {when}, K={self.n_knots}, shape={np.shape(self.S_p)})"


def tile_knots(value, n_knots: int):
    """A constant value (or a batch of them) held at ``n_knots`` knots: shape (..., K)."""
    arr = np.asarray(value, dtype=np.float64)
    return np.repeat(arr[..., None], n_knots, axis=-1)


def _gains(values: dict) -> Gains:
    out = object.__new__(Gains)
    for name, value in values.items():
        object.__setattr__(out, name, value)
    return out


def _flatten_with_keys(s: Schedule):
    children = tuple((jax.tree_util.GetAttrKey(n), getattr(s, n)) for n in s.field_names)
    return children, (s.by, s.times)


def _flatten(s: Schedule):
    return tuple(getattr(s, n) for n in s.field_names), (s.by, s.times)


def _unflatten(aux, children) -> Schedule:
    out = object.__new__(Schedule)
    for name, value in zip(Schedule.field_names, children):
        object.__setattr__(out, name, value)
    object.__setattr__(out, "by", aux[0])
    object.__setattr__(out, "times", aux[1])
    return out


jax.tree_util.register_pytree_with_keys(Schedule, _flatten_with_keys, _unflatten, _flatten)


def is_schedule(gains) -> bool:
    return isinstance(gains, Schedule)


def n_knots(gains) -> int:
    """K of scheduled gains, 1 for constant ``Gains``."""
    return gains.n_knots if isinstance(gains, Schedule) else 1


def core_ndims(params) -> list[int]:
    """Per leaf of ``params`` (flatten order): the trailing axes that are not a batch
    (1 for the knots of a Schedule, 0 otherwise)."""
    marked = jax.tree.map(
        lambda node: jax.tree.map(lambda _: 1, node) if isinstance(node, Schedule) else 0,
        params,
        is_leaf=lambda node: isinstance(node, Schedule),
    )
    return jax.tree_util.tree_leaves(marked)
