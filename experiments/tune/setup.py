"""The pieces of a tuning run that ``flexjax tune`` and ``flexjax tune --surface all`` share:
the two Configs of a surface, the objective of a mode, the params files and the CSV files.

A params file is what :func:`flexjax.load_json` reads and ``--params FILE`` of ``flexjax
simulate``, ``table3``, ``fig7``-``fig12`` and ``robustness`` takes: ``{"params":
flexjax.params_to_dict(params), "config": flexjax.config_to_dict(config)}``, the config
being the exact, full-memory one the tuned gains are reported on.
"""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np

import flexjax as fj
import tuning as tu

from .. import options

METHODS = ("quasi-newton", "gradient-cma-es", "guided", "gradient")  # the first is the default
DEFAULT_METHOD = METHODS[0]  # the tuning study's winner (docs/tuning.md)
METHOD_TEXT = {
    "gradient-cma-es": "gradient CMA-ES",
    "guided": "guided search",
    "quasi-newton": "quasi-Newton search",
    "gradient": "gradient",
}


def configs(surface: str, history_length: int | None, smoothing: bool) -> tuple:
    """(the exact Config results are reported on: full memory; the tuning Config: full memory
    in O(1) per step (``fractional="soe"``) or a GL history of ``history_length`` samples,
    the smoothed model with ``smoothing``) of ``surface``."""
    exact = options.make_config(surface)
    config = options.make_config(surface, history_length=history_length)
    if history_length is None:
        config = config.replace(fractional="soe")
    return exact, tu.smoothed(config) if smoothing else config


class Tuned(NamedTuple):
    """What one tuning run found, whichever method ran it."""

    z: object
    J: float
    n_sims: int
    history: list
    wall_s: float
    n_steps: int  # gradient iterations, or populations
    n_gradients: int
    stopped: str
    method: str


def method_of(opts, objective: tu.Objective):
    """The method of ``opts.method`` (``tune``'s Options): a ``tuning.search`` method, or the
    ``tuning.Settings`` of the plain gradient (``--optimizer``; iterations: ``--iters``, else
    as many as the budget pays for)."""
    if opts.method == "gradient-cma-es":
        lines = max(1, opts.popsize // 4)  # 4 of 16, as in the tuning study
        return tu.GradientCMAES(popsize=opts.popsize, n_line=lines, seed=opts.seed)
    if opts.method in ("guided", "quasi-newton"):
        memory = tu.QUASI_NEWTON_MEMORY if opts.method == "quasi-newton" else 0
        return tu.GuidedSearch(
            popsize=opts.popsize, n_line=opts.popsize // 2, seed=opts.seed, memory=memory
        )
    per = objective.gradient_sims
    iters = opts.iters if opts.iters is not None else max(opts.budget // per, 1)
    return tu.Settings(optimizer=opts.optimizer, iters=iters, learning_rate=opts.learning_rate)


def run_method(opts, objective: tu.Objective, z0, checkpoint: Path, label: str) -> Tuned:
    """Tune with ``opts.method`` from ``z0`` (checkpointed; ``opts.resume`` continues)."""
    method = method_of(opts, objective)
    start = dict(checkpoint=checkpoint, resume=opts.resume, progress=opts.progress)
    if isinstance(method, tu.Settings):
        r = tu.optimize(objective, z0, method, label=label, **start)
        return Tuned(r.z, r.J, r.n_sims, r.history, r.wall_s, r.n_iters, r.n_iters, r.stopped,
                     opts.method)  # fmt: skip
    r = tu.search(objective, z0, opts.budget, method, **start)
    return tuned_of(r, method, objective, opts.method)


def tuned_of(r: tu.SearchResult, method, objective: tu.Objective, name: str) -> Tuned:
    """The ``Tuned`` of a search run ``r`` of ``method`` (its gradients: what it spent
    beyond its populations, over the gradient's price)."""
    grads = (r.n_sims - len(r.history) * method.popsize * objective.n_scenarios) // max(
        objective.gradient_sims, 1
    )
    return Tuned(r.z, r.J, r.n_sims, r.history, r.wall_s, len(r.history), int(grads), "budget",
                 name)  # fmt: skip


def arm_of(opts) -> tuple[fj.Params, fj.IdentifiedArm | None]:
    """The arm ``flexjax tune`` tunes: the preset, a --params file's or an identified one
    (``ValueError`` naming the file, before any work)."""
    if opts.identified is not None:
        arm = fj.load_identified(opts.identified)
        return arm.params, arm
    if opts.params_file is not None:
        return fj.load_json(opts.params_file)[0], None
    return fj.preset("paper"), None


def held_out_of(opts, base: fj.Params, arm: fj.IdentifiedArm | None) -> fj.Batch:
    """The held-out batch: the fixed ranges' (seed ``tu.HELD_OUT_SEED``), or drawn from the
    identified arm with that seed."""
    if arm is not None:
        return arm.sample(opts.n_held_out, seed=tu.HELD_OUT_SEED)
    return tu.held_out_batch(base, opts.n_held_out, ranges=tu.robust_ranges(base, opts.uncertainty))


def training_of(opts, base: fj.Params, arm: fj.IdentifiedArm | None) -> fj.Batch:
    """The training batch of robust mode (seed ``opts.seed``): the fixed ranges', or drawn
    from the identified arm."""
    if arm is not None:
        if opts.seed == tu.HELD_OUT_SEED:
            raise ValueError(f"--seed {opts.seed} is the held-out seed; allowed: any other")
        return arm.sample(opts.n_train, seed=opts.seed)
    ranges = tu.robust_ranges(base, opts.uncertainty)
    return tu.training_batch(base, opts.n_train, seed=opts.seed, ranges=ranges)


def objective_of(opts, space: tu.Space, base: fj.Params, config: fj.Config,
                 arm: fj.IdentifiedArm | None = None) -> tu.Objective:  # fmt: skip
    """J of ``opts.mode`` (the Options of ``flexjax tune``): the nominal scenario, or the
    seeded training batch of ``opts.n_train`` scenarios (robust; drawn from ``arm``, an
    identified arm, where given)."""
    if opts.mode == "nominal":
        params = base
    else:
        params = training_of(opts, base, arm).params
    return tu.Objective(
        space, config, params, aggregation=opts.aggregation, rmsv_cap=opts.rmsv_cap,
        chatter_weight=opts.chatter_weight,
    )  # fmt: skip


def settings_record(opts, method) -> dict:
    """How ``opts`` (the Options of ``flexjax tune``) tunes: the first keys of a run's record."""
    record = {
        "mode": opts.mode,
        "surface": opts.surface,
        "method": opts.method,
        "budget": opts.budget,
        "seed": opts.seed,
        "smoothing": opts.smoothing,
        **({"params_file": opts.params_file} if opts.params_file else {}),
        **({"identified": str(opts.identified)} if opts.identified else {}),
    }
    if isinstance(method, tu.Settings):
        record.update(
            optimizer=opts.optimizer, iterations=method.iters,
            learning_rate=opts.learning_rate, schedule=method.schedule,
        )  # fmt: skip
    else:
        record["settings"] = {k: v for k, v in vars(method).items() if not k.startswith("_")}
    return record


def tuned_params(space: tu.Space, z, base: fj.Params) -> fj.Params:
    """``base`` with the tunables of ``space`` set from ``z`` (what the reports evaluate)."""
    return space.apply(np.asarray(z, dtype=np.float64), base)


def params_data(params: fj.Params, config: fj.Config) -> dict:
    """The content of a params file (:func:`flexjax.load_json` reads it back)."""
    return {"params": fj.params_to_dict(params), "config": fj.config_to_dict(config)}


def write_params(path: str | os.PathLike, params: fj.Params, config: fj.Config) -> Path:
    """Write the params file of ``params`` and ``config`` atomically; returns its path."""
    return fj.write_json_atomic(path, params_data(params, config))


def write_csv(path: str | os.PathLike, rows: Sequence[Mapping]) -> Path:
    """Write ``rows`` (dicts with the same keys) as CSV atomically; returns its path."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return fj.write_text_atomic(path, buf.getvalue())
