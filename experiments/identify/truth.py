"""The arms of the recovery study and the benchmark, and their traces made by the
independent NumPy reference loop (``experiments.reference``), never by the code that fits.

A seed's true arm: each of the plant's J, v, gamma_c, m, K1, xi 10-30 % from the paper
preset (uniform in size, random sign), the wall's k_e and v_e log-uniform over the
robustness ranges (10-1000 N/m, 0.1-10 N s/m). Its traces: the paper's task under the
controller (PD^mu, Table II gains, the preset's nominal model) and the free arm excited by a
seeded multisine (the held-out trace: another multisine), read through the sensors' model
(``flexjax.measure``: the 2 pi / 200,000 rad encoder, 0.01 N m gauge noise).
"""

from __future__ import annotations

import math

import numpy as np

import flexjax as fj
from experiments.reference import excite_reference, simulate_reference

PLANT_FIELDS = ("J", "v", "gamma_c", "m", "K1", "xi")
OFFSET = (0.10, 0.30)  # the plant's relative distance from the preset
K_E, V_E = (10.0, 1000.0), (0.1, 10.0)


def true_arm(seed: int) -> fj.Params:
    """The true arm of ``seed`` (module doc)."""
    rng = np.random.default_rng([seed, 35])
    params = fj.preset("paper")
    plant = {}
    for name in PLANT_FIELDS:
        size = rng.uniform(*OFFSET)
        sign = rng.choice([-1.0, 1.0])
        plant[name] = float(getattr(params.plant, name)) * (1.0 + sign * size)
    k_e = math.exp(rng.uniform(math.log(K_E[0]), math.log(K_E[1])))
    v_e = math.exp(rng.uniform(math.log(V_E[0]), math.log(V_E[1])))
    return params.replace(
        plant=params.plant.replace(**plant),
        environment=params.environment.replace(k_e=k_e, v_e=v_e),
    )


def reference_traces(truth: fj.Params, seed: int, horizon: float = 10.0):
    """(closed-loop, open-loop, held-out open-loop) Experiments of ``truth``, made by the
    NumPy reference and read through the sensors' model."""
    dt = 1e-3
    n = int(round(horizon / dt))
    rng = np.random.default_rng([seed, 36])
    table = fj.params_to_dict(truth)
    closed = simulate_reference(table, "pd_mu", n_steps=n, dt=dt)
    out = [_trace(closed["t"], closed["u"], closed["theta_l"], closed["Gamma_l"], rng,
                  f"closed-loop reference (seed {seed})")]  # fmt: skip
    for label, stream in (("open-loop", 1), ("held-out", 2)):
        reference = fj.multisine(n + 1, dt, rng=np.random.default_rng([seed, 37, stream]))
        run = excite_reference(table, reference, dt)
        out.append(_trace(run["t"], run["u"], run["theta_l"], run["Gamma_l"], rng,
                          f"{label} reference (seed {seed})"))  # fmt: skip
    closed_trace, open_trace, held_out = out
    return (fj.Experiment("closed", closed_trace), fj.Experiment("open", open_trace),
            fj.Experiment("open", held_out))  # fmt: skip


def _trace(t, u, theta_l, gamma_l, rng, name) -> fj.Trace:
    angle, torque = fj.measure(theta_l, gamma_l, rng=rng)
    return fj.Trace(t=np.asarray(t), u=np.asarray(u), theta_l=angle, gamma_l=torque, name=name)
