"""Parameters of the closed loop (Tables I and II of the paper, completed by SPEC).

Each class is an immutable pytree: every field is an array leaf that can be batched
(a non-empty 1-D array of values; a list of numbers is converted to one, element by element
checked) and differentiated. Angles are in rad, everything in SI.
"""

from __future__ import annotations

import math

from .._base.pytree import bounded, pytree_dataclass

POS = dict(low=0.0, low_open=True)
NONNEG = dict(low=0.0)


@pytree_dataclass
class Plant:
    """Motor + gear + flexible link, eqs. (4)-(7) and Table I.

    Used twice: as the true plant (Block I) and as the controller's nominal model
    (Blocks II, III and the inner loop, eq. (26)).
    """

    J: float = bounded(6.87e-5, **POS, unit="kg m^2", doc="motor + gear inertia")
    v: float = bounded(1.041e-3, **NONNEG, unit="kg m^2/s", doc="viscous friction (motor side)")
    n: float = bounded(50.0, **POS, doc="gear reduction ratio")
    K: float = bounded(0.21, **POS, unit="N m/V", doc="motor constant k = k_m k_a of (4)")
    m: float = bounded(43.71e-3, **POS, unit="kg", doc="tip mass (payload)")
    l: float = bounded(0.98, **POS, unit="m", doc="link length")
    xi: float = bounded(0.00765, **NONNEG, doc="link friction coefficient of (6)")
    K1: float = bounded(0.385 * 180.0 / math.pi, **POS, unit="N m/rad", doc="linear stiffness")
    K3: float = bounded(0.0225, **NONNEG, unit="N m/rad^3", doc="cubic stiffness")
    g: float = bounded(0.0, **NONNEG, unit="m/s^2", doc="gravity (0: horizontal plane)")
    alpha: float = bounded(0.0, low=-1e3, high=1e3, doc="alpha of cos(alpha delta) in (6)")
    gamma_c: float = bounded(0.015, **NONNEG, unit="N m", doc="Coulomb friction, motor side (5)")
    v_sat: float = bounded(10.0, **POS, unit="V", doc="amplifier saturation voltage")


@pytree_dataclass
class Environment:
    """Spring-damper environment touched at the tip, eq. (10)."""

    k_e: float = bounded(100.0, **NONNEG, unit="N/m", doc="environment stiffness")
    v_e: float = bounded(1.0, **NONNEG, unit="N s/m", doc="environment damping")
    theta_c: float = bounded(
        math.radians(25.0), low=-math.pi, high=math.pi, unit="rad", doc="wall (rest) angle"
    )


@pytree_dataclass
class Impedance:
    """Target impedance (Block III, eqs. (19)-(23)) and contact detection."""

    F_d: float = bounded(20.0, **POS, unit="N", doc="desired contact force")
    k_e_star: float = bounded(10.0, **POS, unit="N/m", doc="hypothetical object stiffness")
    v_e_star: float = bounded(1.0, **NONNEG, unit="N s/m", doc="hypothetical object damping")
    threshold: float = bounded(0.1, **NONNEG, unit="N", doc="contact-detection threshold")


@pytree_dataclass
class Gains:
    """Sliding-mode controller and disturbance observer gains, Table II, eqs. (27)-(40)."""

    S_p: float = bounded(5.0, **NONNEG, doc="proportional coefficient of the surface")
    S_i: float = bounded(1.0, **NONNEG, doc="integral coefficient (PID, PI^lambda D^mu)")
    S_d: float = bounded(1.0, **POS, doc="derivative coefficient (divides u, must be > 0)")
    mu: float = bounded(0.9, low=0.0, high=1.0, low_open=True, doc="derivative order mu")
    lam: float = bounded(0.9, low=0.0, high=1.0, low_open=True, doc="integral order lambda")
    k_s: float = bounded(1.0, **POS, doc="feedback gain k_s of (32)")
    k_st: float = bounded(0.5, **NONNEG, doc="switching gain k_st of (34)")
    L_free: float = bounded(10.0, **NONNEG, unit="1/s", doc="dp/dsigma, free motion (38)")
    L_contact: float = bounded(10.0, **NONNEG, unit="1/s", doc="dp/dsigma, contact (38)")
    phi: float = bounded(0.1, **POS, doc="boundary layer of sat() (35)")


@pytree_dataclass
class Band:
    """Frequency band [omega_b, omega_h] of the Oustaloup (CRONE) approximation of s^alpha.

    Used only with ``Config(fractional="oustaloup")``; defaults are the common CRONE/FOMCON ones.
    """

    omega_b: float = bounded(1e-3, **POS, unit="rad/s", doc="low end of the band")
    omega_h: float = bounded(1e3, **POS, unit="rad/s", doc="high end of the band")

    def __check__(self):
        import numpy as np

        if np.any(np.asarray(self.omega_b) >= np.asarray(self.omega_h)):
            raise ValueError(
                f"Band.omega_b = {self.omega_b!r} must be below Band.omega_h = {self.omega_h!r}"
            )


class ScheduledGains:
    """Base of gains the loop evaluates per sample (``flexjax.Schedule``)."""


def check_lyapunov(gains: Gains) -> None:
    """Raise ``ValueError`` unless the sufficient conditions of (46) hold.

    (46) needs k_s > 1/2 and dp/dsigma > 1 (both phases); for a ``Schedule``, at every
    knot (hence at every instant: the schedule interpolates between its knots).
    """
    import numpy as np

    for name, low in (("k_s", 0.5), ("L_free", 1.0), ("L_contact", 1.0)):
        value = np.asarray(getattr(gains, name), dtype=float)
        if np.any(value <= low):
            shown = float(value.ravel()[np.argmax(value.ravel() <= low)])
            raise ValueError(
                f"Gains.{name} = {shown!r} violates the Lyapunov condition of (46); "
                f"allowed: {name} > {low:g}"
            )


@pytree_dataclass
class Params:
    """Everything that can vary and be differentiated: true plant, nominal model,
    environment, impedance design, gains (and the Oustaloup band)."""

    plant: Plant = None
    nominal: Plant = None
    environment: Environment = None
    impedance: Impedance = None
    gains: Gains = None
    band: Band = None

    def __check__(self):
        for name, kind in (
            ("plant", Plant),
            ("nominal", Plant),
            ("environment", Environment),
            ("impedance", Impedance),
            ("gains", Gains),
            ("band", Band),
        ):
            value = getattr(self, name)
            if value is None:
                object.__setattr__(self, name, kind())
            elif name == "gains" and isinstance(value, ScheduledGains):
                continue
            elif not isinstance(value, kind):
                also = " or a flexjax.Schedule" if name == "gains" else ""
                raise ValueError(
                    f"Params.{name} = {value!r} must be a flexjax.{kind.__name__}{also}"
                )


PRESETS = ("paper",)


def preset(name: str = "paper") -> Params:
    """Named parameter sets. ``"paper"``: Table I + Table II + SPEC's missing values."""
    if name == "paper":
        return Params(Plant(), Plant(), Environment(), Impedance(), Gains(), Band())
    raise ValueError(f"unknown preset {name!r}; allowed: {list(PRESETS)}")
