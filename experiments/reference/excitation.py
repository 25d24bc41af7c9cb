"""The free arm under a small stabilising law, sample by sample (NumPy float64): the
independent maker of open-loop excitation logs for the identification tests.

At each sample t_k the command u_k = k_p (r_k - θ_l) - k_d θ̇_l is computed from the state,
clipped at ±v_sat and held over [t_k, t_k+1) while the plant advances as a hybrid system
(:func:`experiments.reference.plant.hybrid_step`); the arm starts at rest at 0, stuck. The
reference r (rad, one value per sample) is an input.
"""

from __future__ import annotations

import numpy as np

from .plant import hybrid_step


def excite_reference(
    params: dict,
    reference: np.ndarray,
    dt: float = 1e-3,
    gains: tuple[float, float] = (5.0, 0.1),
    substeps: int = 1,
) -> dict[str, np.ndarray]:
    """The excitation run: ``t``, ``u`` (the command before the amplifier), ``theta_l``,
    ``Gamma_l`` (the coupling torque K1 δ + K3 δ³) and ``friction`` (±1 sliding, 0
    stuck), one value per sample of ``reference``; ``params`` as for
    :func:`experiments.reference.simulate_reference` (``plant`` and ``environment``)."""
    plant, env = params["plant"], params["environment"]
    k_p, k_d = gains
    n = len(reference)
    out = {key: np.zeros(n) for key in ("t", "u", "theta_l", "Gamma_l")}
    out["friction"] = np.zeros(n, dtype=np.int32)
    x = (0.0, 0.0, 0.0, 0.0)
    mode = (0, 1 if x[2] >= env["theta_c"] else 0)
    for k in range(n):
        theta_l, rate, theta_t, _ = x
        delta = theta_l - theta_t
        u = k_p * (reference[k] - theta_l) - k_d * rate
        out["t"][k] = k * dt
        out["u"][k] = u
        out["theta_l"][k] = theta_l
        out["Gamma_l"][k] = plant["K1"] * delta + plant["K3"] * delta**3
        out["friction"][k] = mode[0]
        V = min(max(u, -plant["v_sat"]), plant["v_sat"])
        for _ in range(substeps):
            x, mode = hybrid_step(x, mode, V, dt / substeps, plant, env)
    return out
