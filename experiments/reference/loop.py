"""Independent NumPy float64 reference simulator for the flexible-arm impedance controller:
the closed loop, sample by sample, and its metrics.

This package is written from the model specification (``docs/model.md``: the SPEC reading
and the discretisation contract that pins down the choices SPEC leaves open)
**independently of the ``flexjax`` package**: it does not import or copy anything from
``flexjax``.  It exists so that the JAX implementation can be
checked against a second, deliberately plain implementation: one Python loop over the samples,
scalar float64 arithmetic, classical RK4 for the plant, and NumPy dot products for the
Grünwald–Letnikov sums.

Conventions (SI units, angles in rad inside the model):

* Samples ``k = 0..n_steps`` at ``t_k = k*dt``; every output array has length ``n_steps + 1``.
* At each sample the controller computes ``u_k`` from the current state; the plant is then
  advanced by one RK4 step with ``V_k = clip(u_k, -v_sat, v_sat)`` held over the step.
* Block II (tip / force estimate) uses the true plant right-hand side evaluated at the current
  state and the *previous* held voltage ``V_{k-1}`` (``V_{-1} = 0``) for the derivatives.
* The observer state and the impedance filter are advanced after the plant step (forward Euler
  for the observer, semi-implicit Euler for the impedance filter).

Public functions: :func:`simulate_reference` and :func:`metrics_reference` (the plant is in
``plant.py``, the desired trajectory and the GL operators in ``controller.py``).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from .controller import GL, desired_trajectory
from .plant import (
    damping_coefficient,
    environment_force,
    hybrid_step,
    mode_rhs,
    plant_rhs,
    rk4_step,
    sign,
)

SURFACES = ("pd", "pid", "pd_mu", "pi_lambda_d_mu")

# The series of :func:`simulate_reference`, one value per sample (``contact`` is bool).
SERIES = (
    "t",
    "theta_d",
    "theta_r",
    "theta_l",
    "theta_t",
    "theta_t_hat",
    "F_e",
    "F_e_hat",
    "Gamma_l",
    "u",
    "V",
    "sigma",
    "delta_hat",
    "contact",
    "friction",
)


# ---------------------------------------------------------------------------------------------
# Simulation
# ---------------------------------------------------------------------------------------------
def simulate_reference(
    params: dict,
    surface: str,
    observer: bool = True,
    n_steps: int = 10000,
    dt: float = 1e-3,
    history_length: int | None = None,
    impedance_angle: str = "load",
    surface_angle: str = "load",
    stick_threshold: float = 1e-6,
    schedule: tuple | None = None,
    integration: str = "hybrid",
    substeps: int = 1,
) -> dict[str, np.ndarray]:
    """Simulate the closed loop (Blocks I–III + sliding-mode inner loop) sample by sample.

    Written from SPEC.md independently of ``flexjax``.

    Parameters
    ----------
    params
        dict of dicts: ``plant`` (true plant), ``nominal`` (controller's copy), ``environment``,
        ``impedance``, ``gains`` (keys as in SPEC / the reference contract).
    surface
        one of ``"pd"``, ``"pid"``, ``"pd_mu"``, ``"pi_lambda_d_mu"``.
    observer
        disturbance observer on (u_n = −δ̂/(b S_d)) or off (conventional SMC, u_n = 0).
    n_steps, dt
        number of steps and the sample time; outputs have ``n_steps + 1`` samples.
    history_length
        GL history length N_h; ``None`` means full memory (``n_steps + 1``).
    impedance_angle
        ``"load"`` (θ_l, θ̇_l) or ``"tip"`` (θ̂_t, θ̂̇_t) in the hypothetical contact angle (19).
    surface_angle
        ``"load"`` (e = θ_l − θ_r) or ``"tip"`` (e = θ̂_t − θ_r) in the sliding surface.
    stick_threshold
        |n θ̇_l| below which the motor counts as stopped in the Coulomb model (5) (paper
        integration only).
    integration
        ``"hybrid"``: friction and wall as modes with their events located inside the step
        (:func:`hybrid_step`); ``"paper"``: (5) and (10) evaluated in every RK4 stage.
    substeps
        plant steps of dt / substeps per sample (the controller still samples at dt).
    schedule
        ``(times, {gain: knot values})``: those gains piecewise linear in time through the
        knots (constant outside); a scheduled order blends one GL operator per knot,
        Σ_i w_i(t) D^(α_i) (the definition of ``flexjax.Schedule``).

    Returns
    -------
    dict of float64 arrays (``contact`` is bool) of length ``n_steps + 1``, keyed by the
    names of ``SERIES``: t, theta_d, theta_r, theta_l, theta_t, theta_t_hat, F_e, F_e_hat,
    Gamma_l, u, V, sigma, delta_hat, contact, friction (the friction mode: ±1 sliding, 0
    stuck; for the paper integration, 0 below the stick threshold).
    """
    if surface not in SURFACES:
        raise ValueError(f"unknown surface {surface!r}; expected one of {SURFACES}")
    if impedance_angle not in ("load", "tip"):
        raise ValueError(f"impedance_angle must be 'load' or 'tip', got {impedance_angle!r}")
    if surface_angle not in ("load", "tip"):
        raise ValueError(f"surface_angle must be 'load' or 'tip', got {surface_angle!r}")
    if integration not in ("hybrid", "paper"):
        raise ValueError(f"integration must be 'hybrid' or 'paper', got {integration!r}")
    hybrid = integration == "hybrid"

    plant = params["plant"]
    nom = params["nominal"]
    env = params["environment"]
    imp = params["impedance"]
    gains = params["gains"]

    n_samples = n_steps + 1
    n_hist = n_samples if history_length is None else int(history_length)
    if n_hist < 1:
        raise ValueError("history_length must be >= 1")

    # --- nominal model (26) -------------------------------------------------------------------
    K1_n, m_n, l_n = nom["K1"], nom["m"], nom["l"]
    alpha_n, g_n = nom["alpha"], nom["g"]
    c_d_n = damping_coefficient(nom)
    M_n = nom["J"] * nom["n"] ** 2 + m_n * l_n**2
    a_n = -m_n * g_n * l_n / M_n
    b_n = nom["K"] * nom["n"] / M_n
    c_n = -(nom["v"] * nom["n"] ** 2 + c_d_n) / M_n

    # --- true coupling stiffness (for derivatives of the measured Γ_l) --------------------------
    K1_p, K3_p = plant["K1"], plant["K3"]
    v_sat = plant["v_sat"]

    # --- impedance ------------------------------------------------------------------------------
    F_d = imp["F_d"]
    kappa = imp["k_e_star"] * l_n
    ve_over_ke = imp["v_e_star"] / imp["k_e_star"]
    threshold = imp["threshold"]

    # --- gains ----------------------------------------------------------------------------------
    S_p, S_i, S_d = gains["S_p"], gains["S_i"], gains["S_d"]
    k_s, k_st = gains["k_s"], gains["k_st"]
    L_free, L_contact, phi = gains["L_free"], gains["L_contact"], gains["phi"]

    # --- scheduled gains: knot values and the hat weights of the sample's time ---------------
    times, knots = schedule if schedule is not None else ((0.0,), {})
    n_knots = len(times)
    knot = {
        name: np.asarray(knots[name], float) if name in knots else np.full(n_knots, gains[name])
        for name in ("mu", "lam")
    }
    weights = np.ones(1)

    def hat(t: float) -> np.ndarray:
        return np.array([np.interp(t, times, np.eye(n_knots)[i]) for i in range(n_knots)])

    def blended(order) -> Callable[[np.ndarray, int], float]:
        """Σ_i w_i D^(order(mu_i, lam_i)) at the current weights."""
        ops = [GL(order(knot["mu"][i], knot["lam"][i]), n_hist, dt) for i in range(n_knots)]
        return lambda hist, k: sum(w * op(hist, k) for w, op in zip(weights, ops))

    # --- GL operators ---------------------------------------------------------------------------
    if surface in ("pd_mu", "pi_lambda_d_mu"):
        D_mu_e = blended(lambda m, la: m)
        D_1mmu_ed = blended(lambda m, la: 1.0 - m)
    if surface == "pi_lambda_d_mu":
        D_mlam_e = blended(lambda m, la: -la)
        D_2mlmm_e = blended(lambda m, la: 2.0 - la - m)

    e_hist = np.zeros(n_samples)
    ed_hist = np.zeros(n_samples)

    # --- outputs --------------------------------------------------------------------------------
    kinds = {"contact": bool, "friction": np.int32}
    out = {key: np.zeros(n_samples, dtype=kinds.get(key, float)) for key in SERIES}

    # --- states ---------------------------------------------------------------------------------
    x = (0.0, 0.0, 0.0, 0.0)  # θ_l, θ̇_l, θ_t, θ̇_t
    d_hat = 0.0
    E, E_dot = 0.0, 0.0
    integral = 0.0  # Σ_{j≤k} e_j (times dt when used)
    V_prev = 0.0
    mode = (0, 1 if x[2] >= params["environment"]["theta_c"] else 0)  # at rest: stuck

    for k in range(n_samples):
        t = k * dt
        th_l, dth_l, th_t, dth_t = x
        if schedule is not None:
            weights = hat(t)
            at = {name: float(np.dot(values, weights)) for name, values in knots.items()}
            S_p, S_i, S_d = at.get("S_p", S_p), at.get("S_i", S_i), at.get("S_d", S_d)
            k_s, k_st, phi = at.get("k_s", k_s), at.get("k_st", k_st), at.get("phi", phi)
            L_free, L_contact = at.get("L_free", L_free), at.get("L_contact", L_contact)

        # ---- Block II: measurable Γ_l, tip estimate (16) and force estimate (17) ---------------
        delta = th_l - th_t
        gamma_l = K1_p * delta + K3_p * delta**3
        if hybrid:
            _, ddth_l, _, ddth_t = mode_rhs(x, V_prev, mode, plant, env)
        else:
            _, ddth_l, _, ddth_t = plant_rhs(x, V_prev, plant, env, stick_threshold)
        ddelta = dth_l - dth_t
        dddelta = ddth_l - ddth_t
        stiff = K1_p + 3.0 * K3_p * delta * delta
        gamma_l_dot = stiff * ddelta
        gamma_l_ddot = stiff * dddelta + 6.0 * K3_p * delta * ddelta * ddelta

        th_t_hat = th_l - gamma_l / K1_n
        dth_t_hat = dth_l - gamma_l_dot / K1_n
        ddth_t_hat = ddth_l - gamma_l_ddot / K1_n
        F_e_hat = (
            gamma_l
            - m_n * l_n * l_n * ddth_t_hat
            - c_d_n * math.cos(alpha_n * (th_t_hat - th_l)) * dth_t_hat
            - m_n * g_n * l_n * math.cos(th_t_hat)
        ) / l_n
        contact = F_e_hat > threshold
        F_m = F_e_hat if contact else 0.0

        # ---- Block III: target impedance ------------------------------------------------------
        th_d, dth_d, ddth_d = desired_trajectory(t)
        if impedance_angle == "load":
            th_c_star = th_l + ve_over_ke * dth_l - F_m / kappa
        else:
            th_c_star = th_t_hat + ve_over_ke * dth_t_hat - F_m / kappa
        inv_kp = (kappa * (th_d - th_c_star) - F_d) / (F_d * kappa)
        E_ddot = 100.0 * F_m * inv_kp - 20.0 * E_dot - 100.0 * E
        th_r = th_d - E
        dth_r = dth_d - E_dot
        ddth_r = ddth_d - E_ddot

        # ---- inner loop: errors, histories, surface ---------------------------------------------
        if surface_angle == "load":
            e = th_l - th_r
            ed = dth_l - dth_r
        else:
            e = th_t_hat - th_r
            ed = dth_t_hat - dth_r
        e_hist[k] = e
        ed_hist[k] = ed
        integral += e

        if surface == "pd":
            sigma = S_p * e + S_d * ed
            P = (S_p / S_d) * ed
            Q = 0.0
        elif surface == "pid":
            sigma = S_p * e + S_i * (dt * integral) + S_d * ed
            P = (S_p / S_d) * ed
            Q = (S_i / S_d) * e
        elif surface == "pd_mu":
            sigma = S_p * e + S_d * D_mu_e(e_hist, k)
            P = (S_p / S_d) * D_1mmu_ed(ed_hist, k)
            Q = 0.0
        else:  # pi_lambda_d_mu
            sigma = S_p * e + S_i * D_mlam_e(e_hist, k) + S_d * D_mu_e(e_hist, k)
            P = (S_p / S_d) * D_1mmu_ed(ed_hist, k)
            Q = (S_i / S_d) * D_2mlmm_e(e_hist, k)

        z = -F_m * l_n / M_n
        u_eq = -(1.0 / b_n) * (
            P + Q + a_n * math.cos(th_l) + c_n * dth_l + z - ddth_r + (k_s / S_d) * sigma
        )

        L = L_contact if contact else L_free
        if observer:
            delta_hat = d_hat + L * sigma
            u_n = -delta_hat / (b_n * S_d)
        else:
            delta_hat = 0.0
            u_n = 0.0
        sat = min(max(sigma / phi, -1.0), 1.0)
        u_s = -k_st * sat / (b_n * S_d)
        u = u_eq + u_n + u_s
        V = min(max(u, -v_sat), v_sat)

        # ---- record ------------------------------------------------------------------------
        F_e = environment_force(th_t, dth_t, plant, env)
        if hybrid:
            F_e = (
                env["k_e"] * plant["l"] * (th_t - env["theta_c"]) + env["v_e"] * plant["l"] * dth_t
            )
            F_e = F_e if mode[1] else 0.0
        values = (t, th_d, th_r, th_l, th_t, th_t_hat, F_e, F_e_hat, gamma_l, u, V, sigma)
        if hybrid:
            friction = mode[0]
        else:
            omega_m = plant["n"] * dth_l
            friction = 0 if abs(omega_m) < stick_threshold else int(sign(omega_m))
        for key, value in zip(SERIES, (*values, delta_hat, contact, friction), strict=True):
            out[key][k] = value

        if k == n_steps:
            break  # the advance after the last sample is discarded

        # ---- advance: plant (RK4, V held), observer (Euler), impedance (semi-implicit Euler) ----
        for _ in range(substeps):
            if hybrid:
                x, mode = hybrid_step(x, mode, V, dt / substeps, plant, env)
            else:
                x = rk4_step(x, V, dt / substeps, plant, env, stick_threshold)
        if observer:
            d_hat = d_hat + dt * (
                -L * (-k_s * sigma + delta_hat + b_n * S_d * u_n + b_n * S_d * u_s)
            )
        E_dot = E_dot + dt * E_ddot
        E = E + dt * E_dot
        V_prev = V

    return out


# ---------------------------------------------------------------------------------------------
# Metrics (§5 of the paper)
# ---------------------------------------------------------------------------------------------
def metrics_reference(
    series: dict,
    F_d: float,
    dt: float = 1e-3,
    t_c: float = 3.0,
    t_p: float = 4.5,
    t_f: float = 10.0,
    t_steady: float = 8.0,
) -> dict[str, float]:
    """Performance criteria of §5 computed on the output of :func:`simulate_reference`.

    Written from SPEC.md independently of ``flexjax``.  Windows are by integer sample index:
    e_p over k ≤ round(t_c/dt) (true tip angle, degrees), e_f over k ≥ round(t_p/dt) (true
    force, N), steady force = mean F_e over k ≥ round(t_steady/dt).  RMSV over all samples;
    the chattering measure is the total variation Σ|u_k − u_(k−1)| over the run per second.
    ``n_saturated`` counts |u| > v_sat; since V = clip(u, −v_sat, v_sat) this is exactly the
    number of samples where |u| > |V| (so v_sat need not be passed in).
    """
    theta_d = np.asarray(series["theta_d"], dtype=np.float64)
    theta_t = np.asarray(series["theta_t"], dtype=np.float64)
    F_e = np.asarray(series["F_e"], dtype=np.float64)
    u = np.asarray(series["u"], dtype=np.float64)
    V = np.asarray(series["V"], dtype=np.float64)
    contact = np.asarray(series["contact"], dtype=bool)

    k_c = int(round(t_c / dt))
    k_p = int(round(t_p / dt))
    k_s = int(round(t_steady / dt))

    err_deg = np.degrees(theta_d[: k_c + 1] - theta_t[: k_c + 1])
    e_p = math.sqrt(float(np.sum(err_deg**2)) * dt / t_f)
    e_f = math.sqrt(float(np.sum((F_d - F_e[k_p:]) ** 2)) * dt / t_f)
    rmsv = math.sqrt(float(np.sum(u**2)) * dt / t_f)
    idx = np.flatnonzero(contact)
    t_contact = float(idx[0]) * dt if idx.size else float("nan")
    return {
        "e_p_deg": e_p,
        "e_f_N": e_f,
        "rmse": e_p + e_f,
        "rmsv_V": rmsv,
        "t_contact_s": t_contact,
        "f_steady_N": float(np.mean(F_e[k_s:])),
        "u_max_V": float(np.max(np.abs(u))),
        "n_saturated": float(np.count_nonzero(np.abs(u) > np.abs(V))),
        "chatter_V_per_s": float(np.sum(np.abs(np.diff(u)))) / t_f,
    }
