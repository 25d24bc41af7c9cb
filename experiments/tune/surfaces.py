"""``flexjax tune --surface all``: the method of ``flexjax tune`` (``--method``, default the
quasi-Newton search) tunes each of the four sliding surfaces with the same settings, and Table III
is printed with, per surface, the metrics of Table II's gains, of the tuned gains and the
paper's numbers side by side (nominal scenario, exact model, full memory).

Each surface tunes the gains it has (:data:`TUNABLES`): PD and PID have no fractional order,
hence no mu; PID and PI^lambda D^mu add S_i, PI^lambda D^mu also lambda (``--extras`` adds
more). The baselines do not run (they compare methods on one surface: ``flexjax tune
--surface S``), and the default run is short (:data:`DEFAULT_BUDGET` simulations per surface).
Writes into ``--out-dir`` (default ``results/tune/<mode>_all``): ``table3_tuned.json`` and
``table3_tuned.csv`` (one row per surface), ``params_<surface>.json`` (the tuned gains and the
exact Config they are reported on, for ``--params`` of the other commands) and
``checkpoint_<surface>.npz`` (``--resume``). The tuned metrics are those of the params file
as :func:`flexjax.load_json` reads it: ``flexjax table3 --params params_pd.json --surfaces
pd`` prints the same numbers.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import NamedTuple

import flexjax as fj
import tuning as tu

from .. import options
from ..common import METRIC_KEYS, PAPER_TABLE3, enable_x64, metrics_dict, surface_text
from .setup import (
    configs,
    method_of,
    objective_of,
    params_data,
    run_method,
    settings_record,
    tuned_params,
    write_csv,
    write_params,
)

ALL = "all"  # the --surface value that tunes every surface
DEFAULT_BUDGET = 512  # simulations per surface unless --budget
TUNABLES = {
    "pd": ("S_p", "S_d", "k_s", "k_st", "L"),
    "pid": ("S_p", "S_d", "k_s", "k_st", "L", "S_i"),
    "pd_mu": ("S_p", "S_d", "mu", "k_s", "k_st", "L"),
    "pi_lambda_d_mu": ("S_p", "S_d", "mu", "k_s", "k_st", "L", "S_i", "lam"),
}
# the tunables only some surfaces read (the others ignore them): which
USED_BY = {
    "mu": ("pd_mu", "pi_lambda_d_mu"),
    "lam": ("pi_lambda_d_mu",),
    "S_i": ("pid", "pi_lambda_d_mu"),
}


def check_extras(surface: str, extras) -> None:
    """``ValueError`` naming the extras that ``surface`` (or, for ``all``, one of the
    surfaces) does not use, and the surfaces that do."""
    surfaces = list(TUNABLES) if surface == ALL else [surface]
    for name in extras:
        idle = [s for s in surfaces if name in USED_BY and s not in USED_BY[name]]
        if idle:
            users = ", ".join(USED_BY[name])
            raise ValueError(
                f"--extras {name}: the {idle[0]} surface does not use it (only {users} do); "
                f"allowed: tunables every surface tuned reads"
            )


# Table III's metrics (key, column title) and the three gain sources beside each other.
METRICS = (("e_p_deg", "e_p [deg]"), ("e_f_N", "e_f [N]"), ("rmse", "RMSE"), ("rmsv_V", "RMSV [V]"))
SOURCES = ("table2", "tuned", "paper")
SOURCE_TEXT = {"table2": "II", "tuned": "tuned", "paper": "paper"}
TABLE = "table3_tuned"


def outputs() -> tuple[str, ...]:
    """The files of a run in ``--out-dir`` (checkpoints aside)."""
    return (f"{TABLE}.json", f"{TABLE}.csv", *(f"params_{s}.json" for s in TUNABLES))


def checkpoint(directory: Path, surface: str) -> Path:
    return Path(directory) / f"checkpoint_{surface}.npz"


def check_directory(directory: Path) -> None:
    """``ValueError`` naming ``--out-dir`` unless every file of the run can be written."""
    options.check_folder(directory, outputs(), what="--out-dir")
    for surface in TUNABLES:
        path = checkpoint(directory, surface)
        fj.check_checkpoint(path, what=f"--out-dir ({path.name})")


class Plan(NamedTuple):
    """One surface's tuning run."""

    space: tu.Space
    objective: tu.Objective
    z0: object  # Table II's z
    exact: fj.Config  # the Config the results are reported on (full memory)
    config: fj.Config  # the tuning Config


def plan(opts, surface: str, base: fj.Params) -> Plan:
    """The run of ``surface`` with the settings of ``opts`` (the Options of ``flexjax tune``)."""
    history = dataclasses.replace(opts, surface=surface).tuning_history()
    exact, config = configs(surface, history, opts.smoothing)
    space = tu.Space.create(
        TUNABLES[surface], extras=opts.extras, dt=config.dt, tie_L=not opts.split_L
    )
    return Plan(
        space, objective_of(opts, space, base, config), space.from_params(base), exact, config
    )


def run_surfaces(opts) -> dict:
    """Tune every surface of :data:`TUNABLES` with the settings of ``opts`` (the Options of
    ``flexjax tune``), write the files; returns what ``table3_tuned.json`` holds. The folder
    and (``resume``) the checkpoints are checked before any tuning."""
    enable_x64()
    directory = opts.directory()
    check_directory(directory)
    base = fj.preset("paper")
    plans = {surface: plan(opts, surface, base) for surface in TUNABLES}
    methods = {surface: method_of(opts, p.objective) for surface, p in plans.items()}
    if opts.resume:
        for surface, p in plans.items():
            path = checkpoint(directory, surface)
            tu.check_checkpoint(path, p.objective, p.z0, methods[surface])
    directory.mkdir(parents=True, exist_ok=True)
    rows, tuned = [], {}
    for surface, p in plans.items():
        result = run_method(opts, p.objective, p.z0, checkpoint(directory, surface), surface)
        params = tuned_params(p.space, result.z, base)
        path = write_params(directory / f"params_{surface}.json", params, p.exact)
        loaded = fj.params_from_dict(params_data(params, p.exact)["params"])  # the file's
        metrics = {"table2": evaluate(base, p.exact), "tuned": evaluate(loaded, p.exact)}
        rows.append(table_row(surface, metrics, result))
        tuned[surface] = {
            "tunables": p.space.describe(),
            "values": p.space.values_float(result.z),
            "tuning_history_length": p.config.history_length,
            "stopped": result.stopped,
            "params_file": str(path),
        }
    data = {"run": run_record(opts, methods["pd_mu"]), "rows": rows, "tuned": tuned}
    data["params_files"] = {surface: t["params_file"] for surface, t in tuned.items()}
    fj.write_json_atomic(directory / f"{TABLE}.json", data)
    write_csv(directory / f"{TABLE}.csv", rows)
    return data


def evaluate(params: fj.Params, config: fj.Config) -> dict:
    """Table III's metrics of one run (:func:`experiments.paper.table3.run_table3`'s row)."""
    return metrics_dict(fj.simulate(params, config, series=False).metrics, METRIC_KEYS)


def table_row(surface: str, metrics: dict, result) -> dict:
    """One flat row (JSON and CSV): per metric Table II's, the tuned and the paper's value,
    J = RMSE + RMSV, the tuned run's status, iterations, simulations and wall time."""
    sources = {**metrics, "paper": PAPER_TABLE3.get(surface, {})}
    row = {"surface": surface}
    for key, _ in METRICS:
        row.update({f"{key}_{s}": sources[s].get(key) for s in SOURCES})
    for s in ("table2", "tuned"):
        row[f"J_{s}"] = metrics[s]["rmse"] + metrics[s]["rmsv_V"]
    row["status_tuned"] = metrics["tuned"]["status"]
    row.update(steps=result.n_steps, n_sims=result.n_sims, wall_s=result.wall_s)
    return row


def run_record(opts, method) -> dict:
    """The settings every surface was tuned with (``table3_tuned.json``'s ``run``)."""
    return {
        **settings_record(opts, method),
        "extras": list(opts.extras),
        "rmsv_cap": opts.rmsv_cap,
        "n_train": opts.n_train if opts.mode == "robust" else None,
        "uncertainty": opts.uncertainty if opts.mode == "robust" else None,
        "evaluation": "nominal scenario, exact model, full memory",
    }


def _cell(value, width: int = 7) -> str:
    return f"{'-':>{width}}" if value is None else f"{value:>{width}.4f}"


def format_table(data: dict) -> str:
    """Table III: per surface and metric Table II's gains, the tuned gains and the paper."""
    run = data["run"]
    block = len(SOURCES) * 8 - 1
    lines = [
        f"flexjax tune --surface all: {run['mode']}, {run['method']} "
        f"({run['budget']} simulations per surface)"
        f"{', smoothed model' if run['smoothing'] else ''}; evaluated on the "
        f"{run['evaluation']}",
        "Table III: Table II's gains (II), the tuned gains and the paper's numbers; e_p in "
        "deg, e_f in N, RMSE = e_p + e_f, RMSV in V, J = RMSE + RMSV",
        "",
        f"{'surface':<16}" + "".join(f"{title:^{block}} | " for _, title in METRICS)
        + f"{'J':^15} | {'steps':>5} {'sims':>5}",
        f"{'':<16}" + f"{' '.join(f'{SOURCE_TEXT[s]:>7}' for s in SOURCES)} | " * len(METRICS)
        + f"{'II':>7} {'tuned':>7} |",
    ]  # fmt: skip
    for row in data["rows"]:
        cells = "".join(
            " ".join(_cell(row[f"{key}_{s}"]) for s in SOURCES) + " | " for key, _ in METRICS
        )
        lines.append(
            f"{surface_text(row['surface']):<16}{cells}{_cell(row['J_table2'])} "
            f"{_cell(row['J_tuned'])} | {row['steps']:>5} {row['n_sims']:>5}"
            + ("" if row["status_tuned"] == "ok" else f"  {row['status_tuned']}")
        )
    lines.append(
        "The paper's RMSV (2.04-2.08 V) is out of reach in SI units (flexjax table3); "
        "steps: iterations or populations, sims: simulations charged."
    )
    for surface, tuned in data["tuned"].items():
        values = ", ".join(f"{k} = {v:.4g}" for k, v in tuned["values"].items())
        lines.append(f"tuned {surface_text(surface)}: {values}")
    return "\n".join(lines)
