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

import numpy as np

import flexjax as fj
import tuning as tu

from . import options


def configs(surface: str, history_length: int | None, smoothing: bool) -> tuple:
    """(the exact Config results are reported on: full memory; the tuning Config: GL history
    ``history_length``, the smoothed model with ``smoothing``) of ``surface``."""
    exact = options.make_config(surface)
    config = options.make_config(surface, history_length=history_length)
    return exact, tu.smoothed(config) if smoothing else config


def objective_of(opts, space: tu.Space, base: fj.Params, config: fj.Config) -> tu.Objective:
    """J of ``opts.mode`` (the Options of ``flexjax tune``): the nominal scenario, or the
    seeded training batch of ``opts.n_train`` scenarios (robust)."""
    if opts.mode == "nominal":
        params = base
    else:
        ranges = tu.robust_ranges(base, opts.uncertainty)
        params = tu.training_batch(base, opts.n_train, seed=opts.seed, ranges=ranges).params
    return tu.Objective(space, config, params, aggregation=opts.aggregation, rmsv_cap=opts.rmsv_cap)


def settings_record(opts, settings: tu.Settings) -> dict:
    """How ``opts`` (the Options of ``flexjax tune``) tunes: the first keys of a run's record."""
    return {
        "mode": opts.mode,
        "surface": opts.surface,
        "optimizer": opts.optimizer,
        "iterations": opts.iters,
        "learning_rate": opts.learning_rate,
        "schedule": settings.schedule,
        "seed": opts.seed,
        "smoothing": opts.smoothing,
    }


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
