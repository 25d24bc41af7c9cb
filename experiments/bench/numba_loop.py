"""The compiled scalar peer: the closed loop as a plain Numba ``@njit`` loop, one scenario at a
time, over scenarios in parallel with ``prange`` (one per core).

It is the per-step NumPy reference (:mod:`experiments.reference`) compiled, with the same
discretisation and the same order of operations, so it matches it to rounding (tested), and
it is what a user who wants speed without JAX would write: the benchmark's fair peer. The
Grünwald–Letnikov sums are exact over the stored history (O(N_h) per step). Needs the optional
``numba`` package (``pip install -e ".[bench]"``).

Two builds (``simulate_metrics(..., specialised=...)``):

* plain: the model as written, every term of (4), (6), (16), (17) and (31) computed;
* specialised (the bench's peer): what a competent Numba author would write for the paper's
  setting, and what flexjax's scan itself does there: the terms with g = 0 and alpha = 0 left
  out (no ``cos`` in the plant, the estimator or u_eq: flexjax's ``zeros``), and the
  per-run constants (1 / (J n^2), 1 / (m l^2), c_d, v n^2, K n, n Gamma_c) computed once per
  run instead of once per stage (flexjax's ``PlantConstants``). Rows with g or alpha not zero
  are refused. Products by reciprocals round differently from the plain build's divisions.
"""

from __future__ import annotations

import math

import numpy as np

SURFACE_CODES = {"pd": 0, "pid": 1, "pd_mu": 2, "pi_lambda_d_mu": 3}

# The flat parameter vector: (group, field) per slot.
FIELDS = (
    *(("plant", f) for f in ("J", "v", "n", "K", "m", "l", "K1", "K3", "xi", "alpha", "g")),
    ("plant", "gamma_c"),
    ("plant", "v_sat"),
    *(("nominal", f) for f in ("J", "v", "n", "K", "m", "l", "K1", "xi", "alpha", "g")),
    *(("environment", f) for f in ("k_e", "v_e", "theta_c")),
    *(("impedance", f) for f in ("F_d", "k_e_star", "v_e_star", "threshold")),
    *(
        ("gains", f)
        for f in ("S_p", "S_i", "S_d", "mu", "lam", "k_s", "k_st", "L_free", "L_contact", "phi")
    ),
)
METRICS = ("e_p_deg", "e_f_N", "rmse", "rmsv_V", "t_contact_s", "f_steady_N", "u_max_V")


def pack(params: dict) -> np.ndarray:
    """The flat float64 vector of a parameter dict (``flexjax.params_to_dict`` layout)."""
    return np.array([float(params[group][name]) for group, name in FIELDS], dtype=np.float64)


INDEX = {f"{group}.{name}": i for i, (group, name) in enumerate(FIELDS)}


def pack_batch(params, size: int) -> np.ndarray:
    """The ``(size, len(FIELDS))`` vectors of a ``flexjax.Params`` batch (scalar leaves are
    shared by every scenario)."""
    columns = []
    for group, name in FIELDS:
        leaf = np.asarray(getattr(getattr(params, group), name), dtype=np.float64)
        columns.append(np.broadcast_to(leaf, (size,)))
    return np.stack(columns, axis=1)


def _build(specialised: bool = False):
    import numba

    known_zero = bool(specialised)  # a compile-time constant of every kernel below

    njit = numba.njit(cache=False, fastmath=False)
    i_plant = tuple(INDEX[f"plant.{f}"] for f in ("J", "v", "n", "K", "m", "l", "K1", "K3", "xi"))
    i_alpha, i_g, i_gc = INDEX["plant.alpha"], INDEX["plant.g"], INDEX["plant.gamma_c"]
    i_vsat = INDEX["plant.v_sat"]
    i_env = tuple(INDEX[f"environment.{f}"] for f in ("k_e", "v_e", "theta_c"))
    i_nom = tuple(
        INDEX[f"nominal.{f}"] for f in ("J", "v", "n", "K", "m", "l", "K1", "xi", "alpha", "g")
    )
    i_imp = tuple(INDEX[f"impedance.{f}"] for f in ("F_d", "k_e_star", "v_e_star", "threshold"))
    i_gain = tuple(
        INDEX[f"gains.{f}"]
        for f in ("S_p", "S_i", "S_d", "mu", "lam", "k_s", "k_st", "L_free", "L_contact", "phi")
    )
    I_J, I_V, I_N, I_K, I_M, I_L, I_K1, I_K3, I_XI = i_plant
    I_KE, I_VE, I_TC = i_env

    @njit
    def sign(x):
        if x > 0.0:
            return 1.0
        if x < 0.0:
            return -1.0
        return 0.0

    @njit
    def rhs_force(x2, x3, p):
        l, k_e, v_e, theta_c = p[I_L], p[I_KE], p[I_VE], p[I_TC]
        return k_e * l * (x2 - theta_c) + v_e * l * x3 if x2 >= theta_c else 0.0

    @njit
    def constants(p):
        """(1 / (J n^2), 1 / (m l^2), c_d, v n^2, K n, n Gamma_c) of the true plant."""
        J, v, n, K, m, l = p[I_J], p[I_V], p[I_N], p[I_K], p[I_M], p[I_L]
        c_d = 2.0 * p[I_XI] * l * math.sqrt(m * p[I_K1])
        return 1.0 / (J * n * n), 1.0 / (m * l * l), c_d, v * n * n, K * n, n * p[i_gc]

    @njit
    def rhs_known_zero(x0, x1, x2, x3, V, p, stick, c):
        """(4), (6) with g = alpha = 0 and the per-run constants ``c``."""
        inv_load, inv_tip, c_d, v_n2, K_n, n_gc = c
        n, K, l, K1, K3, gamma_c = p[I_N], p[I_K], p[I_L], p[I_K1], p[I_K3], p[i_gc]
        delta = x0 - x2
        gamma_l = K1 * delta + K3 * delta**3
        if abs(n * x1) >= stick:
            drive = K_n * V - n_gc * sign(x1)
        else:
            drive = K_n * V - n * (sign(V) * min(K * abs(V), gamma_c))
        a_l = (drive - v_n2 * x1 - gamma_l) * inv_load
        f_e = rhs_force(x2, x3, p)
        a_t = (gamma_l - c_d * x3 - f_e * l) * inv_tip
        return x1, a_l, x3, a_t

    @njit
    def rhs(x0, x1, x2, x3, V, p, stick, c):
        if known_zero:
            return rhs_known_zero(x0, x1, x2, x3, V, p, stick, c)
        J, v, n, K, m, l = p[I_J], p[I_V], p[I_N], p[I_K], p[I_M], p[I_L]
        K1, K3, xi, alpha, g, gamma_c = p[I_K1], p[I_K3], p[I_XI], p[i_alpha], p[i_g], p[i_gc]
        delta = x0 - x2
        gamma_l = K1 * delta + K3 * delta**3
        c_d = 2.0 * xi * l * math.sqrt(m * K1)
        omega = n * x1
        if abs(omega) >= stick:
            coul = gamma_c * sign(omega)
        else:
            coul = sign(V) * min(K * abs(V), gamma_c)
        a_l = (K * n * V - v * n * n * x1 - n * coul - gamma_l) / (J * n * n)
        f_e = rhs_force(x2, x3, p)
        a_t = (
            gamma_l - c_d * math.cos(alpha * delta) * x3 - m * g * l * math.cos(x2) - f_e * l
        ) / (m * l * l)
        return x1, a_l, x3, a_t

    @njit
    def gl_weights(order, n):
        w = np.empty(n)
        w[0] = 1.0
        for j in range(1, n):
            w[j] = w[j - 1] * (1.0 - (order + 1.0) / j)
        return w[::-1].copy()  # reversed: the sum is one contiguous dot product

    @njit
    def gl(w_rev, scale, hist, k, n_hist):
        m = min(k + 1, n_hist)
        return scale * np.dot(w_rev[n_hist - m :], hist[k - m + 1 : k + 1])

    @njit
    def desired(t):
        if t < 1.0:
            th, thd, thdd = 5.0 * t * t, 10.0 * t, 10.0
        elif t < 3.0:
            th, thd, thdd = 10.0 * t - 5.0, 10.0, 0.0
        elif t < 4.0:
            th, thd, thdd = 10.0 * (4.0 * t - 0.5 * t * t) - 50.0, 10.0 * (4.0 - t), -10.0
        else:
            th, thd, thdd = 30.0, 0.0, 0.0
        deg = math.pi / 180.0
        return th * deg, thd * deg, thdd * deg

    @njit
    def run(p, surface, observer, n_steps, dt, n_hist, stick, windows):
        K1_p, K3_p, v_sat = p[I_K1], p[I_K3], p[i_vsat]
        J_n, v_n, n_n, K_n, m_n = p[i_nom[0]], p[i_nom[1]], p[i_nom[2]], p[i_nom[3]], p[i_nom[4]]
        l_n, K1_n, xi_n, alpha_n = p[i_nom[5]], p[i_nom[6]], p[i_nom[7]], p[i_nom[8]]
        g_n = p[i_nom[9]]
        F_d, k_e_star, v_e_star, threshold = p[i_imp[0]], p[i_imp[1]], p[i_imp[2]], p[i_imp[3]]
        S_p, S_i, S_d, mu = p[i_gain[0]], p[i_gain[1]], p[i_gain[2]], p[i_gain[3]]
        lam, k_s, k_st, L_free = p[i_gain[4]], p[i_gain[5]], p[i_gain[6]], p[i_gain[7]]
        L_contact, phi = p[i_gain[8]], p[i_gain[9]]
        k_c, k_p, k_ss, t_f = windows[0], windows[1], windows[2], windows[3]
        c = constants(p)
        c_d_n = 2.0 * xi_n * l_n * math.sqrt(m_n * K1_n)
        M_n = J_n * n_n**2 + m_n * l_n**2
        a_n = -m_n * g_n * l_n / M_n
        b_n = K_n * n_n / M_n
        c_n = -(v_n * n_n**2 + c_d_n) / M_n
        kappa = k_e_star * l_n
        ve_over_ke = v_e_star / k_e_star
        n_samples = n_steps + 1
        frac = surface >= 2
        nh = n_hist if frac else 1
        w_mu = gl_weights(mu, nh)
        w_1mmu = gl_weights(1.0 - mu, nh)
        w_mlam = gl_weights(-lam, nh)
        w_2mlmm = gl_weights(2.0 - lam - mu, nh)
        s_mu, s_1mmu = dt ** (-mu), dt ** (-(1.0 - mu))
        s_mlam, s_2mlmm = dt**lam, dt ** (-(2.0 - lam - mu))
        e_hist = np.zeros(n_samples if frac else 1)
        ed_hist = np.zeros(n_samples if frac else 1)
        x0 = x1 = x2 = x3 = 0.0
        d_hat = E = E_dot = integral = V_prev = 0.0
        sum_ep = sum_ef = sum_u2 = sum_fss = u_max = 0.0
        t_contact = math.nan
        for k in range(n_samples):
            t = k * dt
            delta = x0 - x2
            gamma_l = K1_p * delta + K3_p * delta**3
            _, a_l, _, a_t = rhs(x0, x1, x2, x3, V_prev, p, stick, c)
            ddelta = x1 - x3
            stiff = K1_p + 3.0 * K3_p * delta * delta
            g_dot = stiff * ddelta
            g_ddot = stiff * (a_l - a_t) + 6.0 * K3_p * delta * ddelta * ddelta
            th_hat = x0 - gamma_l / K1_n
            dth_hat = x1 - g_dot / K1_n
            ddth_hat = a_l - g_ddot / K1_n
            if known_zero:
                F_hat = (gamma_l - m_n * l_n * l_n * ddth_hat - c_d_n * dth_hat) / l_n
            else:
                F_hat = (
                    gamma_l
                    - m_n * l_n * l_n * ddth_hat
                    - c_d_n * math.cos(alpha_n * (th_hat - x0)) * dth_hat
                    - m_n * g_n * l_n * math.cos(th_hat)
                ) / l_n
            contact = F_hat > threshold
            F_m = F_hat if contact else 0.0
            th_d, dth_d, ddth_d = desired(t)
            th_c_star = x0 + ve_over_ke * x1 - F_m / kappa
            inv_kp = (kappa * (th_d - th_c_star) - F_d) / (F_d * kappa)
            E_ddot = 100.0 * F_m * inv_kp - 20.0 * E_dot - 100.0 * E
            e = x0 - (th_d - E)
            ed = x1 - (dth_d - E_dot)
            integral += e
            if frac:
                e_hist[k] = e
                ed_hist[k] = ed
            if surface == 0:
                sigma = S_p * e + S_d * ed
                P = (S_p / S_d) * ed
                Q = 0.0
            elif surface == 1:
                sigma = S_p * e + S_i * (dt * integral) + S_d * ed
                P = (S_p / S_d) * ed
                Q = (S_i / S_d) * e
            elif surface == 2:
                sigma = S_p * e + S_d * gl(w_mu, s_mu, e_hist, k, nh)
                P = (S_p / S_d) * gl(w_1mmu, s_1mmu, ed_hist, k, nh)
                Q = 0.0
            else:
                sigma = (
                    S_p * e
                    + S_i * gl(w_mlam, s_mlam, e_hist, k, nh)
                    + S_d * gl(w_mu, s_mu, e_hist, k, nh)
                )
                P = (S_p / S_d) * gl(w_1mmu, s_1mmu, ed_hist, k, nh)
                Q = (S_i / S_d) * gl(w_2mlmm, s_2mlmm, e_hist, k, nh)
            z = -F_m * l_n / M_n
            gravity = 0.0 if known_zero else a_n * math.cos(x0)
            u_eq = -(1.0 / b_n) * (
                P + Q + gravity + c_n * x1 + z - (ddth_d - E_ddot) + (k_s / S_d) * sigma
            )
            L = L_contact if contact else L_free
            if observer:
                delta_hat = d_hat + L * sigma
                u_n = -delta_hat / (b_n * S_d)
            else:
                delta_hat = 0.0
                u_n = 0.0
            u_s = -k_st * min(max(sigma / phi, -1.0), 1.0) / (b_n * S_d)
            u = u_eq + u_n + u_s
            V = min(max(u, -v_sat), v_sat)
            # metrics of section 5 (true tip angle and force)
            F_e = rhs_force(x2, x3, p)
            if k <= k_c:
                err = (th_d - x2) * (180.0 / math.pi)
                sum_ep += err * err
            if k >= k_p:
                sum_ef += (F_d - F_e) ** 2
            if k >= k_ss:
                sum_fss += F_e
            sum_u2 += u * u
            u_max = max(u_max, abs(u))
            if contact and math.isnan(t_contact):
                t_contact = t
            if k == n_steps:
                break
            k1 = rhs(x0, x1, x2, x3, V, p, stick, c)
            h = 0.5 * dt
            k2 = rhs(x0 + h * k1[0], x1 + h * k1[1], x2 + h * k1[2], x3 + h * k1[3], V, p, stick, c)
            k3 = rhs(x0 + h * k2[0], x1 + h * k2[1], x2 + h * k2[2], x3 + h * k2[3], V, p, stick, c)
            k4 = rhs(
                x0 + dt * k3[0], x1 + dt * k3[1], x2 + dt * k3[2], x3 + dt * k3[3], V, p, stick, c
            )
            s = dt / 6.0
            x0 = x0 + s * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
            x1 = x1 + s * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
            x2 = x2 + s * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2])
            x3 = x3 + s * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3])
            if observer:
                d_hat = d_hat + dt * (
                    -L * (-k_s * sigma + delta_hat + b_n * S_d * u_n + b_n * S_d * u_s)
                )
            E_dot = E_dot + dt * E_ddot
            E = E + dt * E_dot
            V_prev = V
        out = np.empty(7)
        out[0] = math.sqrt(sum_ep * dt / t_f)
        out[1] = math.sqrt(sum_ef * dt / t_f)
        out[2] = out[0] + out[1]
        out[3] = math.sqrt(sum_u2 * dt / t_f)
        out[4] = t_contact
        out[5] = sum_fss / (n_samples - k_ss)
        out[6] = u_max
        return out

    @numba.njit(parallel=True)
    def run_batch(P, surface, observer, n_steps, dt, n_hist, stick, windows):
        out = np.empty((P.shape[0], 7))
        for i in numba.prange(P.shape[0]):
            out[i] = run(P[i], surface, observer, n_steps, dt, n_hist, stick, windows)
        return out

    return run, run_batch


_COMPILED: dict = {}
# what the specialised build leaves out: these must be zero in every row
KNOWN_ZERO = ("plant.g", "plant.alpha", "nominal.g", "nominal.alpha")


def _kernels(specialised: bool = False):
    if specialised not in _COMPILED:
        _COMPILED[specialised] = _build(specialised)
    return _COMPILED[specialised]


def check_known_zero(vectors: np.ndarray) -> None:
    """``ValueError`` naming the field unless every row has g = alpha = 0 (plant and
    nominal model): what the specialised build assumes."""
    for name in KNOWN_ZERO:
        column = vectors[:, INDEX[name]]
        if np.any(column != 0.0):
            bad = float(column[column != 0.0][0])
            raise ValueError(
                f"{name} = {bad!r}: the specialised peer leaves that term out; allowed: 0 "
                "(or specialised=False)"
            )


def simulate_metrics(
    vectors: np.ndarray,
    surface: str,
    *,
    observer: bool = True,
    n_steps: int = 10_000,
    dt: float = 1e-3,
    history_length: int | None = None,
    windows: tuple[float, float, float] = (3.0, 4.5, 8.0),
    stick_threshold: float = 1e-6,
    parallel: bool = True,
    specialised: bool = False,
) -> np.ndarray:
    """Metrics (columns :data:`METRICS`) of each row of ``vectors`` (from :func:`pack`).

    ``parallel`` runs the rows with ``prange`` over the cores, else one after another on one;
    ``specialised``: the build without the g = alpha = 0 terms (module doc; refused for rows
    where they are not zero).
    """
    vectors = np.atleast_2d(np.asarray(vectors, dtype=np.float64))
    if specialised:
        check_known_zero(vectors)
    run, run_batch = _kernels(bool(specialised))
    n_hist = n_steps + 1 if history_length is None else int(history_length)
    t_c, t_p, t_steady = windows
    win = np.array(
        [round(t_c / dt), round(t_p / dt), round(t_steady / dt), n_steps * dt], dtype=np.float64
    )
    args = (SURFACE_CODES[surface], bool(observer), int(n_steps), float(dt), n_hist)
    if parallel:
        return run_batch(vectors, *args, float(stick_threshold), win)
    return np.stack([run(v, *args, float(stick_threshold), win) for v in vectors])
