"""What a larger budget buys: ``flexjax tune --budget B`` for several seeds, each run's J,
chattering and wall clock, and whether it reaches the pocket that
``docs/data/multistart.json`` records (J 1.4729 at 0.24 V/s, found by restarts at budget
1024): ``python -m experiments.tune.budget [--budget 10240] [--seeds 5] [--json PATH]``.

Each seed is a whole ``flexjax tune`` (nominal PD^mu, quasi-Newton search, CMA-ES and random
search at the same budget), run in this process one after the other (the first compiles or
loads the programs, the others reuse them), each in ``--out-dir``/seed<s>. A run "reaches the
pocket" when its tuning-objective J is at most ``POCKET_J`` (multistart.json's
``runs_below_1.4760``).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from ..options import count

POCKET_J = 1.4760  # multistart.json: its restarts' best 1.4729; this threshold counts hits
METHODS = ("tuned", "cmaes", "random")


def run_seed(budget: int, seed: int, out: Path) -> dict:
    """One whole ``flexjax tune`` run; its numbers from its ``tune.json``."""
    from ..cli import main

    start = time.perf_counter()
    code = main(["tune", "--budget", str(budget), "--seed", str(seed), "--out-dir", str(out),
                 "--fresh", "--quiet"])  # fmt: skip
    wall = time.perf_counter() - start
    if code != 0:
        raise SystemExit(f"flexjax tune --seed {seed} exited {code}")
    data = json.loads((out / "tune.json").read_text())
    row = {"seed": seed, "wall_s": wall}
    for m in METHODS:
        row[m] = {
            "J_objective": data["tuning_objective_J"][m],
            "J": data[m]["J"],
            "chatter_V_per_s": data[m]["chatter_V_per_s"],
            "chattering": data["chattering"][m],
            "search_wall_s": data["wall_s"][m],
            "sims": data["n_sims"][m],
            "pocket": data["tuning_objective_J"][m] <= POCKET_J,
            "gains": data[m]["params"],
        }
    return row


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m experiments.tune.budget")
    parser.add_argument("--budget", type=count(16), default=10240, help="simulations per search")
    parser.add_argument("--seeds", type=count(1), default=5, help="seeds 0 ... n-1")
    parser.add_argument("--out-dir", type=Path, default=Path("results/tune_budget"))
    parser.add_argument("--json", type=Path, default=None, help="write the summary here")
    args = parser.parse_args(argv)
    rows = []
    for seed in range(args.seeds):
        row = run_seed(args.budget, seed, args.out_dir / f"seed{seed}")
        rows.append(row)
        t = row["tuned"]
        print(f"seed {seed}: tuned J {t['J_objective']:.4f} (exact {t['J']:.4f}), chatter "
              f"{t['chatter_V_per_s']:.2f} V/s, pocket {t['pocket']}; CMA-ES "
              f"{row['cmaes']['J_objective']:.4f}, random {row['random']['J_objective']:.4f}; "
              f"run {row['wall_s']:.0f} s", flush=True)  # fmt: skip
    hits = {m: sum(r[m]["pocket"] for r in rows) for m in METHODS}
    print(f"reached the pocket (J <= {POCKET_J}): " + ", ".join(f"{m} {hits[m]}/{len(rows)}"
                                                             for m in METHODS))  # fmt: skip
    if args.json:
        import os

        import jax

        import flexjax as fj

        model, flags = fj.cpu_info()
        machine = {"cpu_model": model, "avx512": "avx512f" in flags, "cores": os.cpu_count(),
                   "jax": jax.__version__, "backend": jax.default_backend()}  # fmt: skip
        summary = {"command": f"python -m experiments.tune.budget --budget {args.budget} "
                   f"--seeds {args.seeds}", "budget": args.budget, "pocket_J": POCKET_J,
                   "machine": machine, "runs": rows, "pocket_hits": hits}  # fmt: skip
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(summary, indent=1) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
