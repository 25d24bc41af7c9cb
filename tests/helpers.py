"""Shared test utilities."""

from __future__ import annotations

import dataclasses

import numpy as np

import flexjax as fj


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
