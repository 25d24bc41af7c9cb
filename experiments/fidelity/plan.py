"""What the fidelity study runs: the operators, the sweeps, the degree-number readings of the
motor equation (4), and the reduced ``--quick`` plan."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping

import flexjax as fj

DEG = 180.0 / math.pi  # the degree-number factor of the unit hypotheses
# The built-in surfaces with fractional orders (flexjax builds an operator for these only).
FRACTIONAL_SURFACES = tuple(
    s for s in fj.SURFACES if fj.get_surface(s).error_orders or fj.get_surface(s).rate_orders
)
COMMAND = "flexjax fidelity"

# Every scenario of a surface sets these leaves (1-D arrays, the preset where not varied), so
# all of them -- sweeps, unit variants, searches -- run under one compiled loop per Config.
BATCHED = (
    "plant.J",
    "plant.v",
    "plant.gamma_c",
    "nominal.J",
    "nominal.v",
    "nominal.m",
    "gains.phi",
    "gains.k_st",
)

# Labels of the Table III operators (Oustaloup's: "Oustaloup N = ...").
METHOD_LABELS = {
    "gl_full": "GL, full memory",
    "gl_short": "GL, short memory",
    "soe": "SOE (GL full memory, O(1))",
}

# Metrics compared in the tables (the Table III columns) and their labels.
COLUMNS = (("e_p_deg", "e_p [deg]"), ("e_f_N", "e_f [N]"), ("rmse", "RMSE"), ("rmsv_V", "RMSV [V]"))


def oustaloup_key(order: int) -> str:
    return f"oustaloup_{order}"


@dataclasses.dataclass(frozen=True)
class Variant:
    """A degree-number reading of the motor equation: factors on the preset values."""

    key: str
    label: str  # short, for tables and figures
    description: str
    factors: Mapping[str, float]  # BATCHED path -> factor on the preset value


def _reading(key: str, label: str, description: str, paths: tuple[str, ...] = ()) -> Variant:
    """A reading with the ``paths`` (of BATCHED) multiplied by 180/pi."""
    return Variant(key, label, description, {path: DEG for path in paths})


DEGREE_VARIANTS = (
    _reading("rad", "SI, rad (preset)", "the preset: SI units, angles in rad"),
    _reading(
        "plant_nominal_Jv",
        "J, v: plant + model",
        "J and v in degree numbers in the true plant and in the controller's nominal model "
        "(the motor equation (4) written with angles in degrees everywhere)",
        ("plant.J", "plant.v", "nominal.J", "nominal.v"),
    ),
    _reading(
        "plant_Jv",
        "J, v: plant only",
        "J and v in degree numbers in the true plant only (the controller's model in SI)",
        ("plant.J", "plant.v"),
    ),
    _reading(
        "nominal_Jv",
        "J, v: model only",
        "J and v in degree numbers in the controller's nominal model only (plant in SI)",
        ("nominal.J", "nominal.v"),
    ),
    _reading(
        "plant_nominal_v",
        "v: plant + model",
        "only the viscous term in degree numbers, true plant and nominal model",
        ("plant.v", "nominal.v"),
    ),
    _reading(
        "plant_v",
        "v: plant only",
        "only the viscous term in degree numbers, true plant only",
        ("plant.v",),
    ),
    _reading(
        "nominal_v",
        "v: model only",
        "only the viscous term in degree numbers, nominal model only",
        ("nominal.v",),
    ),
    _reading(
        "plant_nominal_J",
        "J: plant + model",
        "only the inertia term in degree numbers, true plant and nominal model",
        ("plant.J", "nominal.J"),
    ),
    _reading(
        "plant_J",
        "J: plant only",
        "only the inertia term in degree numbers, true plant only",
        ("plant.J",),
    ),
    _reading(
        "nominal_J",
        "J: model only",
        "only the inertia term in degree numbers, nominal model only",
        ("nominal.J",),
    ),
    Variant(
        "controller_deg",
        "inner loop in degrees",
        "the inner loop (surface, control law, observer) computed in degree numbers on the SI "
        "plant; as Params: nominal J, v and m times 180/pi (M -> M 180/pi), phi and k_st "
        "divided by 180/pi (sat() and the switching gain act on sigma in degrees); Block III "
        "kept in rad",
        {
            "nominal.J": DEG,
            "nominal.v": DEG,
            "nominal.m": DEG,
            "gains.phi": 1.0 / DEG,
            "gains.k_st": 1.0 / DEG,
        },
    ),
)
VARIANTS = {v.key: v for v in DEGREE_VARIANTS}


@dataclasses.dataclass(frozen=True)
class Plan:
    """What the study runs (the full study or ``--quick``)."""

    surfaces: tuple[str, ...] = tuple(fj.SURFACES)
    gl_short: bool = True
    short_history: int = 1000
    oustaloup_orders: tuple[int, ...] = (3, 5, 7)
    band: tuple[float, float] = (1e-3, 1e3)  # the Table III rows of Oustaloup
    bands: tuple[tuple[float, float], ...] = ((1e-3, 1e3), (1e-2, 1e2), (1e-1, 1e2), (1e-4, 3e3))
    gamma_c: tuple[float, ...] = (0.0, 0.005, 0.01, 0.015, 0.02, 0.025, 0.03, 0.035, 0.04)
    phi: tuple[float, ...] = (0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0)
    variants: tuple[str, ...] = tuple(VARIANTS)
    tolerance_deg: float = 5e-5  # |e_p - paper| of a Gamma_c search (half the last digit)
    max_iterations: int = 30
    chunk: int = 16  # scenarios per compiled call (on CPU, 16 cost little more than 4)
    quick: bool = False


FULL = Plan()
QUICK = Plan(
    surfaces=("pd_mu",),
    gl_short=False,
    oustaloup_orders=(5,),
    bands=((1e-3, 1e3),),
    gamma_c=(0.0, 0.015, 0.04),
    phi=(0.01, 0.1, 1.0),
    variants=("rad", "plant_nominal_Jv", "plant_nominal_v", "plant_nominal_J"),
    chunk=4,
    quick=True,
)
