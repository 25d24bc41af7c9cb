"""Sliding surfaces as objects, and the registry ``Config.surface`` names, eqs. (27), (A.1)-(A.10).

A surface says which fractional orders it applies to the error e and to its rate e' (by
name), how each order follows from the gains, and its ``terms``: the sliding variable
sigma and the two terms P, Q it adds to the equivalent control
u_eq = -(1/b)[P + Q + a cos theta_l + c theta_l' + z - theta_r'' + (k_s/S_d) sigma] (32).
The scan body and the control law only call these; they never name a surface.
"""

from __future__ import annotations

import abc
from collections.abc import Mapping
from typing import NamedTuple

import jax.numpy as jnp

from .._base.registry import Registry
from .._plant.params import Gains

# The fractional orders of the built-in surfaces, by name, from the gains.
ORDER_VALUES = {
    "mu": lambda g: g.mu,
    "one_minus_mu": lambda g: 1.0 - g.mu,
    "minus_lam": lambda g: -g.lam,
    "two_minus_lam_mu": lambda g: 2.0 - g.lam - g.mu,
}


class SurfaceTerms(NamedTuple):
    """The values a surface gives the control law at one sample."""

    sigma: jnp.ndarray  # sliding variable (27), (A.1), (A.4), (A.7)
    rate_term: jnp.ndarray  # P: (S_p/S_d) D^(1-mu) e' (or (S_p/S_d) e')
    integral_term: jnp.ndarray  # Q: (S_i/S_d) D^(2-lam-mu) e (or (S_i/S_d) e, or 0)


class Surface(abc.ABC):
    """A sliding surface: its names, its fractional orders and its terms (32).

    Subclass it, set the class attributes, write ``terms`` and pass an instance to
    :func:`register_surface`; ``Config(surface=name)`` then selects it.

    Attributes:
        name: the key of ``Config.surface`` (a Python identifier, e.g. ``"pd_mu"``).
        label: plain-text name for consoles and tables (``"PD^mu"``).
        tex: matplotlib mathtext name for figures (``r"PD$^{\\mu}$"``).
        error_orders: names of the fractional orders applied to e (one operator, one
            history, all of them at once); empty when e needs none.
        rate_orders: the same for e'.
    """

    name: str
    label: str
    tex: str
    error_orders: tuple[str, ...] = ()
    rate_orders: tuple[str, ...] = ()

    def order_value(self, name: str, gains: Gains):
        """The value of the fractional order ``name`` (an entry of ``error_orders`` or
        ``rate_orders``) for ``gains``; the built-in names are those of ``ORDER_VALUES``."""
        return ORDER_VALUES[name](gains)

    @abc.abstractmethod
    def terms(
        self,
        *,
        gains: Gains,
        error,
        error_rate,
        integral,
        frac_error: Mapping[str, jnp.ndarray],
        frac_rate: Mapping[str, jnp.ndarray],
    ) -> SurfaceTerms:
        """sigma, P and Q at one sample.

        Args:
            gains: the controller gains.
            error, error_rate: e = theta - theta_r and e' (26)-(28).
            integral: T sum e up to this sample (the PID's integral).
            frac_error: D^alpha e for every name of ``error_orders``.
            frac_rate: D^alpha e' for every name of ``rate_orders``.
        """

    def __repr__(self) -> str:
        return f"<Surface {self.name!r}: {self.label}>"


class PD(Surface):
    """sigma = S_p e + S_d e' (A.4)."""

    name, label, tex = "pd", "PD", "PD"

    def terms(self, *, gains, error, error_rate, integral, frac_error, frac_rate):
        """(A.4), (A.6): P = (S_p/S_d) e', Q = 0."""
        g = gains
        return SurfaceTerms(g.S_p * error + g.S_d * error_rate, g.S_p / g.S_d * error_rate, 0.0)


class PID(Surface):
    """sigma = S_p e + S_i int e + S_d e' (A.1), with the corrected theta_r terms of (A.3)."""

    name, label, tex = "pid", "PID", "PID"

    def terms(self, *, gains, error, error_rate, integral, frac_error, frac_rate):
        """(A.1), (A.3): P = (S_p/S_d) e', Q = (S_i/S_d) e."""
        g = gains
        sigma = g.S_p * error + g.S_i * integral + g.S_d * error_rate
        return SurfaceTerms(sigma, g.S_p / g.S_d * error_rate, g.S_i / g.S_d * error)


class PDMu(Surface):
    """sigma = S_p e + S_d D^mu e (A.7)."""

    name, label, tex = "pd_mu", "PD^mu", r"PD$^{\mu}$"
    error_orders = ("mu",)
    rate_orders = ("one_minus_mu",)

    def terms(self, *, gains, error, error_rate, integral, frac_error, frac_rate):
        """(A.7), (A.10): P = (S_p/S_d) D^(1-mu) e', Q = 0."""
        g = gains
        sigma = g.S_p * error + g.S_d * frac_error["mu"]
        return SurfaceTerms(sigma, g.S_p / g.S_d * frac_rate["one_minus_mu"], 0.0)


class PILambdaDMu(Surface):
    """sigma = S_p e + S_i D^-lambda e + S_d D^mu e (27)."""

    name, label, tex = "pi_lambda_d_mu", "PI^lambda D^mu", r"PI$^{\lambda}$D$^{\mu}$"
    error_orders = ("mu", "minus_lam", "two_minus_lam_mu")
    rate_orders = ("one_minus_mu",)

    def terms(self, *, gains, error, error_rate, integral, frac_error, frac_rate):
        """(27), (32): P = (S_p/S_d) D^(1-mu) e', Q = (S_i/S_d) D^(2-lambda-mu) e."""
        g = gains
        sigma = g.S_p * error + g.S_i * frac_error["minus_lam"] + g.S_d * frac_error["mu"]
        rate_term = g.S_p / g.S_d * frac_rate["one_minus_mu"]
        return SurfaceTerms(sigma, rate_term, g.S_i / g.S_d * frac_error["two_minus_lam_mu"])


_SURFACES = Registry("surface")


def _check_orders(surface: Surface, field: str) -> None:
    orders = getattr(surface, field)
    if not isinstance(orders, tuple) or not all(isinstance(o, str) for o in orders):
        raise ValueError(f"{surface!r}.{field} = {orders!r}; allowed: a tuple of order names")
    if len(set(orders)) != len(orders):
        raise ValueError(f"{surface!r}.{field} = {orders!r} repeats a name; allowed: unique names")


def register_surface(surface: Surface) -> Surface:
    """Make ``surface`` selectable as ``Config(surface=surface.name)``; returns it.

    Raises ``ValueError`` if it is not a :class:`Surface`, if its names or orders are
    malformed, or if another surface is registered under its name (registering the same
    object again is allowed).
    """
    if not isinstance(surface, Surface):
        raise ValueError(f"surface = {surface!r}; allowed: an instance of flexjax.Surface")
    for field in ("label", "tex"):
        if not isinstance(getattr(surface, field, None), str):
            raise ValueError(f"{type(surface).__name__}.{field} is missing; allowed: a string")
    _check_orders(surface, "error_orders")
    _check_orders(surface, "rate_orders")
    return _SURFACES.add(getattr(surface, "name", None), surface)


def get_surface(name: str) -> Surface:
    """The registered surface called ``name``; ``ValueError`` naming the registered ones."""
    return _SURFACES.get(name)


def surface_names() -> tuple[str, ...]:
    """Names of every registered surface, built-ins first, in registration order."""
    return _SURFACES.names()


for _surface in (PD(), PID(), PDMu(), PILambdaDMu()):
    register_surface(_surface)

SURFACES = surface_names()  # the built-in surfaces
