"""Seeded scenario batches for robust tuning: a small training batch and a disjoint,
larger held-out batch drawn from the same ranges (flexjax.sample)."""

from __future__ import annotations

import numpy as np

import flexjax as fj

# The held-out batch has its own fixed seed, so every tuning seed is judged on the same set.
HELD_OUT_SEED = 20_240_613
N_TRAIN = 12
N_HELD_OUT = 64


UNCERTAINTIES = ("full", "k_e")


def robust_ranges(base: fj.Params | None = None, uncertainty: str = "full") -> dict:
    """The uncertainty of robust tuning. ``"full"``: environment stiffness k_e in [10, 1000]
    N/m and damping v_e in [0.1, 10] N s/m (log-uniform), payload m and viscous friction v
    +-25 %, Coulomb friction Gamma_c +-50 % (uniform), all of the TRUE plant (the controller's
    nominal model keeps the preset). ``"k_e"``: k_e in [10, 1000] N/m only."""
    base = fj.preset("paper") if base is None else base
    if uncertainty not in UNCERTAINTIES:
        raise ValueError(f"uncertainty {uncertainty!r}; allowed: {list(UNCERTAINTIES)}")
    if uncertainty == "k_e":
        return {"environment.k_e": (10.0, 1000.0, "log")}
    return {
        "environment.k_e": (10.0, 1000.0, "log"),
        "environment.v_e": (0.1, 10.0, "log"),
        "plant.m": fj.relative_range(base, "plant.m", -0.25, 0.25),
        "plant.v": fj.relative_range(base, "plant.v", -0.25, 0.25),
        "plant.gamma_c": fj.relative_range(base, "plant.gamma_c", -0.5, 0.5),
    }


def training_batch(
    base: fj.Params | None = None, n: int = N_TRAIN, seed: int = 0, ranges: dict | None = None
) -> fj.Batch:
    """``n`` seeded scenarios to tune on."""
    if seed == HELD_OUT_SEED:
        raise ValueError(f"seed = {seed!r} is the held-out seed; allowed: any other integer")
    base = fj.preset("paper") if base is None else base
    return fj.sample(base, robust_ranges(base) if ranges is None else ranges, n, seed=seed)


def held_out_batch(
    base: fj.Params | None = None, n: int = N_HELD_OUT, ranges: dict | None = None
) -> fj.Batch:
    """``n`` scenarios (seed :data:`HELD_OUT_SEED`) never seen in tuning."""
    base = fj.preset("paper") if base is None else base
    return fj.sample(base, robust_ranges(base) if ranges is None else ranges, n, HELD_OUT_SEED)


def disjoint(a: fj.Batch, b: fj.Batch) -> bool:
    """True if no scenario (row of varied values) of ``a`` occurs in ``b``."""
    names = sorted(a.values)
    if names != sorted(b.values):
        return True
    rows_a = {tuple(r) for r in np.stack([a.values[n] for n in names], axis=1).tolist()}
    rows_b = {tuple(r) for r in np.stack([b.values[n] for n in names], axis=1).tolist()}
    return not rows_a & rows_b
