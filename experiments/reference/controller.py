"""The controller's own pieces of the NumPy reference: the desired trajectory (51) and the
Grünwald–Letnikov operators of the fractional surfaces."""

from __future__ import annotations

import math

import numpy as np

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
# Grünwald–Letnikov
# ---------------------------------------------------------------------------------------------
def gl_weights(alpha: float, n: int) -> np.ndarray:
    """GL weights w_0 = 1, w_j = w_{j-1} (1 − (α+1)/j), j = 0..n-1."""
    w = np.empty(n, dtype=np.float64)
    w[0] = 1.0
    for j in range(1, n):
        w[j] = w[j - 1] * (1.0 - (alpha + 1.0) / j)
    return w


class GL:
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
