"""The tunable parameters: which gains move, within which box, and how an unconstrained
vector ``z`` maps onto them.

Every tunable value ``x`` lives in a closed box ``[low, high]`` and is a smooth function of one
unconstrained coordinate ``z``::

    x = low + (high - low) * sigmoid(z)                        (linear scale)
    x = exp(log low + (log high - log low) * sigmoid(z))       (log scale)

followed by a clip to ``[low, high]`` (float safety). So any ``z`` in R^d, however extreme
(even +-inf), gives values inside the box, and the boxes are chosen strictly inside the open
ranges that must hold:

- the Lyapunov conditions of (46): ``k_s > 1/2`` (box starts at 0.51) and
  ``dp/dsigma > 1`` (box starts at 1.01, both phases);
- ``mu, lam`` in (0, 1): box [0.01, 0.999];
- the observer's forward-Euler step: ``dp/dsigma * T <= max_LT`` with ``max_LT = 0.5`` by
  default (the Euler step of (38)-(40) is unstable near ``dp/dsigma * T = 2``; unbounded
  search drove it to 1.3, exploiting the discretisation: see FINDINGS). At T = 1 ms the
  default box is dp/dsigma in [1.01, 500].

``z = 0`` is the middle of each box; :meth:`Space.from_values` gives the ``z`` of given
values (e.g. Table II), so the search starts from the paper's gains.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

import flexjax as fj

# The default tunables and the optional extras (names as accepted by Space).
DEFAULT_NAMES = ("S_p", "S_d", "mu", "k_s", "k_st", "L")
EXTRA_NAMES = ("S_i", "lam", "phi", "k_e_star", "v_e_star")

# dp/dsigma * T at most this by default (the observer's Euler step is unstable at 2).
MAX_LT = 0.5

# name -> (Params group, fields it sets, low, high, scale). "L" sets both observer phases.
# Boxes hold Table II's value well inside; their edges are closed and lie inside every open
# range flexjax and (46) require.
_BOXES = {
    "S_p": ("gains", ("S_p",), 0.1, 1000.0, "log"),
    "S_d": ("gains", ("S_d",), 0.01, 100.0, "log"),
    "mu": ("gains", ("mu",), 0.01, 0.999, "linear"),
    "k_s": ("gains", ("k_s",), 0.51, 100.0, "log"),
    "k_st": ("gains", ("k_st",), 1e-3, 50.0, "log"),
    "L": ("gains", ("L_free", "L_contact"), 1.01, None, "log"),
    "L_free": ("gains", ("L_free",), 1.01, None, "log"),
    "L_contact": ("gains", ("L_contact",), 1.01, None, "log"),
    "S_i": ("gains", ("S_i",), 1e-3, 100.0, "log"),
    "lam": ("gains", ("lam",), 0.01, 0.999, "linear"),
    "phi": ("gains", ("phi",), 1e-3, 10.0, "log"),
    "k_e_star": ("impedance", ("k_e_star",), 1.0, 100.0, "log"),
    "v_e_star": ("impedance", ("v_e_star",), 0.01, 100.0, "log"),
}
KNOWN_NAMES = tuple(_BOXES)
# z of a box's ends: value(+-40) is the end itself (sigmoid(-40) ~ 4e-18, then the clip)
Z_END = 40.0


@dataclasses.dataclass(frozen=True)
class Bound:
    """One tunable coordinate: the Params fields it sets and its closed box."""

    name: str  # e.g. "S_p", or "L" (dp/dsigma, both phases tied)
    group: str  # Params group: "gains" or "impedance"
    fields: tuple  # fields of that group set to the value
    low: float
    high: float
    scale: str  # "log" or "linear"
    knot: int | None = None  # knot index of a scheduled gain (None: a constant value)

    def value(self, z):
        """The value for unconstrained ``z`` (any real, array or scalar; differentiable)."""
        s = jax.nn.sigmoid(z)
        if self.scale == "log":
            lo, hi = math.log(self.low), math.log(self.high)
            x = jnp.exp(lo + (hi - lo) * s)
        else:
            x = self.low + (self.high - self.low) * s
        return jnp.clip(x, self.low, self.high)

    def coordinate(self, value: float) -> float:
        """The ``z`` of a value in the closed box (the inverse of :meth:`value`; an end of the
        box, which :meth:`value` reaches by its clip, gives z = -+``Z_END``)."""
        v = float(value)
        if not self.low <= v <= self.high:
            raise ValueError(
                f"{self.name} = {v!r} is outside its tuning box; allowed: a value in "
                f"[{self.low:g}, {self.high:g}]"
            )
        if v == self.low:
            return -Z_END
        if v == self.high:
            return Z_END
        if self.scale == "log":
            s = (math.log(v) - math.log(self.low)) / (math.log(self.high) - math.log(self.low))
        else:
            s = (v - self.low) / (self.high - self.low)
        if not 0.0 < s < 1.0:  # a value within rounding of an end
            return Z_END if s >= 1.0 else -Z_END
        return math.log(s) - math.log1p(-s)


@dataclasses.dataclass(frozen=True)
class Space:
    """The tunable parameters, their boxes and the map ``z -> Params``.

    Build it with :meth:`Space.create`. ``bounds`` is the ordered tuple of coordinates; ``z`` has
    one entry per bound (or a leading population axis: shape ``(P, d)``).
    """

    bounds: tuple
    knots: int = 1  # K > 1 (or ``schedule``): the gains are a flexjax.Schedule of K knots
    horizon: float = 10.0  # the knots are evenly spaced over [0, horizon] s
    schedule: bool = False

    @classmethod
    def create(
        cls,
        names=DEFAULT_NAMES,
        *,
        extras=(),
        dt: float = 1e-3,
        max_LT: float = MAX_LT,
        tie_L: bool = True,
        boxes: dict | None = None,
        knots: int | None = None,
        horizon: float = 10.0,
    ) -> Space:
        """A space of ``names`` + ``extras``.

        Args:
            names: tunables (default S_p, S_d, mu, k_s, k_st, L).
            extras: more tunables from S_i, lam, phi, k_e_star, v_e_star.
            dt: the controller step T; dp/dsigma is bounded by ``max_LT / dt``.
            max_LT: upper bound of dp/dsigma * T (default 0.5; must be < 2, the Euler limit).
            tie_L: "L" sets dp/dsigma of both phases; False tunes L_free and L_contact apart.
            boxes: ``{name: (low, high)}`` to override default boxes.
            knots: schedule the gains (``flexjax.Schedule``): every gain tunable at K knots
                evenly spaced over [0, ``horizon``] s, each knot in the same box (so every
                instant is, the schedule interpolating between knots); coordinates are named
                ``S_p[0]``, ..., ``S_p[K-1]``. None: constant gains. Impedance tunables
                stay constant.
        """
        if knots is not None and not (isinstance(knots, int) and knots >= 1):
            raise ValueError(f"knots = {knots!r}; allowed: an integer >= 1 or None")
        if not (math.isfinite(horizon) and horizon > 0):
            raise ValueError(f"horizon = {horizon!r}; allowed: a finite time > 0 s")
        if not 0 < max_LT < 2:
            raise ValueError(
                f"max_LT = {max_LT!r}; allowed: 0 < max_LT < 2 (the observer's Euler step "
                "is unstable at dp/dsigma * T = 2)"
            )
        all_names = list(names) + [n for n in extras if n not in names]
        if not tie_L and "L" in all_names:
            i = all_names.index("L")
            all_names[i : i + 1] = ["L_free", "L_contact"]
        if len(set(all_names)) != len(all_names):
            raise ValueError(f"tunables {all_names} repeat a name")
        boxes = dict(boxes or {})
        bounds = []
        for name in all_names:
            if name not in _BOXES:
                raise ValueError(f"unknown tunable {name!r}; allowed: {list(KNOWN_NAMES)}")
            group, fields, low, high, scale = _BOXES[name]
            if high is None:  # dp/dsigma: the Euler-step bound
                high = max_LT / dt
            if name in boxes:
                low, high = (float(v) for v in boxes.pop(name))
            if not (math.isfinite(low) and math.isfinite(high) and low < high):
                raise ValueError(f"box of {name} = ({low!r}, {high!r}); allowed: low < high")
            if scale == "log" and low <= 0:
                raise ValueError(f"log box of {name} needs low > 0, got {low!r}")
            _check_box(name, low, high, max_LT, dt)
            if knots is None or group != "gains":
                bounds.append(Bound(name, group, fields, float(low), float(high), scale))
                continue
            for i in range(knots):
                bounds.append(
                    Bound(f"{name}[{i}]", group, fields, float(low), float(high), scale, i)
                )
        if boxes:
            raise ValueError(f"boxes for {sorted(boxes)} that are not tunables {all_names}")
        return cls(tuple(bounds), knots or 1, float(horizon), knots is not None)

    @property
    def names(self) -> tuple:
        return tuple(b.name for b in self.bounds)

    @property
    def dim(self) -> int:
        return len(self.bounds)

    def values(self, z) -> dict:
        """``{name: value}`` for ``z`` of shape ``(d,)`` or ``(P, d)`` (JAX arrays)."""
        z = jnp.asarray(z)
        if not jnp.issubdtype(z.dtype, jnp.floating):
            z = z.astype(jnp.result_type(float))
        if z.shape[-1:] != (self.dim,):
            raise ValueError(f"z has shape {z.shape}; allowed: (..., {self.dim})")
        return {b.name: b.value(z[..., i]) for i, b in enumerate(self.bounds)}

    def values_float(self, z) -> dict:
        """``{name: float}`` for one ``z`` (for reports)."""
        return {k: float(v) for k, v in self.values(np.asarray(z, dtype=float)).items()}

    def apply(self, z, params: fj.Params) -> fj.Params:
        """``params`` with the tunables set from ``z`` (traceable; ``(P, d)`` batches them).

        A scheduled space replaces ``params.gains`` (constant ``Gains``) by a
        ``flexjax.Schedule``: the tuned knots, the other gains constant at their values."""
        changes: dict = {}
        knots: dict = {}
        for bound, value in zip(self.bounds, self.values(z).values()):
            for field in bound.fields:
                if bound.knot is None:
                    changes.setdefault(bound.group, {})[field] = value
                else:
                    knots.setdefault(field, {})[bound.knot] = value
        groups = {g: getattr(params, g).replace(**fields) for g, fields in changes.items()}
        if self.schedule:
            gains = params.gains
            if not isinstance(gains, fj.Gains):
                raise ValueError(
                    f"a scheduled Space tunes constant gains into a Schedule; params.gains = "
                    f"{gains!r}; allowed: a flexjax.Gains"
                )
            filled = {}
            for name in fj.Gains.field_names:
                if name in knots:
                    filled[name] = jnp.stack([knots[name][i] for i in range(self.knots)], -1)
                else:
                    base = jnp.asarray(getattr(gains, name))
                    filled[name] = jnp.repeat(base[..., None], self.knots, axis=-1)
            groups["gains"] = fj.Schedule(by="time", times=self.knot_times, **filled)
        return params.replace(**groups)

    @property
    def knot_times(self) -> tuple:
        """The knot times of a scheduled space (s)."""
        if self.knots == 1:
            return (0.0,)
        return tuple(float(t) for t in np.linspace(0.0, self.horizon, self.knots))

    def from_params(self, params: fj.Params) -> np.ndarray:
        """The ``z`` of the tunables' values in ``params`` (e.g. Table II: ``fj.preset()``).

        With ``L`` tied, L_free and L_contact must be equal.
        """
        z = []
        for b in self.bounds:
            group = getattr(params, b.group)
            if b.knot is not None and isinstance(group, fj.Schedule):
                vals = [float(np.asarray(getattr(group, f))[b.knot]) for f in b.fields]
            else:
                vals = [float(getattr(group, f)) for f in b.fields]
            if len(set(vals)) > 1:
                raise ValueError(f"{b.name} ties {b.fields} but they differ: {vals}")
            z.append(b.coordinate(vals[0]))
        return np.asarray(z, dtype=np.float64)

    def from_values(self, values: dict, params: fj.Params | None = None) -> np.ndarray:
        """The ``z`` of ``{name: value}``; names not given are read from ``params``."""
        base = fj.preset("paper") if params is None else params
        z = self.from_params(base)
        for i, b in enumerate(self.bounds):
            if b.name in values:
                z[i] = b.coordinate(values[b.name])
        unknown = set(values) - set(self.names)
        if unknown:
            raise ValueError(f"values for {sorted(unknown)}; allowed: {list(self.names)}")
        return z

    def describe(self) -> list[dict]:
        """The boxes as plain dicts (for JSON)."""
        return [
            dict(
                name=b.name, fields=list(b.fields), low=b.low, high=b.high, scale=b.scale,
                **({} if b.knot is None else {"knot": b.knot, "time_s": self.knot_times[b.knot]}),
            )
            for b in self.bounds
        ]  # fmt: skip


def _check_box(name, low, high, max_LT, dt):
    """Boxes must stay inside the open ranges of (46), of flexjax and of the Euler step."""
    if name == "k_s" and low <= 0.5:
        raise ValueError(f"box of k_s starts at {low!r}; allowed: > 0.5 (Lyapunov, (46))")
    if name in ("L", "L_free", "L_contact"):
        if low <= 1.0:
            raise ValueError(f"box of {name} starts at {low!r}; allowed: > 1 (Lyapunov, (46))")
        if high * dt > max_LT * (1 + 1e-12):
            raise ValueError(
                f"box of {name} ends at {high!r}; allowed: <= max_LT / T = {max_LT / dt:g}"
            )
    if name in ("mu", "lam") and not (0 < low and high < 1):
        raise ValueError(f"box of {name} = ({low!r}, {high!r}); allowed: inside (0, 1)")
