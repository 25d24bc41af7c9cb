"""Tuning of the sliding-mode gains against CMA-ES and random search at an equal
simulation budget: ``flexjax tune [--mode nominal|robust] [--method ...] ...``.

Every method starts from Table II and searches the same bounded space (tuning.Space: the
Lyapunov conditions of (46) and dp/dsigma * T <= 0.5 hold by construction). ``--method``
(default ``quasi-newton``, the lowest median J of ``flexjax tune-study`` on the converged
plant, nominal and scheduled: greedy random search whose populations hold a batched line
search along the L-BFGS direction of the exact gradient; ``gradient-cma-es``: CMA-ES with the
gradient's line injected; ``guided``: the line along the RMSprop-scaled gradient;
``gradient``: Adam or L-BFGS) runs first with ``--budget`` simulations (a gradient is charged
its wall clock, measured on this machine at the start and cached: ``--price``,
tuning/_price.py); CMA-ES and random search get the same budget (with ``--method gradient``:
what it spent). Tuning uses full memory in O(1) per step (``fractional="soe"``; ``--history
N`` for a GL history) and, with ``--smoothing``, the smoothed model; every reported number is
on the exact model with full memory (the direct GL sums), the chattering measure of u beside
J (``--chatter-weight`` adds it to J). Robust mode tunes on a seeded training batch and
reports a disjoint held-out batch.

Writes into ``--out-dir``: ``tune.json`` (the results), ``history_<method>.csv/.json``,
``convergence.png`` (best J against simulations, all three methods), ``transients.png``
(Fig. 7-like panels: Table II, gradient-tuned and CMA-ES gains), ``params_<method>.json``
(the gains of each method with the exact Config they are reported on, for ``--params`` of
the other commands; experiments/tune/setup.py) and the checkpoints that
``--resume`` continues from (``checkpoint_tuned.npz``, ``checkpoint_cmaes.npz``). Both are
fingerprinted with everything their run depends on (the objective, the start and the
method's settings: iterations, learning rate, popsize, seed, budget, ...): a corrupt one or
another run's is an error naming the file, never reused; ``--fresh`` starts over. The
options, the output folder and every file in it are checked before the first run.
``--surface all`` tunes every surface by ``--method`` (experiments/tune/surfaces.py).
"""

from __future__ import annotations

import argparse
import functools
import sys
import threading
from pathlib import Path

import numpy as np

import flexjax as fj
import tuning as tu

from .. import options
from ..common import enable_x64
from . import setup as tune_setup
from . import surfaces as tune_surfaces
from .arguments import Options, add_arguments, options_from_args
from .report import format_table, plot_convergence, plot_transients, robustness_verdict
from .setup import (
    METHOD_TEXT,
    arm_of,
    configs,
    held_out_of,
    method_of,
    objective_of,
    run_method,
    settings_record,
    training_of,
    tuned_params,
    write_csv,
    write_params,
)

CHECKPOINTS = {"tuned": "checkpoint_tuned.npz", "cmaes": "checkpoint_cmaes.npz"}
SEARCHES = ("tuned", "cmaes", "random")  # the methods a run runs (Table II is not run)
OUTPUTS = (
    "tune.json", "convergence.png", "transients.png",
    *(f"history_{m}.{ext}" for m in SEARCHES for ext in ("json", "csv")),
    *(f"params_{m}.json" for m in SEARCHES),
)  # fmt: skip
__all__ = ["Options", "add_arguments", "format_table", "run", "run_tune"]


def _history_files(directory: Path, method: str, history: list) -> None:
    rows = [{k: v for k, v in row.items() if k != "z"} for row in history]
    fj.write_json_atomic(directory / f"history_{method}.json", history)
    if rows:
        write_csv(directory / f"history_{method}.csv", rows)


def check_directory(directory: Path) -> None:
    """``ValueError`` naming ``--out-dir`` unless every file of a run can be written there."""
    options.check_folder(directory, OUTPUTS, what="--out-dir")
    for name in CHECKPOINTS.values():
        fj.check_checkpoint(directory / name, what=f"--out-dir ({name})")


def _checkpoint_price(directory: Path) -> int | None:
    """The measured gradient price the checkpoints of ``directory`` were charged (None:
    none recorded); ``ValueError`` before any work where one was charged the cost model's
    price (a ``--price model`` run resumed with ``--price measured``) or two disagree."""
    prices = {}
    for name in CHECKPOINTS.values():
        found, price = tu.charged_price(directory / name)
        if found:
            prices[name] = price
    if any(p is None for p in prices.values()):
        model = next(n for n, p in prices.items() if p is None)
        raise ValueError(
            f"--resume: checkpoint {directory / model} was charged the cost model's price "
            "(--price model); allowed: --resume with --price model, or --fresh"
        )
    if len(set(prices.values())) > 1:
        raise ValueError(
            f"--resume: the checkpoints in {directory} were charged different prices "
            f"({prices}); allowed: --fresh"
        )
    return next(iter(prices.values()), None)


def _reports(space, z, base, held_out, config, *, series: bool = False):
    """The reports of one gain set: nominal metrics, held-out metrics, step checks; with
    ``series``, its nominal series is run too (so the transients' program is compiled here,
    beside the search; the figure computes the series it shows)."""
    reports = (
        tu.evaluate(space, z, base, config),
        tu.evaluate(space, z, held_out, config),
        tu.step_check(space, z, base, config),
    )
    if series:
        tu.series_of(space, z, base, config)
    return reports


class Ahead:
    """``fn(*args)`` started now in a thread; ``result()`` waits for it (and raises what it
    raised). Not a daemon: a run that fails while it works waits for it before the
    interpreter shuts down (JAX still running in a daemon thread at shutdown can crash the
    process); Ctrl-C of the command line leaves at once (experiments/entry.py)."""

    def __init__(self, fn, *args):
        self._out: list = []

        def target():
            try:
                self._out.append((True, fn(*args)))
            except BaseException as exc:  # noqa: BLE001 - handed to the caller of result()
                self._out.append((False, exc))

        self._thread = threading.Thread(target=target, daemon=False)
        self._thread.start()

    def result(self):
        self._thread.join()
        ok, value = self._out[0]
        if not ok:
            raise value
        return value


def run_tune(opts: Options) -> dict:
    """Tune, run the baselines at the same budget, evaluate all four gain sets; returns the
    results (what ``tune.json`` holds). The output folder and (``resume``) the checkpoints
    are checked first: ``ValueError`` naming the file before any simulation."""
    enable_x64()
    directory = opts.directory()
    check_directory(directory)
    base, arm = arm_of(opts)
    with fj.hold_folder(directory, what="--out-dir"):  # one run at a time in a folder
        return _run_tune(opts, directory, base, arm)


def _run_tune(opts: Options, directory: Path, base: fj.Params, arm) -> dict:
    exact_config, config = configs(opts.surface, opts.tuning_history(), opts.smoothing)
    space = tu.Space.create(
        tune_surfaces.TUNABLES.get(opts.surface, tu.DEFAULT_NAMES), extras=opts.extras,
        dt=config.dt, tie_L=not opts.split_L,
    )  # fmt: skip
    objective = objective_of(opts, space, base, config, arm)
    z0 = space.from_params(base)
    price = {"sims": objective.gradient_sims, "source": "model"}
    # the price is measured on the population program the searches run: as wide as the
    # three searches side by side (the plain gradient runs two)
    width = opts.popsize * (2 if opts.method == "gradient" else 3)
    known = tu.cached_price(objective, popsize=width) if opts.price == "measured" else None
    resumed = None
    if opts.resume and opts.price == "measured" and not known:
        resumed = _checkpoint_price(directory)  # the cache was lost: the checkpoints' price
        if resumed is not None:
            known = {"sims": resumed, "cached": False, "from_checkpoint": True}
    if known:  # checkpoints are checked with the price they were charged, before any run
        objective = objective.replace(gradient_price=known["sims"])
    cmaes = tu.CMAES(popsize=opts.popsize, seed=opts.seed)
    first = (("tuned", method_of(opts, objective)), ("cmaes", cmaes))
    searching = opts.method != "gradient"  # else CMA-ES's budget is the gradient's spend
    if opts.resume:  # every checkpoint checked (method, settings, budget) before any run
        for name, method in first:
            budget = opts.budget if searching else None
            tu.check_checkpoint(directory / CHECKPOINTS[name], objective, z0, method, budget=budget)
    if searching:  # every search's budget pays for its first population
        for _, method in first:
            tu.check_budget(objective, z0, opts.budget, method)
    if resumed is not None:
        price = {"sims": resumed, "source": "measured", "from_checkpoint": True}
        print(
            f"note: gradient price {resumed} simulations, as the checkpoints in {directory} were "
            "charged (no cached price on this machine)",
            file=sys.stderr,
        )
    elif opts.price == "measured":
        objective, price = tu.priced(objective, z0, popsize=width)
        price["source"] = "measured"
        if price.get("cache_note"):
            print(f"note: gradient price {price['cache_note']}", file=sys.stderr)
    settings = method_of(opts, objective)
    directory.mkdir(parents=True, exist_ok=True)
    held = held_out_of(opts, base, arm)
    # Table II's reports do not depend on the search: they run (and compile the report
    # programs the tuned sets reuse) beside it, on the core the search leaves idle
    table_ii = Ahead(
        functools.partial(_reports, series=True), space, z0, base, held.params, exact_config
    )
    start_from = dict(resume=opts.resume, progress=opts.progress)

    random_search = tu.RandomSearch(popsize=opts.popsize, seed=opts.seed)
    searches = [cmaes, random_search]
    paths = [directory / CHECKPOINTS["cmaes"], None]  # random search is cheap to redo
    if isinstance(settings, tu.Settings):  # the plain gradient first: the others get its spend
        tuned = run_method(
            opts, objective, z0, directory / CHECKPOINTS["tuned"], f"tune {opts.method}"
        )
        budget = tuned.n_sims
    else:  # the three searches side by side, one batched call per round
        searches.insert(0, settings)
        paths.insert(0, directory / CHECKPOINTS["tuned"])
        budget = opts.budget
    found = tu.search_lockstep(
        objective, z0, budget, searches, checkpoints=paths,
        label=" + ".join(m.name for m in searches), **start_from,
    )  # fmt: skip
    if not isinstance(settings, tu.Settings):
        tuned = tune_setup.tuned_of(found[0], settings, objective, opts.method)
    cma, rnd = found[-2:]
    wall = {"tuned": tuned.wall_s, "cmaes": cma.wall_s, "random": rnd.wall_s}
    for name, result in (("tuned", tuned), ("cmaes", cma), ("random", rnd)):
        _history_files(directory, name, result.history)

    points = {"paper": z0, "tuned": tuned.z, "cmaes": cma.z, "random": rnd.z}
    tuning_J = {
        # on the searches' own population program (no program of its own to compile)
        "paper": float(objective.jitted.population(np.repeat(z0[None], width, axis=0))[0][0]),
        "tuned": tuned.J,
        "cmaes": cma.J,
        "random": rnd.J,
    }
    # the searched sets' reports, one thread each (their programs run on both cores), while
    # the transients figure is drawn here
    reporting = {
        m: Ahead(_reports, space, points[m], base, held.params, exact_config) for m in SEARCHES
    }
    plot_transients(space, points, base=base, config=exact_config, out=directory / "transients.png")
    results = {"run": _run_record(opts, config, exact_config, objective, settings=settings)}
    results["run"]["gradient_price"] = price
    results["run"]["lockstep"] = [m.name for m in searches]  # one stream, one clock
    results["held_out"] = {}
    results["step_check"] = {}
    for method, z in points.items():
        nominal, held_out, steps = (table_ii if method == "paper" else reporting[method]).result()
        nominal["params"] = space.values_float(z)
        nominal["lyapunov"] = _lyapunov_ok(space, z, base)
        results[method] = nominal
        results["held_out"][method] = held_out
        results["step_check"][method] = steps
    if opts.mode == "robust":
        train = training_of(opts, base, arm)
        results["training"] = {
            m: tu.evaluate(space, z, train.params, exact_config) for m, z in points.items()
        }
    results["tuning_objective_J"] = tuning_J
    results["robustness"] = robustness_verdict(results)
    # a set chatters when its voltage varies more than CHATTER_FLAG x Table II's
    limit = tu.CHATTER_FLAG * results["paper"]["chatter_V_per_s"]
    results["chattering"] = {
        "limit_V_per_s": limit,
        **{m: bool(results[m]["chatter_V_per_s"] > limit) for m in points},
    }
    results["n_sims"] = {
        "paper": 0,
        "tuned": tuned.n_sims,
        "cmaes": cma.n_sims,
        "random": rnd.n_sims,
    }
    results["wall_s"] = wall
    results["tuned_run"] = {
        "method": tuned.method,
        "label": METHOD_TEXT[tuned.method],
        "steps": tuned.n_steps,
        "gradients": tuned.n_gradients,
        "stopped": tuned.stopped,
    }
    results["convergence"] = {
        "tuned": [(r["n_sims"], r["best_J"]) for r in tuned.history],
        "cmaes": [(r["n_sims"], r["best_J"]) for r in cma.history],
        "random": [(r["n_sims"], r["best_J"]) for r in rnd.history],
    }
    results["params_files"] = {}  # each method's gains, for --params of the other commands
    for m in SEARCHES:
        params = tuned_params(space, points[m], base)
        path = write_params(directory / f"params_{m}.json", params, exact_config)
        results["params_files"][m] = str(path)
    fj.write_json_atomic(directory / "tune.json", results)
    plot_convergence(results, directory / "convergence.png")
    return results


def _lyapunov_ok(space, z, base) -> bool:
    try:
        fj.check_lyapunov(space.apply(np.asarray(z), base).gains)
    except ValueError:
        return False
    return True


def _run_record(opts, config, exact_config, objective, *, settings) -> dict:
    """How the run was set up (``tune.json``'s ``run``)."""
    return {
        **settings_record(opts, settings),
        "tuning_history_length": config.history_length,
        "evaluation": "exact model, full memory"
        if exact_config.history_length is None
        else f"history {exact_config.history_length}",
        "tunables": objective.space.describe(),
        "aggregation": objective.aggregation,
        "n_scenarios_tuning": objective.n_scenarios,
        "gradient_sims": objective.gradient_sims,
        "n_held_out": opts.n_held_out,
        "held_out_seed": tu.HELD_OUT_SEED,
        "uncertainty": (
            {"identified": str(opts.identified)}
            if opts.identified
            else tu.robust_ranges(uncertainty=opts.uncertainty)
        ),  # fmt: skip
        "gradient_mode": objective.mode,
        "cost_model": tu.GRADIENT_COST,
        "rmsv_cap": opts.rmsv_cap,
        "chatter_weight": objective.chatter_weight,
    }


def run(args: argparse.Namespace) -> int | None:
    opts = options_from_args(args)
    every = opts.surface == tune_surfaces.ALL
    if not every and opts.surface not in fj.SURFACES:
        options.make_config(opts.surface)  # raises the ValueError naming Config.surface
    options.check_outputs({"--json": args.json})
    try:
        results = tune_surfaces.run_surfaces(opts) if every else run_tune(opts)
    except KeyboardInterrupt:
        print(
            f"\ninterrupted: the last checkpoint in {opts.directory()} is valid; "
            "continue with --resume",
            file=sys.stderr,
        )
        return 130
    directory = opts.directory()
    if every:
        print(tune_surfaces.format_table(results))
        print(f"wrote {directory / 'table3_tuned.json'}, {directory / 'table3_tuned.csv'}")
    else:
        print(format_table(results))
        print(
            f"wrote {directory / 'tune.json'}, {directory / 'convergence.png'}, "
            f"{directory / 'transients.png'}"
        )
    print("params files (for --params FILE): " + ", ".join(results["params_files"].values()))
    if args.json is not None:
        fj.write_json_atomic(args.json, results)
        print(f"wrote {args.json}")
    return None
