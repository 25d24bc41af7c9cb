"""Several starts for the quasi-Newton search on nominal PD^mu (``experiments.tune.multistart``).

The tuning study's d = 6 runs end near J = 1.4802 in most seeds, where better pockets exist
(J = 1.4718 by random search's seed 3, 1.4704 here). Each variant spends the study's budget
(1,024 simulations, the gradient at its measured price) as: ``explore`` points drawn at once
(one population call; z uniform in [-spread, spread]^6, Table II's z among them, or
``z0 + spread N(0, I)``), then the quasi-Newton search (the study's settings) from the best
``starts`` of them, the rest of the budget shared equally; ``rounds`` > 1 keeps the better half
of the starts after each round (successive halving). Seeds 0-4; the best J of each seed's run
(the tuning J: SOE memory, equal to the direct GL sums to ~1e-11).

Also the pocket's width: J along each coordinate of the best point found, z moved by
-1 ... +1. Writes ``--json`` (default docs/data/multistart.json) and prints a table.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

import flexjax as fj
import tuning as tu

from .. import options
from ..cli import Parser, run_script
from ..common import enable_x64

ROOT = Path(__file__).resolve().parents[2]
# (name, explore, distribution, spread, starts, rounds)
VARIANTS = (
    ("quasi-newton alone", 0, "uniform", 0.0, 1, 1),
    ("explore 128 uniform +-3, best start", 128, "uniform", 3.0, 1, 1),
    ("explore 128 uniform +-5, best start", 128, "uniform", 5.0, 1, 1),
    ("explore 256 uniform +-6, 4 starts", 256, "uniform", 6.0, 4, 1),
    ("explore 64 around z0 (1.5), 4 starts, halving", 64, "normal", 1.5, 4, 3),
    ("explore 128 uniform +-2, 8 starts, halving", 128, "uniform", 2.0, 8, 4),
)
SEEDS = range(5)
BUDGET = 1024


def _values(objective, Z) -> np.ndarray:
    return np.asarray(objective.population(np.asarray(Z))[0], float)


def run_variant(prob, variant, seed: int) -> dict:
    _, explore, distribution, spread, starts, rounds = variant
    start = time.perf_counter()
    z0 = prob.z0
    if explore:
        rng = np.random.default_rng(1000 + seed)
        shape = (explore, z0.size)
        if distribution == "uniform":
            Z = rng.uniform(-spread, spread, shape)
        else:
            Z = z0 + spread * rng.standard_normal(shape)
        Z[0] = z0
        chunks = [_values(prob.objective, Z[i : i + 64]) for i in range(0, explore, 64)]
        values = np.concatenate(chunks)
        field = [Z[i] for i in np.argsort(values)[:starts]]
    else:
        field = [z0]
    per_round = (BUDGET - explore) // rounds
    best = (np.inf, z0)
    for r in range(rounds):
        ends = []
        for i, z in enumerate(field):
            method = tu.GuidedSearch(seed=seed + 100 * (10 * r + i), memory=tu.QUASI_NEWTON_MEMORY)
            result = tu.search(prob.objective, z, per_round // len(field), method, progress=False)
            ends.append((result.history[-1]["best_J"], result.z))
        ends.sort(key=lambda e: e[0])
        best = min(best, ends[0], key=lambda e: e[0])
        field = [z for _, z in ends[: max(1, len(ends) // 2)]]
    return {
        "seed": seed,
        "J": float(best[0]),
        "wall_s": time.perf_counter() - start,
        "gains": prob.space.values_float(best[1]),
    }


def pocket_width(prob, gains: dict) -> dict:
    """J along each coordinate through ``gains``, z moved by -1, -0.5, 0, 0.5, 1."""
    z = prob.space.from_values(gains)
    moves = np.linspace(-1.0, 1.0, 5)
    out = {}
    for i, name in enumerate(prob.space.names):
        Z = np.repeat(z[None], moves.size, axis=0)
        Z[:, i] += moves
        out[name] = [float(v) for v in _values(prob.objective, Z)]
    return {"z_moves": moves.tolist(), "J": out}


def main(argv=None) -> int:
    parser = Parser(prog="python -m " + __spec__.name, description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, default=ROOT / "docs/data/multistart.json")
    args = parser.parse_args(argv)
    options.check_outputs({"--json": args.json})  # before the run, not after it
    enable_x64()
    prob, price = tu.priced_problem(tu.problem("nominal_pd_mu"))
    tu.search(prob.objective, prob.z0, 64, tu.GuidedSearch(memory=10), progress=False)  # compile
    random = []
    for seed in SEEDS:
        t = time.perf_counter()
        res = tu.search(prob.objective, prob.z0, BUDGET, tu.RandomSearch(seed=seed), progress=False)
        random.append({"seed": seed, "J": float(res.history[-1]["best_J"]),
                       "wall_s": time.perf_counter() - t})  # fmt: skip
    rows = [{"variant": "random search", "runs": random}]
    for variant in VARIANTS:
        runs = [run_variant(prob, variant, seed) for seed in SEEDS]
        rows.append({"variant": variant[0], "runs": runs})
    for row in rows:
        J = [r["J"] for r in row["runs"]]
        row["median_J"] = float(np.median(J))
        row["runs_below_1.4760"] = int(sum(j <= 1.4760 for j in J))
        row["median_wall_s"] = float(np.median([r["wall_s"] for r in row["runs"]]))
        hits = row["runs_below_1.4760"]
        print(f"{row['variant']:48s} median J {row['median_J']:.5f}  min {min(J):.5f}  "
              f"<= 1.4760: {hits}/5  wall {row['median_wall_s']:.1f} s")  # fmt: skip
    best_run = min((r for row in rows[1:] for r in row["runs"]), key=lambda r: r["J"])
    width = pocket_width(prob, best_run["gains"])
    for name, J in width["J"].items():
        print(f"  best point, {name:5s} z {width['z_moves']}: " + " ".join(f"{j:.4f}" for j in J))
    fj.write_json_atomic(args.json, {
        "command": "python -m experiments.tune.multistart", "budget": BUDGET,
        "gradient_price": price, "variants": rows, "best": best_run, "pocket": width,
    })  # fmt: skip
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(run_script(main, "python -m " + __spec__.name))
