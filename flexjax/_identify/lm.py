"""Levenberg-Marquardt on an exact Jacobian, with bounds and a bounded step.

Minimises ||r(z)||^2 where ``evaluate(z)`` returns the weighted residual r = (y - m(z)) w
and the weighted model Jacobian J = w dm/dz (forward mode through the scan). The step
solves (J^T J + lambda D) d = J^T r with D the diagonal of J^T J (Marquardt's scaling);
it is shortened to at most ``max_step`` in any coordinate (z is log x for positive
parameters: 0.5 is a factor 1.65) and projected onto the bounds. lambda shrinks 3x after an
accepted step and grows 4x after a rejected one.

A short LM of our own rather than optimistix's: the problem is small (at most ~100
unknowns with the multiple-shooting states), the Jacobian is ours already, and we need the
bounds, the bounded step and the statistics that its solver does not give.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np


class Step(NamedTuple):
    """The state after an accepted step (what ``on_step`` is given)."""

    z: np.ndarray
    cost: float
    r: np.ndarray
    J: np.ndarray
    iteration: int


class Descent(NamedTuple):
    """What ``levenberg_marquardt`` returns."""

    z: np.ndarray
    cost: float
    r: np.ndarray
    J: np.ndarray
    iterations: int
    evaluations: int
    reason: str  # "converged" (tolerance), "no decrease" (no trial step), "iterations"


def levenberg_marquardt(
    evaluate: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
    z0: np.ndarray,
    *,
    active=None,
    lower=None,
    upper=None,
    max_step=0.5,
    iterations: int = 30,
    tolerance: float = 1e-10,
    start: tuple[np.ndarray, np.ndarray] | None = None,
    on_step: Callable[[Step], None] | None = None,
) -> Descent:
    """Minimise ||r(z)||^2 over the coordinates ``active`` (indices; default all) from z0.

    ``max_step``: the largest step of each coordinate (a number, or one per coordinate;
    inf: unbounded); a longer step is shortened as a whole. ``start``: (r, J) at z0 when
    already known. A trial point whose residual is not finite
    (a diverged run) is rejected like one that does not decrease the cost. Stops when the
    relative decrease of an accepted step is below ``tolerance``, after ``iterations``
    accepted steps, or when 12 trials in a row fail.
    """
    z = np.array(z0, dtype=float)
    n = len(z)
    active = np.arange(n) if active is None else np.asarray(active, dtype=int)
    lower = np.full(n, -np.inf) if lower is None else np.asarray(lower, float)
    upper = np.full(n, np.inf) if upper is None else np.asarray(upper, float)
    r, J = evaluate(z) if start is None else start
    evaluations = 1 if start is None else 0
    cost = float(r @ r) if np.all(np.isfinite(r)) else np.inf
    limit = np.broadcast_to(np.asarray(max_step, float), (n,))[active]
    lam = 1e-3
    reason = "iterations"
    for it in range(1, iterations + 1):
        Ja = J[:, active]
        g = Ja.T @ r
        H = Ja.T @ Ja
        diag = np.diag(H).copy()
        diag = np.maximum(diag, 1e-12 * max(float(diag.max(initial=0.0)), 1e-300))
        accepted = False
        for _ in range(12):
            try:
                d = np.linalg.solve(H + lam * np.diag(diag), g)
            except np.linalg.LinAlgError:
                lam *= 4.0
                continue
            over = float(np.max(np.abs(d) / limit)) if d.size else 0.0
            if over > 1.0:
                d /= over
            trial = z.copy()
            trial[active] = np.clip(z[active] + d, lower[active], upper[active])
            if np.array_equal(trial, z):
                break
            rt, Jt = evaluate(trial)
            evaluations += 1
            ct = float(rt @ rt) if np.all(np.isfinite(rt)) else np.inf
            if ct < cost:
                decrease = (cost - ct) / cost if np.isfinite(cost) else 1.0
                z, r, J, cost = trial, rt, Jt, ct
                lam = max(lam / 3.0, 1e-12)
                accepted = True
                break
            lam *= 4.0
        if not accepted:  # no step of 12 lambdas decreases the cost: a minimum
            reason = "no decrease"
            break
        if on_step is not None:
            on_step(Step(z, cost, r, J, it))
        if decrease < tolerance:
            reason = "converged"
            break
    return Descent(z, cost, r, J, it, evaluations, reason)
