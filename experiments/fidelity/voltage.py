"""Voltages of the motor equation (4) in rad and in degree numbers, RMSV (50) by phase, and
the outcome of a run as the robustness figures classify it."""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

import flexjax as fj

from ..sweep import classify
from .plan import DEG


def phase_windows(config: fj.Config) -> dict[str, tuple[int, int]]:
    """Sample ranges of the three phases: free motion, contact transient, regulated."""
    k_c, k_p = round(config.t_c / config.dt), round(config.t_p / config.dt)
    return {
        f"free (t < {config.t_c:g} s)": (0, k_c),
        f"transient ({config.t_c:g} <= t < {config.t_p:g} s)": (k_c, k_p),
        f"regulated (t >= {config.t_p:g} s)": (k_p, config.n_samples),
    }


def rms_by_phase(u: np.ndarray, config: fj.Config) -> dict:
    """RMSV (50) and its square split over the phases (the squares add up)."""
    scale = config.dt / config.horizon
    parts = {
        name: float(np.sum(u[i:j] ** 2) * scale) for name, (i, j) in phase_windows(config).items()
    }
    return {"rmsv_V": float(math.sqrt(np.sum(u**2) * scale)), "rmsv_sq_by_phase_V2": parts}


def ideal_tracking_voltage(params: fj.Params, config: fj.Config, scale: float) -> np.ndarray:
    """V of (4) along the desired trajectory (51), Gamma_l = F_d l from contact (theta_d >=
    theta_c) on, the J and v terms multiplied by ``scale`` (1: rad numbers, 180/pi: degrees)."""
    plant = params.plant
    J, v, n, K, gc, l = (float(getattr(plant, k)) for k in ("J", "v", "n", "K", "gamma_c", "l"))
    t = np.arange(config.n_samples) * config.dt
    angle, rate, accel = (np.asarray(x, np.float64) for x in fj.desired_trajectory(t))
    contact = angle >= float(params.environment.theta_c) - 1e-12
    torque_l = np.where(contact, float(params.impedance.F_d) * l, 0.0)
    return (scale * (J * n**2 * accel + v * n**2 * rate) + n * gc * np.sign(rate) + torque_l) / (
        K * n
    )


def degree_voltage_along(series: Mapping[str, np.ndarray], params: fj.Params, dt: float):
    """u of a run plus the change of (4) when its J and v terms are read in degree numbers,
    along the run's own load angle: u + (180/pi - 1)(J n^2 theta_l'' + v n^2 theta_l')/(K n)."""
    plant = params.plant
    J, v, n, K = (float(getattr(plant, k)) for k in ("J", "v", "n", "K"))
    rate = np.gradient(series["theta_l"], dt)
    accel = np.gradient(rate, dt)
    return series["u"] + (DEG - 1.0) * (J * n**2 * accel + v * n**2 * rate) / (K * n)


def outcome(metrics: Mapping, series: Mapping | None, params: fj.Params, config: fj.Config):
    """'regulates', 'saturated', ... as the robustness figures classify a run."""
    if series is None:
        return {"outcome": metrics["status"], "note": ""}
    o = classify(metrics, series, params, config, float(params.impedance.k_e_star))
    return {"outcome": o.tag, "note": o.note}
