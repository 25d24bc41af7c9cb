"""Stage 2 of a fit (``fit.py``): the search ranges scanned on the closed-loop traces in
batched runs, without gradients (the closed loop's cost has cliffs where the sampled contact
detection switches a sample earlier or later, and is wavy along v_e)."""

from __future__ import annotations

import math
import time

import numpy as np

from .models import closed_batch, diverged

SCAN_WIDTH = 32  # runs per batched call of a scan
COARSE, COARSE_TOTAL = 32, 1024  # values per parameter, runs of the coarse grid
ROUNDS = 1  # rounds of fine scans (a second was seen to improve nothing in 20 seeds)
ZOOM, ZOOM_STEPS = 5, 8  # values per parameter of a zoom's grid, and its steps


def scan_cost(fit, Z, closed) -> np.ndarray:
    costs = np.zeros(len(Z))
    for log in closed:
        program = closed_batch(log.free, log.config, log.zeros)
        s = log.scale()
        for i in range(0, len(Z), SCAN_WIDTH):
            chunk = Z[i : i + SCAN_WIDTH]
            padded = np.concatenate([chunk, np.repeat(chunk[-1:], SCAN_WIDTH - len(chunk), 0)])
            out, status = (np.asarray(a) for a in program(padded, fit.base))
            fit.simulations += SCAN_WIDTH
            c = (((log.Y[None] - out) * s[None]) ** 2).sum((1, 2))[: len(chunk)]
            costs[i : i + len(chunk)] += np.where(
                diverged(status[: len(chunk)]) | ~np.isfinite(c), np.inf, c
            )
    return costs


def search(fit, closed, ranges, points: int, starts: int) -> None:
    """Stage 2, in batched runs only (no gradient: the cost has cliffs here): a coarse
    grid over every searched parameter at once (``COARSE`` values each, at most
    ``COARSE_TOTAL`` runs), then a fine scan of each (``points`` values, the others at
    the best so far), repeated while it improves; the ``starts`` best local minima of
    each scan are refined by ``zoom``."""
    if not closed or not ranges:
        return
    began = time.perf_counter()
    fit.stage = "search"
    names = [p.name for p in fit.free]
    informed = fit.informed(closed)
    searched = [names.index(n) for n in ranges if informed[names.index(n)]]
    if not searched:
        return

    def axis(i, count):
        low, high = ranges[names[i]]
        p = fit.free[i]
        if p.log:
            return np.linspace(math.log(low), math.log(high), count)
        return np.linspace(low, high, count) / p.scale

    best = (math.inf, fit.z)
    if len(searched) > 1:
        per = max(2, min(COARSE, int(COARSE_TOTAL ** (1.0 / len(searched)))))
        mesh = np.meshgrid(*(axis(i, per) for i in searched), indexing="ij")
        Z = np.repeat(fit.z[None], mesh[0].size, 0)
        for i, values in zip(searched, mesh):
            Z[:, i] = values.ravel()
        fit.note(f"grid of {', '.join(names[i] for i in searched)}, {len(Z)} runs")
        costs = scan_cost(fit, Z, closed)
        steps = np.array([np.diff(axis(i, per))[0] for i in searched])
        for k in _local_minima(costs.reshape(mesh[0].shape))[:starts]:
            best = min(best, zoom(fit, Z[k], costs[k], searched, steps, closed), key=_cost)
        fit.z = best[1]
    for _ in range(ROUNDS):
        before = best[0]
        for i in searched:
            Z = np.repeat(fit.z[None], points, 0)
            Z[:, i] = axis(i, points)
            fit.note(f"scan of {names[i]}, {points} runs")
            costs = scan_cost(fit, Z, closed)
            steps = np.array([np.diff(axis(j, points))[0] for j in searched])
            for k in _local_minima(costs)[: max(1, starts // 2)]:
                best = min(best, zoom(fit, Z[k], costs[k], searched, steps, closed), key=_cost)
            fit.z = best[1]
        if best[0] >= before * (1.0 - 1e-6):
            break
    fit.record("search", best[0], 0, began)


def zoom(fit, z, cost, searched, steps, closed):
    """(cost, z) refined on a grid of ``ZOOM`` values per searched parameter around z,
    ``steps`` wide at first, recentred on its best point and shrunk 2.5x (only moved
    where the best lies on its edge) ``ZOOM_STEPS`` times."""
    offsets = np.linspace(-1.0, 1.0, ZOOM)
    mesh = np.stack([m.ravel() for m in np.meshgrid(*([offsets] * len(searched)),
                                                    indexing="ij")], axis=1)  # fmt: skip
    half = np.asarray(steps, float)
    for _ in range(ZOOM_STEPS):
        Z = np.repeat(z[None], len(mesh), 0)
        Z[:, searched] = z[searched] + mesh * half
        Z = np.clip(Z, fit.lower, fit.upper)
        costs = scan_cost(fit, Z, closed)
        k = int(np.argmin(costs))
        if costs[k] < cost:
            z, cost = Z[k], float(costs[k])
        edge = np.abs(mesh[k]) == 1.0
        half = np.where(edge, half, half / 2.5)
    return cost, z


def _cost(pair) -> float:
    return pair[0]


def _local_minima(costs: np.ndarray) -> list[int]:
    """Flat indices of the local minima of a scan or grid (no axis neighbour lower; edges
    included), best first."""
    c = np.where(np.isfinite(costs), costs, np.inf)
    low = np.isfinite(c)
    for ax in range(c.ndim):
        pad = [(1, 1) if a == ax else (0, 0) for a in range(c.ndim)]
        padded = np.pad(c, pad, constant_values=np.inf)
        before = np.take(padded, range(0, c.shape[ax]), axis=ax)
        after = np.take(padded, range(2, c.shape[ax] + 2), axis=ax)
        low &= (c <= before) & (c <= after)
    flat = np.flatnonzero(low.ravel())
    return [int(k) for k in flat[np.argsort(c.ravel()[flat])]]
