"""The recovery study of ``flexjax identify`` (docs/identification.md): over seeds, a true
arm 10-30 % from the preset and a wall anywhere in its ranges (``truth.py``), its traces
made by the independent NumPy reference, fitted from the preset with the 8 default free
parameters. Per seed and parameter: the error to truth against the reported standard
error, whether the 95 % interval holds the truth, and the held-out trace's fit.

    python -m experiments.identify.study --seeds 20 --json docs/data/identification_study.json

The JSON is rewritten after every seed; ``--resume`` keeps the seeds it already holds, so
an interrupted study loses at most its current seed.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

import flexjax as fj
from experiments import common, options

from .truth import reference_traces, true_arm

# The accuracy goals: relative error to truth (xi and v_e looser).
TOLERANCE = {"plant.xi": 0.10, "environment.v_e": 0.10}
DEFAULT_TOLERANCE = 0.02


def one_seed(seed: int) -> dict:
    truth = true_arm(seed)
    closed, opened, held_out = reference_traces(truth, seed)
    began = time.perf_counter()
    result = fj.identify([closed, opened], validate=[held_out])
    wall = time.perf_counter() - began
    rows = {}
    for e in result.estimates:
        group, field = e.name.split(".")
        true = float(getattr(getattr(truth, group), field))
        error = (e.estimate - true) / true
        rows[e.name] = dict(
            truth=true, estimate=e.estimate, std_error=e.std_error, ci95=list(e.ci95),
            relative_error=error, z_score=(e.estimate - true) / e.std_error,
            covered=bool(e.ci95[0] <= true <= e.ci95[1]),
            within_goal=bool(abs(error) <= TOLERANCE.get(e.name, DEFAULT_TOLERANCE)),
        )  # fmt: skip
    return dict(
        seed=seed, parameters=rows, wall_s=wall, iterations=result.stats["iterations"],
        simulations=result.stats["simulations"], warnings=list(result.warnings),
        fit_percent=[t.fit_percent for t in result.traces],
        validation=result.validation[0].fit_percent,
        validation_of_truth=_fit_of(truth, held_out),
    )  # fmt: skip


def _fit_of(params: fj.Params, experiment: fj.Experiment) -> dict:
    """The held-out fit of the true arm itself: the ceiling that the gauge's noise sets
    (100 (1 - |noise| / |y - mean y|) on a channel that is all signal)."""
    channels = fj.simulate_trace(params, experiment)
    return {c: fj.fit_percent(getattr(experiment.trace, c), channels[c])
            for c in ("theta_l", "gamma_l")}  # fmt: skip


def summary(seeds: list[dict]) -> dict:
    pairs = [p for s in seeds for p in s["parameters"].values()]
    accurate = [all(p["within_goal"] for p in s["parameters"].values()) for s in seeds]
    z = np.array([p["z_score"] for p in pairs])
    return dict(
        seeds=len(seeds),
        accurate_seeds=int(sum(accurate)),
        coverage=float(np.mean([p["covered"] for p in pairs])) if pairs else math.nan,
        pairs=len(pairs),
        z_score_rms=float(np.sqrt(np.mean(z**2))) if pairs else math.nan,
        validation_min={c: min(s["validation"][c] for s in seeds) for c in ("theta_l", "gamma_l")}
        if seeds else {},
        validation_95=int(sum(min(s["validation"].values()) >= 95.0 for s in seeds)),
        validation_below_truth_max=max(
            (s["validation_of_truth"][c] - s["validation"][c] for s in seeds
             if "validation_of_truth" in s for c in ("theta_l", "gamma_l")), default=math.nan,
        ),
        wall_s_median=float(np.median([s["wall_s"] for s in seeds])) if seeds else math.nan,
    )  # fmt: skip


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m experiments.identify.study")
    parser.add_argument("--seeds", type=options.count(1, 1000), default=20)
    parser.add_argument("--first", type=options.count(0, 10**6), default=0, help="first seed")
    parser.add_argument("--json", type=Path, default=Path("results/identify/study.json"))
    parser.add_argument("--resume", action="store_true", help="keep the seeds --json holds")
    args = parser.parse_args(argv)
    options.check_outputs({"--json": args.json})
    common.enable_x64()
    done: dict[int, dict] = {}
    if args.resume and args.json.exists():
        try:
            done = {int(s["seed"]): s for s in json.loads(args.json.read_text())["per_seed"]}
        except (ValueError, KeyError, TypeError) as exc:
            raise SystemExit(f"--resume: {args.json} is not a study file ({exc}); allowed: "
                             "a file this study wrote, or no --resume") from None  # fmt: skip
    args.json.parent.mkdir(parents=True, exist_ok=True)
    seeds = range(args.first, args.first + args.seeds)
    for seed in seeds:
        if seed in done:
            continue
        row = one_seed(seed)
        done[seed] = row
        bad = [n for n, p in row["parameters"].items() if not p["within_goal"]]
        print(f"seed {seed}: {'OK' if not bad else 'off: ' + ', '.join(bad)}, covered "
              f"{sum(p['covered'] for p in row['parameters'].values())}/8, validation "
              f"{row['validation']['theta_l']:.1f} / {row['validation']['gamma_l']:.1f} %, "
              f"{row['wall_s']:.1f} s", file=sys.stderr, flush=True)  # fmt: skip
        rows = [done[s] for s in sorted(done) if s in seeds]
        fj.write_json_atomic(args.json, {"summary": summary(rows), "per_seed": rows})
    rows = [done[s] for s in sorted(done) if s in seeds]
    print(json.dumps(summary(rows), indent=1))
    return 0


if __name__ == "__main__":
    from experiments.cli import run_script

    sys.exit(run_script(main, "python -m experiments.identify.study"))
