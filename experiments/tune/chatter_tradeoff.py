"""The chattering trade-off of ``flexjax tune`` (``python -m experiments.tune.chatter_tradeoff``).

``flexjax tune`` (nominal, PD^mu, its default budget and searches) once per chatter weight w
of J_i + w * chatter_i; for each run the three winners' J (RMSE + RMSV on the exact model,
full memory: the J every report shows, without the penalty) and their chattering
(``chatter_V_per_s``). What chooses the default weight of ``flexjax tune``: the smallest w
whose best winner keeps chattering within 2x Table II's (0.46 V/s) and J within 1e-3 of the
best J of the unpenalised run. Writes ``--json`` (default
docs/data/chatter_tradeoff.json) and ``--figure`` (default docs/figures/chatter_tradeoff.png).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import flexjax as fj

from .. import options
from ..cli import Parser, run_script
from ..style import STYLE, save_figure
from .command import Options, run_tune

ROOT = Path(__file__).resolve().parents[2]
WEIGHTS = (0.0, 2.5e-4, 5e-4, 1e-3, 2e-3, 4e-3, 8e-3)
WINNERS = ("tuned", "cmaes", "random")


def run_weights(weights, budget: int) -> dict:
    """One ``flexjax tune`` per weight; every winner's J and chattering."""
    rows = []
    for w in weights:
        with tempfile.TemporaryDirectory() as out:
            opts = Options(chatter_weight=w, budget=budget, out_dir=Path(out), progress=False)
            results = run_tune(opts)
        row = {"weight": w, "table_ii_chatter": results["paper"]["chatter_V_per_s"]}
        for m in WINNERS:
            row[m] = {k: results[m][k] for k in ("J", "rmse", "rmsv_V", "chatter_V_per_s")}
        rows.append(row)
        print(
            f"w = {w:g}: "
            + ", ".join(
                f"{m} J {row[m]['J']:.5f} chat {row[m]['chatter_V_per_s']:.2f}" for m in WINNERS
            ),
            flush=True,
        )
    return {"budget": budget, "weights": list(weights), "rows": rows}


def plot(data: dict, out: Path) -> Path:
    import matplotlib.pyplot as plt

    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(figsize=(6.0, 3.6))
        table_ii = data["rows"][0]["table_ii_chatter"]
        for m, marker in zip(WINNERS, "os^"):
            xs = [r[m]["chatter_V_per_s"] for r in data["rows"]]
            ys = [r[m]["J"] for r in data["rows"]]
            ax.plot(xs, ys, marker=marker, lw=0.8, label=m)
            for r, x, y in zip(data["rows"], xs, ys):
                if m == "tuned":
                    ax.annotate(f"w={r['weight']:g}", (x, y), fontsize=6, xytext=(3, 3),
                                textcoords="offset points")  # fmt: skip
        ax.axvline(2 * table_ii, color="0.5", ls="--", lw=0.8, label="2x Table II")
        ax.set_xscale("log")
        ax.set_xlabel("chattering of u, total variation per second [V/s]")
        ax.set_ylabel("J = RMSE + RMSV (exact model)")
        ax.set_title("flexjax tune: J against chattering over the chatter weight w")
        ax.legend(fontsize=7)
        return save_figure(fig, out)


def main(argv=None) -> int:
    parser = Parser(prog="python -m " + __spec__.name, description=__doc__.splitlines()[0])
    parser.add_argument("--weights", type=options.nonnegative, nargs="+", default=list(WEIGHTS))
    parser.add_argument("--budget", type=options.count(16), default=Options.budget)
    parser.add_argument("--json", type=Path, default=ROOT / "docs/data/chatter_tradeoff.json")
    parser.add_argument("--figure", type=Path, default=ROOT / "docs/figures/chatter_tradeoff.png")
    args = parser.parse_args(argv)
    options.check_outputs({"--json": args.json, "--figure": args.figure})  # before any run
    for w in args.weights:
        Options(chatter_weight=w, budget=args.budget)  # every run's options checked first
    data = run_weights(args.weights, args.budget)
    fj.write_json_atomic(args.json, data)
    print(f"wrote {args.json}, {plot(data, args.figure)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(run_script(main, "python -m " + __spec__.name))
