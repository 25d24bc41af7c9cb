"""Does the answer depend on the plant's step? ``flexjax convergence`` (docs/model.md).

Three tables, each J = RMSE + RMSV of 10 s runs (full-memory GL, controller at T = 1 ms, V
held), the plant integrated over the sample in K substeps of T / K:

1. *the friction table*: the gain sets of the tuning study in docs/data (nominal PD^mu),
   under the paper integration (eq. (5) in every RK4 stage) at K = 1, 2, 16, 1024 and under
   the hybrid plant at K = 1, 2, 16;
2. *Table III* of the four surfaces under both integrations (hybrid at K = 1 and 8);
3. *every reported gain set* (every run of every docs/data/tune_study*.json, scheduled and
   robust ones included): J, RMSE and RMSV of every scenario under the hybrid plant at its
   problem's plant step (K = 1; the robust problem 2, ``tuning.PLANT_SUBSTEPS``) and at half
   of it, the largest relative change (must stay within 1e-4), and the change from K = 1 to 2.

Writes ``--json`` (default results/convergence.json) and prints the tables as markdown.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from . import options
from .common import enable_x64

ROOT = Path(__file__).resolve().parents[1]
STUDY_ROOT = ROOT / "docs" / "data"
STUDIES = sorted(STUDY_ROOT.glob("**/tune_study*.json"))
TOLERANCE = 1e-4  # relative change of J, RMSE, RMSV allowed at the default plant step
PAPER_K = (1, 2, 16, 1024)
HYBRID_K = (1, 2, 16)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--json", default="results/convergence.json", metavar="PATH",
        help="where to write the tables (default: results/convergence.json)",
    )  # fmt: skip
    parser.add_argument(
        "--quick", action="store_true",
        help="leave out the paper integration at K = 1024 and the every-set table (minutes)",
    )  # fmt: skip


def _study_runs():
    """(study file, problem, method, run) of every run in docs/data."""
    for path in STUDIES:
        study = json.loads(path.read_text())
        for name, problem in study["problems"].items():
            for method, entry in problem["methods"].items():
                for run in entry["runs"]:
                    yield str(path.relative_to(STUDY_ROOT)), name, method, run


def _tuned(problem_name: str, gains: dict):
    """The params of a reported gain set (its problem's space, params and scenarios) and
    the plant substeps its problem runs at (``tuning.PLANT_SUBSTEPS``)."""
    import tuning as tu

    prob = tu.problem(problem_name)
    z = prob.space.from_values(gains)
    params = prob.space.apply(np.asarray(z, np.float64), prob.objective.params)
    return params, prob.objective.config.substeps


def _costs(params, config) -> dict:
    """J, RMSE, RMSV (arrays over the scenarios of ``params``)."""
    import flexjax as fj

    size = fj.batch_size(params)
    if size is None:
        m = fj.simulate(params, config, series=False).metrics
    else:
        m = fj.simulate_batch(params, config, chunk_size=size, progress=False).metrics
    rmse, rmsv = np.atleast_1d(np.asarray(m.rmse)), np.atleast_1d(np.asarray(m.rmsv_V))
    return {"J": rmse + rmsv, "rmse": rmse, "rmsv_V": rmsv}


def friction_table(quick: bool) -> dict:
    """Table 1 of the module doc: {gain set: {"paper K=k": J, "hybrid K=k": J}}."""
    import jax

    import flexjax as fj

    nominal = json.loads((STUDY_ROOT / "paper_integration" / "tune_study.json").read_text())
    methods = nominal["problems"]["nominal_pd_mu"]["methods"]
    gains = {(m, r["seed"]): r["gains"] for m, entry in methods.items() for r in entry["runs"]}
    sets = {
        "Table II": None,
        "Adam": gains["adam", 0],
        "gradient CMA-ES, seed 1": gains["gradient-cma-es", 1],
        "gradient CMA-ES, seed 2": gains["gradient-cma-es", 2],
        "CMA-ES, seed 1": gains["cma-es", 1],
        "random search, seed 4": gains["random", 4],
    }
    rounded = {k: round(v, 4) for k, v in sets["random search, seed 4"].items()}
    sets["the same, gains rounded to 4 decimals"] = rounded
    base = fj.preset("paper")
    rows = [base if g is None else _tuned("nominal_pd_mu", g)[0] for g in sets.values()]
    batch = jax.tree.map(lambda *xs: np.array(xs), *rows)
    columns = [("paper", k) for k in PAPER_K if not (quick and k > 16)]
    columns += [("hybrid", k) for k in HYBRID_K]
    table = {name: {} for name in sets}
    for integration, k in columns:
        config = fj.Config(surface="pd_mu", integration=integration, substeps=k)
        start = time.perf_counter()
        J = _costs(batch, config)["J"]
        print(f"  {integration} K = {k}: {time.perf_counter() - start:.1f} s", flush=True)
        for name, value in zip(sets, J):
            table[name][f"{integration} K={k}"] = float(value)
    return table


def table3() -> dict:
    """Table 2: {surface: {integration: metrics}} for Table II's gains."""
    import flexjax as fj

    out = {}
    for surface in fj.SURFACES:
        out[surface] = {}
        for label, integration, k in (("paper", "paper", 1), ("hybrid", "hybrid", 1)) + (
            ("hybrid K=8", "hybrid", 8),
        ):
            config = fj.Config(surface=surface, integration=integration, substeps=k)
            m = fj.simulate(fj.preset("paper"), config, series=False).metrics
            out[surface][label] = {key: float(v) for key, v in m._asdict().items()}
    return out


def every_set() -> dict:
    """Table 3: the largest relative change of J, RMSE, RMSV (of any scenario) from the
    problem's plant step (K substeps: 1, or ``tuning.PLANT_SUBSTEPS``) to K = 2K and, for
    the record, from K = 1 to 2, over every reported gain set, by study file and problem."""
    import flexjax as fj

    def change(params, a, b):
        one, two = (_costs(params, fj.Config(surface="pd_mu", substeps=k)) for k in (a, b))
        return max(float(np.max(np.abs(one[key] - two[key]) / np.abs(two[key]))) for key in one)

    worst: dict = {}
    for file, problem, _method, run in _study_runs():
        params, k = _tuned(problem, run["gains"])
        entry = worst.setdefault(
            f"{file}: {problem}",
            {"sets": 0, "substeps": k, "max_rel_change": 0.0, "max_rel_change_K1": 0.0},
        )
        entry["sets"] += 1
        entry["max_rel_change"] = max(entry["max_rel_change"], change(params, k, 2 * k))
        if k != 1:
            entry["max_rel_change_K1"] = max(entry["max_rel_change_K1"], change(params, 1, 2))
        else:
            entry["max_rel_change_K1"] = entry["max_rel_change"]
    return worst


def _markdown(friction: dict, t3: dict, every: dict | None) -> str:
    columns = list(next(iter(friction.values())))
    lines = ["| gains | " + " | ".join(columns) + " |", "|---" * (len(columns) + 1) + "|"]
    for name, row in friction.items():
        lines.append(f"| {name} | " + " | ".join(f"{row[c]:.6f}" for c in columns) + " |")
    lines += ["", "| surface | integration | e_p [deg] | e_f [N] | RMSE | RMSV [V] | F_ss [N] |"]
    lines.append("|---|---|---|---|---|---|---|")
    for surface, runs in t3.items():
        for label, m in runs.items():
            lines.append(
                f"| {surface} | {label} | {m['e_p_deg']:.4f} | {m['e_f_N']:.4f} | "
                f"{m['rmse']:.4f} | {m['rmsv_V']:.4f} | {m['f_steady_N']:.3f} |"
            )
    if every is not None:
        lines += [
            "",
            "| study: problem | gain sets | plant substeps K | max relative change, K -> 2K "
            "| (K = 1 -> 2) |",
            "|---|---|---|---|---|",
        ]
        for key, entry in every.items():
            lines.append(
                f"| {key} | {entry['sets']} | {entry['substeps']} | "
                f"{entry['max_rel_change']:.1e} | {entry['max_rel_change_K1']:.1e} |"
            )
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    options.check_outputs({"--json": args.json})
    enable_x64()
    import flexjax as fj

    start = time.perf_counter()
    print("the friction table (nominal PD^mu):", flush=True)
    friction = friction_table(args.quick)
    print("Table III under both integrations:", flush=True)
    t3 = table3()
    every = None
    if not args.quick:
        print("every reported gain set at K = 1 and 2:", flush=True)
        every = every_set()
    print(_markdown(friction, t3, every))
    record = {
        "friction_table": friction,
        "table3": t3,
        "every_set": every,
        "tolerance": TOLERANCE,
        "wall_s": time.perf_counter() - start,
        "jax": __import__("jax").__version__,
    }
    fj.write_json_atomic(args.json, record)
    print(f"wrote {args.json}")
    if every is not None:
        bad = {k: v for k, v in every.items() if v["max_rel_change"] > TOLERANCE}
        if bad:
            print(f"not converged within {TOLERANCE:g}: {sorted(bad)}")
            return 1
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m experiments.convergence", description=__doc__)
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
