"""Does multiple shooting widen the region the plant's fit converges from? For seeds and
distances d, a true plant with each of J, v, gamma_c, m, K1, xi a factor 1 +- d from the
preset (random signs), its free-arm excitation trace made by the NumPy reference, the six
fitted from the preset on that trace alone: by single shooting only, and by multiple
shooting first (what ``fj.identify`` does). Converged: every estimate within 2 % of the
truth (xi 10 %).

    python -m experiments.identify.shooting --seeds 8 --json docs/data/identification_shooting.json
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

import flexjax as fj
from experiments import common, options

from .truth import PLANT_FIELDS, reference_traces

DISTANCES = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8)
FREE = tuple(f"plant.{f}" for f in PLANT_FIELDS)


def arm(seed: int, distance: float) -> fj.Params:
    rng = np.random.default_rng([seed, 38])
    params = fj.preset("paper")
    values = {f: float(getattr(params.plant, f)) * (1 + rng.choice([-1.0, 1.0]) * distance)
              for f in PLANT_FIELDS}  # fmt: skip
    return params.replace(plant=params.plant.replace(**values))


def converged(result: fj.Identification, truth: fj.Params) -> bool:
    for e in result.estimates:
        true = float(getattr(truth.plant, e.name.split(".")[1]))
        if abs(e.estimate / true - 1) > (0.10 if e.name == "plant.xi" else 0.02):
            return False
    return True


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m experiments.identify.shooting")
    parser.add_argument("--seeds", type=options.count(1, 1000), default=8)
    parser.add_argument("--json", type=Path, default=Path("results/identify/shooting.json"))
    args = parser.parse_args(argv)
    options.check_outputs({"--json": args.json})
    common.enable_x64()
    rows = []
    for distance in DISTANCES:
        for seed in range(args.seeds):
            truth = arm(seed, distance)
            _, opened, _ = reference_traces(truth, seed)
            row = dict(seed=seed, distance=distance)
            for label, multiple in (("single", False), ("multiple", True)):
                result = fj.identify([opened], free=FREE, multiple_shooting=multiple)
                row[label] = converged(result, truth)
            rows.append(row)
            print(f"d = {distance:.0%}, seed {seed}: single {row['single']}, multiple "
                  f"{row['multiple']}", file=sys.stderr, flush=True)  # fmt: skip
            summary = {f"{d:.0%}": {k: sum(r[k] for r in rows if r["distance"] == d)
                                     for k in ("single", "multiple")}
                       for d in DISTANCES if any(r["distance"] == d for r in rows)}  # fmt: skip
            fj.write_json_atomic(args.json, {"seeds": args.seeds, "converged": summary,
                                             "rows": rows})  # fmt: skip
    print(summary)
    return 0


if __name__ == "__main__":
    from experiments.cli import run_script

    sys.exit(run_script(main, "python -m experiments.identify.shooting"))
