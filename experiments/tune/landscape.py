"""The tuning landscape, seen: ``flexjax landscape [--study PATH] [--points N]``.

J of nominal PD^mu along straight segments in the tuner's coordinates z (``tuning.Space``:
each gain a sigmoid of one coordinate, in log scale where the box is), t in [0, 1], N points
(default 2,001):

- from Adam's optimum to the best run of each derivative-free method of a tuning study
  (``--study``, default docs/data/tune_study.json, problem ``nominal_pd_mu``);
- through Table II along a seeded random unit direction, t in [-1, 1] of it.

At every point, under the converged hybrid plant and the paper integration: J (full-memory
SOE sums), the regulated phase's friction (t >= 5 s: stuck fraction, friction-mode changes,
mean V; ``tuning.friction_regime``), the chattering measure, and under the hybrid plant the
exact directional derivative dJ/dt (``jax.jvp`` through the scan: the events' time
sensitivities included) beside the central difference of J on the grid (step 1 / (N - 1)).

Writes ``--out`` (default results/tune_landscape): ``landscape.npz`` (every array),
``landscape.json`` (per segment: the end points' gains and J, and what the curve does: how
many grid cells J jumps in, where the exact derivative and the difference disagree) and
``landscape.png``.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

from .. import options
from ..common import RESULTS_DIR, enable_x64

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_STUDY = ROOT / "docs" / "data" / "tune_study.json"
PROBLEM = "nominal_pd_mu"
DERIVATIVE_FREE = ("random", "cma-es")
REGULATED_FROM_S = 5.0
CHUNK = 256  # points per compiled call
MAX_POINTS = 100_000  # per segment: 8 segment-integrations x 100,000 simulations is hours


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--study", default=str(DEFAULT_STUDY), metavar="PATH",
        help="tuning study whose nominal_pd_mu optima end the segments "
        "(default docs/data/tune_study.json)",
    )  # fmt: skip
    parser.add_argument(
        "--points", type=options.count(3, MAX_POINTS), default=2001,
        help=f"points per segment, 3-{MAX_POINTS:,} (default 2001; each point is a simulation "
        "per integration)",
    )  # fmt: skip
    parser.add_argument(
        "--seed", type=options.count(0), default=0, help="seed of the random direction (0)"
    )
    parser.add_argument(
        "--out", default=str(RESULTS_DIR / "tune_landscape"), metavar="DIR",
        help="output folder (default results/tune_landscape)",
    )  # fmt: skip


def check_study(study: dict, path: Path) -> None:
    """``ValueError`` naming the file, the method, the run and the field unless every run
    the segments read (adam's and the derivative-free methods') has a finite J and a real
    value for each of the space's gains: before any work."""
    import tuning as tu

    names = tu.Space.create().names
    methods = study["problems"][PROBLEM]["methods"]
    for method in ("adam", *DERIVATIVE_FREE):
        runs = methods.get(method, {}).get("runs", []) if isinstance(methods, dict) else []
        if not isinstance(runs, list):
            runs = [None]
        for i, run in enumerate(runs):
            where = f"--study {path}: {PROBLEM} {method} run {i}"
            if not isinstance(run, dict):
                raise ValueError(f"{where} is not an object; allowed: a tune-study run")
            J = run.get("J")
            if not (isinstance(J, (int, float)) and not isinstance(J, bool) and math.isfinite(J)):
                raise ValueError(f"{where}: J = {J!r}; allowed: a finite number")
            gains = run.get("gains")
            if not isinstance(gains, dict):
                raise ValueError(f"{where}: no 'gains' object; allowed: a tune-study run")
            for name in names:
                value = gains.get(name)
                if isinstance(value, bool) or not isinstance(value, (int, float)):
                    raise ValueError(f"{where}: gains.{name} = {value!r}; allowed: a real number")


def _best(study: dict, method: str) -> dict:
    runs = study["problems"][PROBLEM]["methods"][method]["runs"]
    return min(runs, key=lambda r: r["J"])


def segments(study: dict, space, seed: int) -> list[dict]:
    """The segments: name, z at t = 0, direction (z(t) = z0 + t direction), t range."""
    methods = study["problems"][PROBLEM]["methods"]
    adam = space.from_values(_best(study, "adam")["gains"])
    out = []
    for method in DERIVATIVE_FREE:
        if method in methods and methods[method]["runs"]:
            end = space.from_values(_best(study, method)["gains"])
            out.append(dict(name=f"adam to {method}", z0=adam, direction=end - adam, t=(0, 1)))
    import flexjax as fj

    z2 = space.from_params(fj.preset("paper"))
    rng = np.random.default_rng(seed)
    direction = rng.standard_normal(space.dim)
    direction /= np.linalg.norm(direction)
    out.append(dict(name="random through Table II", z0=z2, direction=direction, t=(-1, 1)))
    return out


def _point_function(space, config):
    """z, direction -> J, regime statistics, chatter and (hybrid) dJ/dt, for one point."""
    import jax
    import jax.numpy as jnp

    import flexjax as fj

    base = fj.preset("paper")
    first = int(round(REGULATED_FROM_S / config.dt))

    def cost(z):
        result = fj.simulate(space.apply(z, base), config, series=True)
        m = result.metrics
        return m.rmse + m.rmsv_V, (m, result.series)

    def point(z, direction):
        if config.integration == "hybrid":
            J, dJ, (m, series) = jax.jvp(cost, (z,), (direction,), has_aux=True)
        else:
            J, (m, series) = cost(z)
            dJ = jnp.nan
        mode = series.friction[first:]
        V = series.V[first:]
        return dict(
            J=J,
            dJ_dt=dJ,
            stuck_fraction=jnp.mean((mode == 0).astype(J.dtype)),
            mode_changes=jnp.sum(mode[1:] != mode[:-1]),
            V_mean=jnp.mean(V.astype(J.dtype)),
            chatter_V_per_s=m.chatter_V_per_s,
            status=m.status,
        )

    return jax.jit(jax.vmap(point, in_axes=(0, None)))


def along(segment: dict, points: int, space, config, fn=None) -> dict:
    """Every quantity at the segment's ``points`` points (arrays), in chunks of CHUNK."""
    t = np.linspace(*segment["t"], points)
    Z = segment["z0"][None] + t[:, None] * segment["direction"][None]
    fn = fn or _point_function(space, config)
    parts = []
    for start in range(0, points, CHUNK):
        chunk = Z[start : start + CHUNK]
        pad = CHUNK - len(chunk)
        padded = np.concatenate([chunk, np.repeat(chunk[-1:], pad, axis=0)]) if pad else chunk
        out = fn(padded, segment["direction"])
        parts.append({k: np.asarray(v)[: len(chunk)] for k, v in out.items()})
    return {"t": t, **{k: np.concatenate([p[k] for p in parts]) for k in parts[0]}}


def describe(curve: dict) -> dict:
    """What the curve does. ``jumps``: grid cells where J changes by more than 20x the median
    cell's change (a jump, not a slope); ``agree``: share of interior points where the exact
    dJ/dt and the central difference agree within 10 % of their scale; ``minima``: interior
    local minima of J on the grid."""
    t, J = curve["t"], curve["J"]
    dt = t[1] - t[0]
    cells = np.abs(np.diff(J))
    typical = np.median(cells) + 1e-15
    out = {
        "J_start": float(J[0]),
        "J_end": float(J[-1]),
        "J_min": float(J.min()),
        "t_min": float(t[np.argmin(J)]),
        "J_max": float(J.max()),
        "jumps": int(np.count_nonzero(cells > 20 * typical)),
        "largest_cell_change": float(cells.max()),
        "minima": int(np.count_nonzero((J[1:-1] < J[:-2]) & (J[1:-1] < J[2:]))),
        "stuck_fraction_range": [
            float(curve["stuck_fraction"].min()),
            float(curve["stuck_fraction"].max()),
        ],  # fmt: skip
    }
    if np.all(np.isfinite(curve["dJ_dt"])):
        fd = (J[2:] - J[:-2]) / (2 * dt)
        exact = curve["dJ_dt"][1:-1]
        scale = np.maximum(np.abs(fd), np.abs(exact)) + 1e-3 * np.median(np.abs(exact))
        out["agree"] = float(np.mean(np.abs(fd - exact) <= 0.1 * scale))
        out["dJ_dt_start"] = float(curve["dJ_dt"][0])
    return out


def plot(curves: dict, names: list, out: Path) -> Path:
    import matplotlib.pyplot as plt

    from ..style import STYLE, save_figure

    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(3, len(names), figsize=(4.2 * len(names), 7.2), sharex="col")
        axes = np.atleast_2d(axes).reshape(3, len(names))
        for col, name in enumerate(names):
            hyb, pap = curves[name]["hybrid"], curves[name]["paper"]
            ax = axes[0, col]
            ax.plot(pap["t"], pap["J"], color="#999999", lw=0.8, label="paper integration")
            ax.plot(hyb["t"], hyb["J"], color="#0072B2", lw=1.0, label="converged plant")
            ax.set(title=name, ylabel="J = RMSE + RMSV")
            ax = axes[1, col]
            ax.plot(hyb["t"], hyb["stuck_fraction"], color="#D55E00", lw=0.9, label="stuck share")
            ax.set(ylabel="stuck share, t >= 5 s", ylim=(-0.05, 1.05))
            twin = ax.twinx()
            twin.plot(hyb["t"], hyb["V_mean"], color="#009E73", lw=0.8)
            twin.set_ylabel("mean V, t >= 5 s", color="#009E73")
            ax = axes[2, col]
            dt = hyb["t"][1] - hyb["t"][0]
            fd = np.gradient(hyb["J"], dt)
            ax.plot(hyb["t"], fd, color="#999999", lw=0.8, label="central difference")
            ax.plot(hyb["t"], hyb["dJ_dt"], color="#CC79A7", lw=0.9, ls="--", label="exact (jvp)")
            lim = np.percentile(np.abs(hyb["dJ_dt"]), 99) * 1.5
            ax.set(xlabel="t along the segment", ylabel="dJ/dt", ylim=(-lim, lim))
        axes[0, 0].legend(fontsize=7)
        axes[2, 0].legend(fontsize=7)
        fig.tight_layout()
        return save_figure(fig, out)


def run(args: argparse.Namespace) -> int:
    path = Path(args.study)
    try:
        study = json.loads(path.read_text(encoding="utf-8"))
        study["problems"][PROBLEM]["methods"]["adam"]["runs"][0]["gains"]
    except (OSError, ValueError, KeyError, IndexError, TypeError) as exc:
        raise ValueError(
            f"--study {path}: no {PROBLEM} runs of adam to start from ({exc!r}); allowed: a "
            "flexjax tune-study file with that problem"
        ) from None
    check_study(study, path)
    out = Path(args.out)
    options.check_folder(out, ["landscape.npz", "landscape.json", "landscape.png"], what="--out")
    enable_x64()
    import flexjax as fj
    import tuning as tu

    space = tu.Space.create()
    segs = segments(study, space, args.seed)
    curves, summary, arrays = {}, {"study": str(path), "points": args.points}, {}
    start = time.perf_counter()
    for integration in ("hybrid", "paper"):
        config = fj.Config(fractional="soe", integration=integration)
        fn = _point_function(space, config)
        for seg in segs:
            curve = along(seg, args.points, space, config, fn)
            curves.setdefault(seg["name"], {})[integration] = curve
            for key, value in curve.items():
                arrays[f"{seg['name']}/{integration}/{key}"] = value
            print(
                f"[{time.perf_counter() - start:6.0f} s] {seg['name']}, {integration}: "
                f"J {curve['J'][0]:.5f} -> {curve['J'][-1]:.5f}, min {curve['J'].min():.5f}",
                flush=True,
            )
    summary["segments"] = {}
    for seg in segs:
        name = seg["name"]
        summary["segments"][name] = {
            "t": list(seg["t"]),
            "start_gains": space.values_float(seg["z0"] + seg["t"][0] * seg["direction"]),
            "end_gains": space.values_float(seg["z0"] + seg["t"][1] * seg["direction"]),
            **{k: describe(v) for k, v in curves[name].items()},
        }
    summary["wall_s"] = time.perf_counter() - start
    with fj.atomic_path(out / "landscape.npz") as tmp:
        with open(tmp, "wb") as handle:
            np.savez_compressed(handle, **arrays)
    fj.write_json_atomic(out / "landscape.json", fj.json_ready(summary))
    figure = plot(curves, [s["name"] for s in segs], out / "landscape.png")
    for name, entry in summary["segments"].items():
        h, p = entry["hybrid"], entry["paper"]
        print(
            f"{name}: converged J {h['J_start']:.5f} -> {h['J_end']:.5f} (min {h['J_min']:.5f} "
            f"at t = {h['t_min']:.3f}; {h['minima']} local minima, {h['jumps']} jumps; exact "
            f"dJ/dt agrees with the difference at {h.get('agree', math.nan):.0%} of points); "
            f"paper: {p['minima']} minima, {p['jumps']} jumps"
        )
    print(f"wrote {out / 'landscape.json'}, {out / 'landscape.npz'}, {figure}")
    return 0
