"""The measurement model of a trace and what the fit weighs each sample by.

Sensors: a 4,000-count motor encoder behind the 50:1 gear reads theta_l in steps of
2 pi / 200,000 rad; the strain gauge reads Gamma_l
with Gaussian noise of 0.01 N m. The command u is logged exactly.

While the motor sticks, the encoder reads one count for many samples: those residuals are
one quantisation error repeated, not independent noise. A run of n equal readings
therefore counts as one measurement in the fit (each of its samples weighted 1/n:
``run_weights``); otherwise the fit would bend the parameters to place the model's rest
positions on the quantised ones, and its intervals would count each stuck sample as new
information.
"""

from __future__ import annotations

import math

import numpy as np

ENCODER_QUANTUM = 2.0 * math.pi / 200_000.0  # rad at the load
TORQUE_NOISE = 0.01  # N m, one standard deviation
# The command is logged exactly; the fit weighs its residual as noise of this level (V): a
# model of the loop reproduces u to rounding at the true parameters, so a residual RMS is
# no noise estimate for u.
COMMAND_FLOOR = 1e-3

CHANNELS = {"closed": ("theta_l", "gamma_l", "u"), "open": ("theta_l", "gamma_l")}


def measure(theta_l, gamma_l, *, rng: np.random.Generator, quantum=ENCODER_QUANTUM,
            torque_noise=TORQUE_NOISE):  # fmt: skip
    """What the sensors read of the true ``theta_l`` and ``gamma_l`` (``quantum`` 0: an
    exact encoder; ``torque_noise`` 0: an exact gauge)."""
    theta_l = np.asarray(theta_l, float)
    gamma_l = np.asarray(gamma_l, float)
    read_angle = quantum * np.round(theta_l / quantum) if quantum > 0 else theta_l.copy()
    read_torque = gamma_l + torque_noise * rng.standard_normal(gamma_l.shape)
    return read_angle, read_torque


def run_weights(theta_l) -> np.ndarray:
    """1 / n for each sample of a run of n equal consecutive readings (1 where it moves)."""
    y = np.asarray(theta_l)
    starts = np.r_[0, np.flatnonzero(np.diff(y) != 0) + 1]
    lengths = np.diff(np.r_[starts, len(y)])
    return np.repeat(1.0 / lengths, lengths)


def noise_guess(channel: str, values) -> float:
    """The noise level of a channel read off the data alone, before any fit: the encoder's
    step / sqrt(12) (the smallest change between readings), the gauge's from its second
    differences (robustly: 1.4826 MAD / sqrt(6); the signal adds little at 1 kHz), the
    command's ``COMMAND_FLOOR``."""
    y = np.asarray(values, float)
    if channel == "u":
        return COMMAND_FLOOR
    if channel == "theta_l":
        steps = np.abs(np.diff(y))
        steps = steps[steps > 0]
        if steps.size == 0:
            return ENCODER_QUANTUM / math.sqrt(12.0)
        # the smallest step, robust to the float rounding of a CSV: the 1 % quantile
        return float(np.quantile(steps, 0.01)) / math.sqrt(12.0)
    second = np.diff(y, 2)
    mad = np.median(np.abs(second - np.median(second)))
    return max(float(1.4826 * mad / math.sqrt(6.0)), 1e-12)
