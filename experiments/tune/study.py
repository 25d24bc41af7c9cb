"""The tuning study: ``flexjax tune-study --json PATH [--seeds N] [--problems ...]``.

Runs every method of ``tuning.METHODS`` on every problem (``tuning/_study.py``) from Table II
with the problem's budget, for seeds 0..N-1, then a reference run of the best method (lowest
median J) with ``--reference-factor`` times the budget; J* (``reference_J``) is the best J
any run reached. Writes ``PATH`` after every run (atomically; ``--resume`` skips the runs it
holds, so an interrupted study loses nothing) and, beside it, ``<stem>_<problem>.png`` (best
J - J* against wall clock and against simulations: median and min-max over seeds), with the
sweep ``<stem>_sweep.png`` (regret against d), and ``<stem>.md`` (the tables in Markdown).

JSON: ``{"problems": {NAME: {"dimension", "budget", "reference_J", "reference", "methods":
{METHOD: {"uses_gradient", "runs": [{"seed", "J", "rmse", "rmsv_V", "sims", "wall_s",
"trace": [[sims, wall_s, best tuning J], ...], "gains", ...}]}}, "summary"}}, "run": {...}}``.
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
import tuning as tu

from .. import options
from ..common import RESULTS_DIR, enable_x64
from .study_report import format_markdown, format_summary, plot_problem, plot_sweep

DEFAULT_PROBLEMS = ("nominal_pd_mu", "scheduled_pd_mu", "robust_pd_mu")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--json", default=str(RESULTS_DIR / "tune_study" / "study.json"),
        help="results file, written after every run (default results/tune_study/study.json)",
    )  # fmt: skip
    parser.add_argument(
        "--seeds", type=options.count(1), default=5, help="seeds 0..N-1 (default 5)"
    )
    parser.add_argument(
        "--problems", nargs="+", default=list(DEFAULT_PROBLEMS),
        help=f"problems (default {' '.join(DEFAULT_PROBLEMS)}); 'sweep' = {' '.join(tu.SWEEP)}",
    )  # fmt: skip
    parser.add_argument(
        "--methods",
        nargs="+",
        default=list(tu.STUDY_METHODS),
        help=f"methods (default {' '.join(tu.STUDY_METHODS)}; also: gradient-cma-es, guided)",
    )
    parser.add_argument(
        "--budget-scale",
        type=options.positive,
        default=1.0,
        help="multiply every problem's budget (default 1)",
    )
    parser.add_argument(
        "--reference-factor", type=options.count(0), default=10,
        help="budget factor of the reference run of the best method (default 10; 0: none)",
    )  # fmt: skip
    parser.add_argument(
        "--chatter-weight", type=options.nonnegative, default=0.0,
        help="add this weight (s) times the chattering measure (V/s) to every J_i (default 0)",
    )  # fmt: skip
    options.add_price(parser)
    parser.add_argument("--resume", action="store_true", help="keep the runs PATH holds")
    parser.add_argument("--no-progress", action="store_true", help="no progress lines")
    options.add_processes(parser)


MAX_SEEDS = 1000  # a study's runs are ~10 s each: 1,000 seeds are already days of work


def _check(args) -> list[str]:
    names = tu.problem_names(args.problems)
    if args.seeds < 1:
        raise ValueError(f"--seeds {args.seeds}; allowed: an integer >= 1")
    if args.seeds > MAX_SEEDS:
        runs = args.seeds * len(args.methods) * len(names)
        raise ValueError(
            f"--seeds {args.seeds}: {runs:.3g} runs of ~10 s each (~{runs * 10 / 86400:.3g} "
            f"days on this machine); allowed: an integer from 1 to {MAX_SEEDS}"
        )
    bad = [m for m in args.methods if m not in tu.METHODS]
    if bad:
        raise ValueError(f"--methods {bad}; allowed: {list(tu.METHODS)}")
    if not (math.isfinite(args.budget_scale) and args.budget_scale > 0):
        raise ValueError(f"--budget-scale {args.budget_scale!r}; allowed: a number > 0")
    if args.reference_factor < 0:
        raise ValueError(f"--reference-factor {args.reference_factor}; allowed: >= 0")
    budgets = sum(tu.problem(name).budget for name in names)
    scaled = budgets * args.budget_scale * len(args.methods)
    options.check_work("--budget-scale", args.budget_scale, scaled * args.seeds)
    options.check_work("--reference-factor", args.reference_factor,
                       scaled * args.reference_factor)  # fmt: skip
    fj.check_output_file(args.json, what="--json")
    return names


def _load(path: Path, resume: bool, *, part: bool = False) -> dict:
    """The study file (or, ``part``, a process's part file) to resume from, or an empty
    study."""
    if not (resume and path.exists()):
        return {"problems": {}}
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise ValueError(
            f"--json {path}: cannot resume from it ({exc}); allowed: a study file written by "
            "flexjax tune-study, or no --resume"
        ) from None
    problem = _malformed(data, part=part)
    if problem:
        raise ValueError(
            f"--json {path}: not a tune-study file ({problem}); allowed: a file tune-study "
            "wrote, or run without --resume to start over"
        )
    return data


def _malformed(data, *, part: bool = False) -> str | None:
    """What makes ``data`` not a study file (None: nothing): the structure the resume reads
    (a study file holds {"sims": ...} objects where a process's part file holds numbers)."""
    if not isinstance(data, dict) or not isinstance(data.get("problems"), dict):
        return "no 'problems' object"
    for name, entry in data["problems"].items():
        if not isinstance(entry, dict) or not isinstance(entry.get("methods", {}), dict):
            return f"problem {name!r} has no 'methods' object"
        # a study file holds {"sims": ...} objects, a process's part file the numbers
        for key in ("budget", "gradient_price", "price"):
            value = entry.get(key, {})
            if part and not (isinstance(value, dict) or fj.is_integer(value)):
                return f"problem {name!r}: {key!r} is neither an object nor a whole number"
            if not part and not (isinstance(value, dict) and (
                    key not in entry or fj.is_integer(value.get("sims")))):  # fmt: skip
                return (f"problem {name!r}: {key!r} = {value!r} where a study file holds an "
                        "object {'sims': N}")  # fmt: skip
        if not isinstance(entry.get("table_ii", {}), dict):
            return f"problem {name!r}: 'table_ii' is not an object"
        if not fj.is_real(entry.get("chatter_weight", 0.0)):
            return f"problem {name!r}: 'chatter_weight' is not a number"
        for method, slot in entry.get("methods", {}).items():
            runs = slot.get("runs") if isinstance(slot, dict) else None
            if not isinstance(runs, list) or not all(
                isinstance(r, dict) and isinstance(r.get("seed"), int) for r in runs
            ):
                return f"{name} {method}: 'runs' is not a list of runs with a 'seed'"
    return None


def _sims(entry: dict, key: str):
    """``entry[key]["sims"]`` of a study file's problem (a number there: a part file's)."""
    value = entry.get(key)
    return value.get("sims") if isinstance(value, dict) else value


def _part_files(path: Path) -> list[Path]:
    """The per-process part files of ``path`` (any process count) beside it."""
    return sorted(path.parent.glob(f"{path.stem}.process*-of-*{path.suffix}"))


def _check_seeds(data: dict, path: Path, seeds: int, methods) -> None:
    """On resume: ``ValueError`` if the file holds seeds the run would not summarise."""
    for name, entry in data["problems"].items():
        for method in methods:
            held = {r["seed"] for r in _runs_of(entry, method)}
            if held and max(held) >= seeds:
                raise ValueError(
                    f"--seeds {seeds}: {path} holds seeds up to {max(held)} of {name} {method}; "
                    f"allowed with --resume: --seeds >= {max(held) + 1}, or another --json"
                )


def _save(path: Path, data: dict) -> None:
    fj.write_json_atomic(path, fj.json_ready(data))


def _work(names, methods, seeds) -> list[tuple[str, str, int]]:
    """Every (problem, method, seed) a study runs, in order (Adam once: it is
    deterministic, its other seeds are copies of seed 0)."""
    return [
        (name, method, seed)
        for name in names
        for method in methods
        for seed in range(seeds)
        if not (method == "adam" and seed > 0)
    ]


def _runs_of(entry: dict, method: str) -> list:
    return entry.get("methods", {}).get(method, {}).get("runs", [])


def _merge(entry: dict, method: str, runs: list, seeds: int) -> None:
    """``runs`` into the method's slot of ``entry``, by seed (Adam's copies filled in)."""
    slot = entry["methods"].setdefault(
        method, {"uses_gradient": tu.USES_GRADIENT[method], "runs": []}
    )
    by_seed = {r["seed"]: r for r in [*slot["runs"], *runs]}
    if method == "adam" and 0 in by_seed:
        by_seed.update({s: {**by_seed[0], "seed": s} for s in range(1, seeds) if s not in by_seed})
    slot["runs"] = [by_seed[s] for s in sorted(by_seed)]


def run(args) -> int:
    names = _check(args)
    launched = options.join_processes(args)  # the options are checked: start the processes
    if launched is not None:
        return launched
    enable_x64()
    import jax

    path = Path(args.json)
    path.parent.mkdir(parents=True, exist_ok=True)
    data = _load(path, args.resume)
    n_proc, rank, main = jax.process_count(), jax.process_index(), fj.is_main_process()
    part = Path(fj.process_checkpoint(path)) if n_proc > 1 else None  # this process's runs
    mine = _load(part, args.resume, part=True) if part else {"problems": {}}
    # runs finished in the part files of an interrupted run (any process count) are reused
    parts = [_load(f, True, part=True) for f in _part_files(path)] if args.resume else []
    if args.resume:
        for held in (data, mine, *parts):
            _check_seeds(held, path, args.seeds, args.methods)
    data["run"] = {
        "command": "flexjax tune-study " + " ".join(sys.argv[2:]),
        "seeds": args.seeds,
        "methods": list(args.methods),
        "cost_model": tu.GRADIENT_COST,
        "tuning_config": fj.config_to_dict(tu.TUNING_CONFIG),
        "report_config": fj.config_to_dict(tu.REPORT_CONFIG),
        "jax": jax.__version__,
        "devices": [str(d) for d in jax.devices()],
        "processes": n_proc,
    }
    start = time.perf_counter()
    work = _work(names, args.methods, args.seeds)
    # every problem's setting (budget, price, chatter weight) checked against what the file
    # holds before any problem's work: a refusal leaves the file as it was
    planned = []
    for name in names:
        default = tu.problem(name).budget
        prob = tu.problem(name, budget=max(int(round(default * args.budget_scale)), 16))
        if args.chatter_weight:
            prob = tu.with_objective(prob, chatter_weight=args.chatter_weight)
        price = {"sims": prob.objective.gradient_sims, "source": "model"}
        if args.price == "measured":  # process 0 measures (or reads its cache), all charge it
            price = {**tu.priced_problem(prob)[1], "source": "measured"} if rank == 0 else None
            if n_proc > 1:
                price = fj.gather_objects(price)[0]
            prob = tu.with_objective(prob, gradient_price=price["sims"])
        entry = data["problems"].get(name)
        same = entry is not None and _sims(entry, "budget") == prob.budget
        same = same and _sims(entry, "gradient_price") == price["sims"]
        if not same or entry.get("chatter_weight", 0.0) != args.chatter_weight:
            if (
                args.resume
                and entry is not None
                and any(_runs_of(entry, m) for m in entry.get("methods", {}))
            ):  # its runs were made with another budget, price or chatter weight
                raise ValueError(
                    f"--json {path}: its {name} runs were made with another setting (budget "
                    f"{_sims(entry, 'budget')} sims, gradient price "
                    f"{_sims(entry, 'gradient_price')}, chatter weight "
                    f"{entry.get('chatter_weight', 0.0)}; now {prob.budget}, {price['sims']}, "
                    f"{args.chatter_weight}); allowed: --resume with the same --budget-scale, "
                    "--price and --chatter-weight, or no --resume to start over"
                )
            entry = {"methods": {}}
        entry.update(
            dimension=prob.dimension,
            budget={"sims": prob.budget, "unit": "simulations (tuning/_price.py)"},
            gradient_mode=prob.objective.mode,
            gradient_price=price,
            chatter_weight=args.chatter_weight,
            n_scenarios=prob.objective.n_scenarios,
        )
        planned.append((name, prob, price, entry))
    for name, prob, price, entry in planned:
        if "table_ii" not in entry and main:
            entry["table_ii"] = tu.table_ii(prob)
        data["problems"][name] = entry
        setting = {"budget": prob.budget, "price": price["sims"], "chatter": args.chatter_weight}
        own = mine["problems"].setdefault(name, {**setting, "methods": {}})
        if any(own.get(key) != value for key, value in setting.items()):
            own.update(setting, methods={})
        for other in parts:  # the same problem, budget, price and chatter weight
            held = other["problems"].get(name, {})
            if held and all(held.get(key) == value for key, value in setting.items()):
                for method, slot in held.get("methods", {}).items():
                    if method in args.methods:
                        _merge(entry, method, slot["runs"], args.seeds)
        for index, (problem, method, seed) in enumerate(work):
            # run r of the study is process r % N's, whatever is already done
            if problem != name or index % n_proc != rank:
                continue
            done = {r["seed"] for r in [*_runs_of(entry, method), *_runs_of(own, method)]}
            if seed in done:
                continue
            result = tu.run_method(prob, method, seed)
            _merge(entry, method, [result], args.seeds)
            _merge(own, method, [result], args.seeds)
            _save(part if part else path, mine if part else data)
            if not args.no_progress:
                who = f" (process {rank} of {n_proc})" if part else ""
                print(
                    f"[{time.perf_counter() - start:6.0f} s] {name} {method} seed {seed}{who}: "
                    f"J {result['J']:.5f} in {result['wall_s']:.1f} s, {result['sims']} sims",
                    file=sys.stderr, flush=True,
                )  # fmt: skip
        for other in fj.gather_objects(own["methods"]) if part else []:
            for method, slot in other.items():
                _merge(entry, method, slot["runs"], args.seeds)
        for method in args.methods:
            _merge(entry, method, [], args.seeds)
        if main:
            _reference(entry, prob, args, start)
            entry["summary"] = tu.summarize_problem(entry)
            _save(path, data)
            plot_problem(entry, name, path.with_name(f"{path.stem}_{name}.png"))
    if not main:
        fj.sync_processes("tune-study: written")
        part.unlink(missing_ok=True)
        return 0
    for stale in _part_files(path):  # every run of them is in PATH now
        if stale != part:
            stale.unlink(missing_ok=True)
    if any(n in tu.SWEEP for n in data["problems"]):
        plot_sweep(data, path.with_name(f"{path.stem}_sweep.png"))
    data["run"]["wall_s"] = time.perf_counter() - start
    _save(path, data)
    print(format_summary(data))
    markdown = fj.write_text_atomic(path.with_suffix(".md"), format_markdown(data))
    print(f"wrote {path}, {markdown} and the figures beside them")
    if part:
        fj.sync_processes("tune-study: written")
        part.unlink(missing_ok=True)
    return 0


def _reference(entry: dict, prob, args, start) -> None:
    """J*: the best J of every run and of every longer run of the best method so far
    (``references``: one per method and budget; a study resumed with more methods keeps the
    earlier ones, so J* never forgets a point it reached)."""
    runs = {m: v["runs"] for m, v in entry["methods"].items() if v["runs"]}
    best_method = min(runs, key=lambda m: np.median([r["J"] for r in runs[m]]))
    references = entry.setdefault("references", [])
    old = entry.get("reference")
    if old and not any(_same_reference(old, r) for r in references):
        references.append(old)
    budget = prob.budget * args.reference_factor
    wanted = {"method": best_method, "sims_budget": budget}
    if args.reference_factor and not any(_same_reference(wanted, r) for r in references):
        result = tu.run_method(prob, best_method, 0, budget=budget)
        references.append({**wanted, "seed": 0, **result})
        if not args.no_progress:
            print(
                f"[{time.perf_counter() - start:6.0f} s] {prob.name} reference ({best_method}, "
                f"{budget} sims): J {result['J']:.5f}", file=sys.stderr, flush=True,
            )  # fmt: skip
    values = [r["J"] for rs in runs.values() for r in rs] + [r["J"] for r in references]
    if references:
        entry["reference"] = min(references, key=lambda r: r["J"])
    entry["reference_J"] = float(min(values))


def _same_reference(a: dict, b: dict) -> bool:
    return (a["method"], a["sims_budget"]) == (b["method"], b["sims_budget"])
