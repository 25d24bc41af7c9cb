"""Independent NumPy float64 reference simulator for the flexible-arm impedance controller.

This module is written from the model specification (``docs/model.md``: the SPEC reading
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

Public functions: :func:`simulate_reference` and :func:`metrics_reference`.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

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

_DEG = math.pi / 180.0


# ---------------------------------------------------------------------------------------------
# Desired trajectory (51): degrees in the paper, converted to rad here.
# ---------------------------------------------------------------------------------------------
def desired_trajectory(t: float) -> tuple[float, float, float]:
    """Return (θ_d, θ̇_d, θ̈_d) in rad, rad/s, rad/s² for eq. (51) of the paper.

    θ_d(t) [deg] = 5t² on [0,1), 10t − 5 on [1,3), 10(4t − t²/2) − 50 on [3,4), 30 for t ≥ 4,
    with its exact piecewise first and second derivatives.
    """
    if t < 1.0:
        th, thd, thdd = 5.0 * t * t, 10.0 * t, 10.0
    elif t < 3.0:
        th, thd, thdd = 10.0 * t - 5.0, 10.0, 0.0
    elif t < 4.0:
        th, thd, thdd = 10.0 * (4.0 * t - 0.5 * t * t) - 50.0, 10.0 * (4.0 - t), -10.0
    else:
        th, thd, thdd = 30.0, 0.0, 0.0
    return th * _DEG, thd * _DEG, thdd * _DEG


# ---------------------------------------------------------------------------------------------
# Block I: true plant
# ---------------------------------------------------------------------------------------------
def _sign(x: float) -> float:
    """Sign with sign(0) = 0 (as numpy.sign)."""
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return 0.0


def damping_coefficient(p: dict) -> float:
    """c_d = 2 ξ l sqrt(m K1) for a parameter dict ``p``."""
    return 2.0 * p["xi"] * p["l"] * math.sqrt(p["m"] * p["K1"])


def environment_force(theta_t: float, dtheta_t: float, plant: dict, env: dict) -> float:
    """True contact force (10): k_e l (θ_t − θ_c) + v_e l θ̇_t while θ_t ≥ θ_c, else 0."""
    if theta_t >= env["theta_c"]:
        l = plant["l"]
        return env["k_e"] * l * (theta_t - env["theta_c"]) + env["v_e"] * l * dtheta_t
    return 0.0


def plant_rhs(
    x: tuple[float, float, float, float],
    V: float,
    plant: dict,
    env: dict,
    stick_threshold: float,
) -> tuple[float, float, float, float]:
    """True-plant right-hand side d/dt (θ_l, θ̇_l, θ_t, θ̇_t) with the voltage V held.

    Motor + gear (4) with motor-side Coulomb friction (5), coupling torque (7), tip (6)/(15)
    and the spring-damper wall (10), all with TRUE plant parameters.
    """
    th_l, dth_l, th_t, dth_t = x
    J, v, n, K = plant["J"], plant["v"], plant["n"], plant["K"]
    m, l = plant["m"], plant["l"]
    delta = th_l - th_t
    gamma_l = plant["K1"] * delta + plant["K3"] * delta**3
    c_d = damping_coefficient(plant)

    omega_m = n * dth_l
    if abs(omega_m) >= stick_threshold:
        gamma_coul = plant["gamma_c"] * _sign(omega_m)
    else:
        gamma_coul = _sign(V) * min(K * abs(V), plant["gamma_c"])

    ddth_l = (K * n * V - v * n * n * dth_l - n * gamma_coul - gamma_l) / (J * n * n)
    f_e = environment_force(th_t, dth_t, plant, env)
    ddth_t = (
        gamma_l
        - c_d * math.cos(plant["alpha"] * delta) * dth_t
        - m * plant["g"] * l * math.cos(th_t)
        - f_e * l
    ) / (m * l * l)
    return dth_l, ddth_l, dth_t, ddth_t


def rk4(rhs, x, dt):
    """One classical RK4 step of x' = rhs(x) of length dt."""
    k1 = rhs(x)
    k2 = rhs(tuple(xi + 0.5 * dt * ki for xi, ki in zip(x, k1)))
    k3 = rhs(tuple(xi + 0.5 * dt * ki for xi, ki in zip(x, k2)))
    k4 = rhs(tuple(xi + dt * ki for xi, ki in zip(x, k3)))
    return tuple(
        xi + dt / 6.0 * (a + 2.0 * b + 2.0 * c + d) for xi, a, b, c, d in zip(x, k1, k2, k3, k4)
    )


def rk4_step(x, V, dt, plant, env, stick_threshold):
    """One classical RK4 step of the true plant with V held (friction/contact at every stage)."""
    return rk4(lambda y: plant_rhs(y, V, plant, env, stick_threshold), x, dt)


# ---------------------------------------------------------------------------------------------
# Block I as a hybrid system (the default integration): friction and wall as modes
# ---------------------------------------------------------------------------------------------
def mode_rhs(x, V, mode, plant, env):
    """Right-hand side in the modes ``mode = (slip, wall)``: slip = ±1 sliding (friction
    Γ_c·slip), 0 stuck (θ̈_l = 0); wall = 1 while the wall of (10) pushes the tip."""
    slip, wall = mode
    th_l, dth_l, th_t, dth_t = x
    n, m, l = plant["n"], plant["m"], plant["l"]
    delta = th_l - th_t
    gamma_l = plant["K1"] * delta + plant["K3"] * delta**3
    if slip == 0:
        ddth_l = 0.0
    else:
        ddth_l = (
            plant["K"] * n * V - plant["v"] * n * n * dth_l - n * plant["gamma_c"] * slip - gamma_l
        ) / (plant["J"] * n * n)
    f_e = 0.0
    if wall:
        f_e = env["k_e"] * l * (th_t - env["theta_c"]) + env["v_e"] * l * dth_t
    ddth_t = (
        gamma_l
        - damping_coefficient(plant) * math.cos(plant["alpha"] * delta) * dth_t
        - m * plant["g"] * l * math.cos(th_t)
        - f_e * l
    ) / (m * l * l)
    return dth_l, ddth_l, dth_t, ddth_t


def _rk4_modes(x, V, dt, mode, plant, env):
    return rk4(lambda y: mode_rhs(y, V, mode, plant, env), x, dt)


def _holding(x, V, plant):
    """K V − Γ_l / n: the friction a stuck motor needs (θ̈_l = 0 in (4))."""
    delta = x[0] - x[2]
    return plant["K"] * V - (plant["K1"] * delta + plant["K3"] * delta**3) / plant["n"]


def _events(x, x_end, V, mode, plant, env):
    """The event functions that changed sign from ``x`` to ``x_end`` in ``mode``, each as a
    function of the state, positive before the event."""
    slip, wall = mode
    found = []
    if slip != 0 and slip * x_end[1] < 0.0:
        found.append(("stop", lambda y: slip * y[1]))
    if slip == 0 and abs(_holding(x_end, V, plant)) > plant["gamma_c"]:
        exit_side = 1.0 if _holding(x_end, V, plant) > 0 else -1.0
        found.append(("breakaway", lambda y: plant["gamma_c"] - exit_side * _holding(y, V, plant)))
    wall_side = 1.0 if wall else -1.0
    if wall_side * (x_end[2] - env["theta_c"]) < 0.0:
        found.append(("wall", lambda y: wall_side * (y[2] - env["theta_c"])))
    return found


def hybrid_step(x, mode, V, dt, plant, env, max_events: int = 16):
    """The plant over dt with V held, as a hybrid system: one RK4 step in the current modes;
    where an event function changed sign, the event time is found by Illinois regula falsi
    on the length of a fresh RK4 step from the start (so the state at the event is RK4's own;
    the bracket's end just past the event is taken),
    the mode switched there, and the rest of the step integrated the same way (any number
    of events, up to ``max_events``)."""
    slip, wall = mode
    t = 0.0
    for _ in range(max_events):
        # the modes the state and voltage call for at this instant
        hold = _holding(x, V, plant)
        if slip == 0 and abs(hold) > plant["gamma_c"]:
            slip = 1 if hold > 0 else -1
        left = dt - t
        x_end = _rk4_modes(x, V, left, (slip, wall), plant, env)
        found = _events(x, x_end, V, (slip, wall), plant, env)
        if not found:
            return x_end, (slip, wall)
        first, tau = None, math.inf
        for name, g in found:
            a, b = 0.0, left
            ga, gb = g(x), g(x_end)
            side = 0
            for _ in range(200):
                c = (a * gb - b * ga) / (gb - ga) if gb != ga else 0.5 * (a + b)
                gc = g(_rk4_modes(x, V, c, (slip, wall), plant, env))
                if gc < 0.0:
                    b, gb = c, gc
                    if side == -1:
                        ga *= 0.5
                    side = -1
                else:
                    a, ga = c, gc
                    if side == 1:
                        gb *= 0.5
                    side = 1
                if b - a <= 1e-15 * dt:
                    break
            # b is just past the event (g(b) < 0): the new mode starts where it is due, so a
            # breakaway at a holding torque of exactly Gamma_c cannot stop again at once
            if b < tau:
                first, tau = name, b
        x = list(_rk4_modes(x, V, tau, (slip, wall), plant, env))
        if first == "stop":
            x[1] = 0.0
            hold = _holding(x, V, plant)
            slip = 0 if abs(hold) <= plant["gamma_c"] else (1 if hold > 0 else -1)
        elif first == "breakaway":
            slip = 1 if _holding(x, V, plant) > 0 else -1
        else:  # wall
            x[2] = env["theta_c"]
            wall = 1 - wall
        x = tuple(x)
        t += tau
    raise RuntimeError(f"more than {max_events} events in one step")


# ---------------------------------------------------------------------------------------------
# Grünwald–Letnikov
# ---------------------------------------------------------------------------------------------
def gl_weights(alpha: float, n: int) -> np.ndarray:
    """GL weights w_0 = 1, w_j = w_{j-1} (1 − (α+1)/j), j = 0..n-1."""
    w = np.empty(n, dtype=np.float64)
    w[0] = 1.0
    for j in range(1, n):
        w[j] = w[j - 1] * (1.0 - (alpha + 1.0) / j)
    return w


class _GL:
    """D^α on a stored history: dt^(−α) Σ_{j=0}^{min(k, N_h−1)} w_j f_{k−j}."""

    def __init__(self, alpha: float, n_hist: int, dt: float):
        self.n_hist = n_hist
        # reversed weights so that the sum is one contiguous dot product:
        # Σ_j w_j f_{k-j} = dot(w_rev[N_h-m:], f[k-m+1:k+1]), m = min(k+1, N_h)
        self.w_rev = gl_weights(alpha, n_hist)[::-1].copy()
        self.scale = dt ** (-alpha)

    def __call__(self, hist: np.ndarray, k: int) -> float:
        m = min(k + 1, self.n_hist)
        return self.scale * float(np.dot(self.w_rev[self.n_hist - m :], hist[k - m + 1 : k + 1]))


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
        ops = [_GL(order(knot["mu"][i], knot["lam"][i]), n_hist, dt) for i in range(n_knots)]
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
            friction = 0 if abs(omega_m) < stick_threshold else int(_sign(omega_m))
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
