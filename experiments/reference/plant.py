"""Block I of the NumPy reference: the true plant (motor, Coulomb friction, coupling, tip,
spring-damper wall), one classical RK4 step of it, and the plant as a hybrid system whose
friction and wall modes switch at events located inside the step."""

from __future__ import annotations

import math


# ---------------------------------------------------------------------------------------------
# Block I: true plant
# ---------------------------------------------------------------------------------------------
def sign(x: float) -> float:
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
        gamma_coul = plant["gamma_c"] * sign(omega_m)
    else:
        gamma_coul = sign(V) * min(K * abs(V), plant["gamma_c"])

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
                # bisection where regula falsi would stall: g(a) == 0 exactly (a step that
                # lands on the event) made every later c equal a, and the event moved to b
                secant = gb != ga and ga != 0.0
                c = (a * gb - b * ga) / (gb - ga) if secant else 0.5 * (a + b)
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
