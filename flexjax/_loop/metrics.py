"""Performance criteria of section 5 (eqs. (49), (50)) and run diagnostics.

Beside J's criteria, a chattering measure the paper argues qualitatively (Sec. 6.5: sat()
and the observer remove chattering) and J does not see: the total variation of the control
voltage per second, ``chatter_V_per_s = sum_k |u_k - u_(k-1)| / t_f`` (V/s). A smooth
command moving once from 0 to V and back adds 2|V|; a command switching between 4.1 and 5 V
every sample adds 0.9 V per millisecond (900 V/s).

Accumulated sample by sample inside the scan, so no time series has to be kept.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

OK, SATURATED, DIVERGED = 0, 1, 2
STATUS_NAMES = {OK: "ok", SATURATED: "saturated", DIVERGED: "diverged"}


def status_name(code) -> str:
    """'ok', 'saturated' or 'diverged' for a status code."""
    return STATUS_NAMES[int(code)]


class MetricSums(NamedTuple):
    """Running sums of the section-5 criteria."""

    position_sq: jnp.ndarray  # sum (theta_d - theta_t)^2 in deg^2, t_k <= t_c
    force_sq: jnp.ndarray  # sum (F_d - F_e)^2, t_k >= t_p
    voltage_sq: jnp.ndarray  # sum u^2
    steady_force: jnp.ndarray  # sum F_e, t_k >= t_steady
    first_contact: jnp.ndarray  # first sample index in contact mode, -1 if none
    u_max: jnp.ndarray  # max |u|
    n_saturated: jnp.ndarray  # samples with |u| > V_sat
    u_variation: jnp.ndarray  # sum |u_k - u_(k-1)|, k >= 1 (total variation of u)
    u_previous: jnp.ndarray  # u of the last sample added


class Metrics(NamedTuple):
    """Section-5 metrics and diagnostics of one run (or a batch, leading axis)."""

    e_p_deg: jnp.ndarray  # sqrt(sum_{t<=t_c} (theta_d - theta_t)^2 T / t_f), deg
    e_f_N: jnp.ndarray  # sqrt(sum_{t>=t_p} (F_d - F_e)^2 T / t_f), N
    rmse: jnp.ndarray  # e_p + e_f (49), deg + N as in the paper
    rmsv_V: jnp.ndarray  # sqrt(sum u^2 T / t_f) (50), V
    t_contact_s: jnp.ndarray  # first contact-detection time, s (NaN: never)
    f_steady_N: jnp.ndarray  # mean true F_e over t >= t_steady, N
    u_max_V: jnp.ndarray  # max |u|, V
    n_saturated: jnp.ndarray  # number of samples with |u| > V_sat
    status: jnp.ndarray  # 0 ok, 1 saturated, 2 diverged
    chatter_V_per_s: jnp.ndarray  # total variation of u per second, sum |u_k - u_(k-1)| / t_f


def init_sums(dtype) -> MetricSums:
    """The sums before the first sample (no contact yet: first_contact = -1)."""
    zero = jnp.zeros((), dtype)
    return MetricSums(
        position_sq=zero,
        force_sq=zero,
        voltage_sq=zero,
        steady_force=zero,
        first_contact=jnp.array(-1, jnp.int32),
        u_max=zero,
        n_saturated=jnp.array(0, jnp.int32),
        u_variation=zero,
        u_previous=zero,
    )


def accumulate(
    sums: MetricSums,
    *,
    active,
    k,
    windows,
    position_error_deg,
    force_error,
    u,
    force,
    contact,
    v_sat,
) -> MetricSums:
    """Add sample k (if ``active``); ``windows`` = (last index of e_p, first of e_f, first of
    the steady window)."""
    k_c, k_p, k_s = windows
    zero = jnp.zeros_like(u)
    in_contact = contact > 0.5
    first = (sums.first_contact < 0) & in_contact
    new = MetricSums(
        position_sq=sums.position_sq + jnp.where(k <= k_c, position_error_deg**2, zero),
        force_sq=sums.force_sq + jnp.where(k >= k_p, force_error**2, zero),
        voltage_sq=sums.voltage_sq + u**2,
        steady_force=sums.steady_force + jnp.where(k >= k_s, force, zero),
        first_contact=jnp.where(first, k.astype(jnp.int32), sums.first_contact),
        u_max=jnp.maximum(sums.u_max, jnp.abs(u)),
        n_saturated=sums.n_saturated + (jnp.abs(u) > v_sat).astype(jnp.int32),
        u_variation=sums.u_variation + jnp.where(k >= 1, jnp.abs(u - sums.u_previous), zero),
        u_previous=u,
    )
    return jax.tree.map(lambda a, b: jnp.where(active, a, b), new, sums)


def finalize(sums: MetricSums, dt, horizon, n_steady, diverged) -> Metrics:
    """Metrics from the running sums."""
    scale = dt / horizon
    e_p = jnp.sqrt(sums.position_sq * scale)
    e_f = jnp.sqrt(sums.force_sq * scale)
    t_contact = jnp.where(sums.first_contact >= 0, sums.first_contact * dt, jnp.nan).astype(
        e_p.dtype
    )
    status = jnp.where(diverged, DIVERGED, jnp.where(sums.n_saturated > 0, SATURATED, OK))
    return Metrics(
        e_p_deg=e_p,
        e_f_N=e_f,
        rmse=e_p + e_f,
        rmsv_V=jnp.sqrt(sums.voltage_sq * scale),
        t_contact_s=t_contact,
        f_steady_N=sums.steady_force / n_steady,
        u_max_V=sums.u_max,
        n_saturated=sums.n_saturated,
        status=status.astype(jnp.int32),
        chatter_V_per_s=sums.u_variation / horizon,
    )
