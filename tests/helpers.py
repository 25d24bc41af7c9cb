"""Shared test utilities."""

from __future__ import annotations

import dataclasses

import numpy as np

import flexjax as fj

# The hybrid plant (the default integration): the reference locates events by regula falsi on
# the length of fresh RK4 steps and handles any number per step, flexjax on the step's cubic
# Hermite output, one per substep. Both converge at fourth order to the same limit (each
# within ~1e-10 of it in J at T = 1 ms: test_hybrid.py), so they differ by the
# discretisation at the few events (measured <= 2.4e-9 relative, in sigma); a modelling
# difference would show at >= 1e-5 (the paper integration differs from it by 1e-5..1e-2).
HYBRID_TOL = 1e-8


def params_to_dict(params: fj.Params) -> dict:
    """flexjax.Params as the plain nested dict the NumPy reference takes."""
    return {
        name: {
            f.name: float(getattr(getattr(params, name), f.name))
            for f in dataclasses.fields(getattr(params, name))
        }
        for name in ("plant", "nominal", "environment", "impedance", "gains")
    }


def with_gravity(params: fj.Params, g: float) -> fj.Params:
    return params.replace(plant=params.plant.replace(g=g), nominal=params.nominal.replace(g=g))


def rel_err(actual, expected) -> float:
    """max |a - e| / max |e| (scale-relative error of a whole time series)."""
    actual = np.asarray(actual, dtype=float)
    expected = np.asarray(expected, dtype=float)
    scale = max(np.max(np.abs(expected)), 1e-300)
    return float(np.max(np.abs(actual - expected)) / scale)
