"""Desired trajectory of free motion, eq. (51): degrees in the paper, radians out."""

from __future__ import annotations

import jax.numpy as jnp

DEG = jnp.pi / 180.0


def desired_trajectory(t):
    """theta_d, theta_d', theta_d'' (rad, rad/s, rad/s^2) of (51) at times ``t`` (s).

    (51): 5t^2 on [0,1), 10t-5 on [1,3), 10(4t - t^2/2) - 50 on [3,4), 30 after (deg).
    """
    t = jnp.asarray(t)
    seg1 = t < 1.0
    seg2 = (t >= 1.0) & (t < 3.0)
    seg3 = (t >= 3.0) & (t < 4.0)
    angle = jnp.where(
        seg1,
        5.0 * t**2,
        jnp.where(seg2, 10.0 * t - 5.0, jnp.where(seg3, 40.0 * t - 5.0 * t**2 - 50.0, 30.0)),
    )
    rate = jnp.where(seg1, 10.0 * t, jnp.where(seg2, 10.0, jnp.where(seg3, 40.0 - 10.0 * t, 0.0)))
    accel = jnp.where(seg1, 10.0, jnp.where(seg2, 0.0, jnp.where(seg3, -10.0, 0.0)))
    return angle * DEG, rate * DEG, accel * DEG
