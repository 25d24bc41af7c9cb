"""Block I against independent truths: the exact solution of the linear plant (matrix
exponential), RK4's order 4, the stick branch of the Coulomb friction, and the wall."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import scipy.linalg

import flexjax as fj
from flexjax._plant.plant import PlantState, plant_rhs, rk4_step

REST = PlantState(*(jnp.zeros(()) for _ in range(4)))
NO_WALL = fj.Environment(k_e=0.0, v_e=0.0)  # F_e = 0 whatever the tip does


@jax.jit
def final_state(plant, env, state, voltage, dt, n_steps):
    """n_steps RK4 steps at a held voltage (trip count traced: one compile for every n)."""

    def body(_, x):
        return rk4_step(plant, env, x, voltage, dt, 1e-6)

    return jnp.stack(jax.lax.fori_loop(0, n_steps, body, state))


@functools.partial(jax.jit, static_argnames="n_steps")
def trajectory(plant, env, state, voltage, dt, n_steps=2000):
    """The states after each of n_steps RK4 steps, shape (n_steps, 4)."""

    def body(x, _):
        x = rk4_step(plant, env, x, voltage, dt, 1e-6)
        return x, jnp.stack(x)

    return jax.lax.scan(body, state, None, length=n_steps)[1]


def linear_exact(plant: fj.Plant, voltage: float, t: float) -> np.ndarray:
    """Exact state at t from rest of the friction-free linear plant (K3 = g = alpha = 0,
    Gamma_c = 0, no wall), written from (4), (6) and (7), via expm of the augmented system."""
    J, v, n, K, m, l, K1 = (float(getattr(plant, f)) for f in ("J", "v", "n", "K", "m", "l", "K1"))
    c_d = 2.0 * float(plant.xi) * l * np.sqrt(m * K1)
    Jm, Jt = J * n**2, m * l**2
    # x = (theta_l, theta_l', theta_t, theta_t', 1)
    A = np.zeros((5, 5))
    A[0, 1] = 1.0
    A[1] = [-K1 / Jm, -v * n**2 / Jm, K1 / Jm, 0.0, K * n * voltage / Jm]
    A[2, 3] = 1.0
    A[3] = [K1 / Jt, 0.0, -K1 / Jt, -c_d / Jt, 0.0]
    x0 = np.r_[0.0, 0.0, 0.0, 0.0, 1.0]
    return (scipy.linalg.expm(A * t) @ x0)[:4]


LINEAR = fj.Plant(gamma_c=0.0, K3=0.0, g=0.0, alpha=0.0)
# smooth but nonlinear: a cubic spring that matters (K3 delta^2 reaches 0.46 K1 in the test
# below), gravity and the cos(alpha delta) damping factor
NONLINEAR = fj.Plant(gamma_c=0.0, K3=20.0, g=9.8, alpha=30.0)


def fitted_order(dts, errors) -> float:
    return float(np.polyfit(np.log(dts), np.log(errors), 1)[0])


def test_linear_plant_matches_matrix_exponential_at_order_four():
    """Global error at t = 0.5 s vs the exact solution, h = 1/50 .. 1/400 s.

    The fastest mode is the link mode, |lambda| ~ 26 rad/s, so |lambda| h <= 0.52 is inside
    RK4's asymptotic range and the error is C h^4 (1 + O(h)). The fitted slope over a factor
    8 in h is measured at 4.05 (successive error ratios 17.0, 16.8, 16.5); [3.8, 4.2] excludes
    order 3 and 5. The finest error (1.3e-6 rad of a 4 rad state, 3e-7 relative, bounded at
    1e-6) stays 1e9 above roundoff, so roundoff cannot bend the fit; and since the errors go to
    zero, the plant is the ODE written here from (4)-(7), not merely some order-4 solution."""
    t_end, voltage = 0.5, 1.0
    exact = linear_exact(LINEAR, voltage, t_end)
    dts, errors = [], []
    for n in (25, 50, 100, 200):
        dt = t_end / n
        state = np.asarray(final_state(LINEAR, NO_WALL, REST, voltage, dt, n))
        errors.append(np.max(np.abs(state - exact)))
        dts.append(dt)
    assert np.all(np.abs(exact) < 10) and np.max(np.abs(exact)) > 0.1  # it really moved
    order = fitted_order(dts, errors)
    assert 3.8 <= order <= 4.2, (order, errors)
    assert errors[-1] < 1e-6 * np.max(np.abs(exact)), errors


def test_nonlinear_plant_is_order_four_against_a_fine_step():
    """Same on a smooth nonlinear plant (cubic spring, gravity, alpha != 0), h = 1/100 ..
    1/800 s: the reference is RK4 itself at h/16 of the finest step, whose own error is
    16^4 ~ 6.5e4 times smaller, so it does not bias the slope. Measured error ratios 17.2,
    16.7, 16.4 (the O(h^5) term is still visible at h = 1/100: with the stiffened spring
    the asymptotic range starts later than for the linear plant); band as above."""
    t_end, voltage = 0.5, 2.0
    reference = np.asarray(final_state(NONLINEAR, NO_WALL, REST, voltage, t_end / 12800, 12800))
    dts, errors = [], []
    for n in (50, 100, 200, 400):
        state = np.asarray(final_state(NONLINEAR, NO_WALL, REST, voltage, t_end / n, n))
        errors.append(np.max(np.abs(state - reference)))
        dts.append(t_end / n)
    order = fitted_order(dts, errors)
    assert 3.8 <= order <= 4.2, (order, errors)
    # the nonlinear terms are not negligible: the linear plant ends far from this one
    linear = np.asarray(final_state(LINEAR, NO_WALL, REST, voltage, t_end / 400, 400))
    assert np.max(np.abs(linear - reference)) > 1e4 * errors[-1]


BELOW_BREAKAWAY = [2.0**-4, -(2.0**-4), 0.05, -0.07]  # |K V| < Gamma_c = 0.015 N m


def test_stick_branch_is_an_exact_equilibrium_op_by_op():
    """|K V| < Gamma_c with zero deflection: the stuck friction (5) equals K V, so the net
    motor torque of (4) is zero and the state at rest is an equilibrium. Evaluated op by op
    (eager, each product rounded once), the right-hand side is exactly zero: for V = 2^-4
    (K n) V and n (K V) are the same double (a power of two scales exactly) and for the
    other two voltages the roundings happen to agree as well."""
    plant = fj.Plant()  # Gamma_c = 0.015 N m, K = 0.21 N m/V: breakaway at 0.0714 V
    for voltage in BELOW_BREAKAWAY:
        assert abs(float(plant.K) * voltage) < float(plant.gamma_c)
        rhs = plant_rhs(plant, NO_WALL, REST, jnp.asarray(voltage), 1e-6)
        np.testing.assert_array_equal(np.stack(rhs), 0.0)


def test_stick_branch_holds_the_motor_exactly_still_when_compiled():
    """The same through the jitted RK4 loop: 2 s at rest, exactly."""
    for voltage in BELOW_BREAKAWAY:
        traj = np.asarray(trajectory(fj.Plant(), NO_WALL, REST, voltage, 1e-3))
        np.testing.assert_array_equal(traj, 0.0)


def test_stick_branch_drift_is_roundoff_only():
    """Below breakaway the compiled creep is roundoff: after 2 s the load angle is below
    1e-12 rad (measured 4e-17; a genuine torque imbalance of even 1e-9 N m would give
    0.5 * 1e-9 / (J n^2) * (2 s)^2 ~ 1e-8 rad), and the motor is never seen as moving."""
    plant = fj.Plant()
    for voltage in BELOW_BREAKAWAY:
        traj = np.asarray(trajectory(plant, NO_WALL, REST, voltage, 1e-3))
        assert np.max(np.abs(traj[:, 0])) < 1e-12, voltage
        assert np.max(np.abs(plant.n * traj[:, 1])) < 1e-6  # below the stick threshold


def test_above_breakaway_the_motor_moves_with_the_right_acceleration():
    """|K V| > Gamma_c: the stuck friction saturates at Gamma_c, so from rest
    theta_l'' = n (K V - Gamma_c) / (J n^2) (closed form, (4)-(5)), and the motor turns the
    way V pushes it. Odd symmetry: every operation is odd in (V, state), and negation is
    exact, so V -> -V mirrors the trajectory bit for bit."""
    plant = fj.Plant()
    voltage = 0.1
    accel = plant_rhs(plant, NO_WALL, REST, voltage, 1e-6)
    want = (plant.K * voltage - plant.gamma_c) / (plant.J * plant.n)
    np.testing.assert_allclose(float(accel.theta_l_rate), float(want), rtol=1e-14)
    assert float(accel.theta_t_rate) == 0.0  # no deflection yet: no coupling torque
    up = np.asarray(trajectory(plant, NO_WALL, REST, voltage, 1e-3))
    down = np.asarray(trajectory(plant, NO_WALL, REST, -voltage, 1e-3))
    assert np.all(up[1:, 0] > 0) and up[-1, 0] > 1e-3
    np.testing.assert_array_equal(down, -up)


PD_SERIES = fj.Config(surface="pd")  # shared with test_controller.py (one compile)


def test_no_contact_force_before_the_wall():
    """Full closed loop: F_e is exactly 0 at every sample with theta_t < theta_c (the
    where-branch of (10), not a small number), and nonzero at every sample on or past the
    wall, which the arm reaches near 3 s (theta_c = 25 deg = theta_d(3 s))."""
    params = fj.preset("paper")
    series = fj.simulate(params, PD_SERIES, series=True).series
    theta_t, force = np.asarray(series.theta_t), np.asarray(series.F_e)
    before = theta_t < float(params.environment.theta_c)
    assert before.any() and (~before).any()
    np.testing.assert_array_equal(force[before], 0.0)
    assert np.all(force[~before] != 0.0)
    t_touch = float(np.asarray(series.t)[np.argmax(~before)])
    assert 2.5 < t_touch < 3.5, t_touch
    # force in N where the tip has pressed in: F_e ~ k_e l (theta_t - theta_c) > 1 N late on
    assert np.mean(force[-1000:]) > 10.0
