"""Monte Carlo robustness report: N seeded random scenarios of the true plant and the
environment, one ``flexjax.simulate_batch`` in checkpointed chunks.

Defaults (``flexjax robustness``): 1,000 scenarios, seed 0, PD^mu SMC with the observer;
k_e log-uniform in [10, 1000] N/m, v_e log-uniform in [0.1, 10] N s/m, payload m and
viscous friction v uniform within +-25 % and Coulomb friction Gamma_c within +-50 % of the
nominal values (the controller's nominal model stays at the preset). Prints mean, 95th
percentile and worst of e_p, e_f, RMSV, max |u| and the steady-force error |F_ss - F_d|
(``flexjax.summarize``: diverged scenarios are counted and left out of every statistic),
the fraction that regulates within +-2 % of F_d and the fraction that diverged. Writes:

* ``results/robustness.json``: the run, the summary and one row per scenario;
* ``results/robustness.csv``: the same rows;
* ``results/robustness_hist.png``: histograms of the four metrics;
* ``results/robustness_scatter.png``: steady-force error against k_e (log axes).

An interrupted run resumes from its checkpoint (finished chunks are kept); the checkpoint
is named after a fingerprint of the scenarios, the Config and flexjax's source, so a
changed run never reuses another's chunks, and it is removed once the report is written.
A corrupt checkpoint, or one of another run at an explicit ``--checkpoint`` path, is an
error naming it; ``--fresh`` starts over. Every output path is checked before sampling.

Several processes (``--local-processes N``, or ``--coordinator HOST:PORT --num-processes N
--process-id I`` on a cluster; docs/distributed.md) share the chunks of one run and give the
same numbers, bit for bit, as one process; each keeps its own checkpoint, process 0 prints
and writes the report.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import jax
import numpy as np

import flexjax as fj

from . import options
from .common import (
    RESULTS_DIR,
    RUN_METRIC_KEYS,
    config_record,
    metrics_dict,
    scenario,
    surface_tex,
    surface_text,
)

DEFAULT_N = 1000
DEFAULT_SEED = 0
DEFAULT_CHUNK = 100  # scenarios per compiled call (and per checkpoint)
DEFAULT_OUT = RESULTS_DIR / "robustness.json"
BAND = 0.02  # relative force band of "regulates"

# Default ranges: (low, high) absolute with a scale, or relative to the nominal value.
K_E = (10.0, 1000.0)  # N/m, log-uniform
V_E = (0.1, 10.0)  # N s/m, log-uniform
M_REL = (-0.25, 0.25)
V_REL = (-0.25, 0.25)
GAMMA_C_REL = (-0.5, 0.5)

STATS = (
    ("e_p_deg", "e_p [deg]"),
    ("e_f_N", "e_f [N]"),
    ("rmsv_V", "RMSV [V]"),
    ("u_max_V", "max |u| [V]"),
    ("force_error_N", "|F_ss - F_d| [N]"),
)
ROW_METRICS = RUN_METRIC_KEYS


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--n", type=options.count(1), default=DEFAULT_N, metavar="N",
        help=f"number of random scenarios (default: {DEFAULT_N})",
    )  # fmt: skip
    parser.add_argument(
        "--seed", type=options.count(0), default=DEFAULT_SEED,
        help="seed of the sampling, >= 0 (default: 0)",
    )  # fmt: skip
    options.add_surface(parser)
    ranges = parser.add_argument_group(
        "ranges (k_e, v_e log-uniform; m, v, Gamma_c uniform, relative to the nominal value)"
    )
    for option, default, text in (
        ("--k-e", K_E, "environment stiffness k_e [N/m]"),
        ("--v-e", V_E, "environment damping v_e [N s/m]"),
        ("--m-rel", M_REL, "payload m of the true plant, relative"),
        ("--v-rel", V_REL, "viscous friction v of the true plant, relative"),
        ("--gamma-c-rel", GAMMA_C_REL, "Coulomb friction Gamma_c of the true plant, relative"),
    ):
        ranges.add_argument(
            option, type=float, nargs=2, default=list(default), metavar=("LOW", "HIGH"),
            help=f"{text} (default: {default[0]:g} {default[1]:g})",
        )  # fmt: skip
    ranges.add_argument(
        "--range", nargs="+", action="append", default=[], metavar="ARG",
        help="sample another parameter: PATH LOW HIGH [log], e.g. --range impedance.k_e_star "
        "5 20 (repeatable; a PATH of the defaults replaces its range)",
    )  # fmt: skip
    for option, kind, default, metavar, text in (
        ("--chunk-size", options.count(1), DEFAULT_CHUNK, "N",
         f"scenarios per compiled call and per checkpoint (default: {DEFAULT_CHUNK})"),
        ("--checkpoint", str, "auto", "PATH|auto|none",
         "NPZ of finished chunks: auto (default: fingerprinted, beside --out, removed after "
         "success), a path (kept), or none"),
        ("--out", Path, DEFAULT_OUT, "PATH",
         f"JSON to write; the CSV and the PNGs go beside it (default: {DEFAULT_OUT})"),
    ):  # fmt: skip
        parser.add_argument(option, type=kind, default=default, metavar=metavar, help=text)
    parser.add_argument(
        "--fresh", action="store_true",
        help="start over: discard the chunks of an existing checkpoint (default: resume)",
    )  # fmt: skip
    options.add_horizon(parser)
    parser.add_argument("--no-progress", action="store_true", help="no progress line")
    options.add_run_options(parser)
    options.add_params(parser, options.VARIED)
    options.add_processes(parser)


def run(args: argparse.Namespace) -> int | None:
    params, path = options.loaded_params(args)
    ranges = default_ranges(
        params, k_e=args.k_e, v_e=args.v_e, m_rel=args.m_rel, v_rel=args.v_rel,
        gamma_c_rel=args.gamma_c_rel,
    )  # fmt: skip
    ranges.update(extra_range(spec) for spec in args.range)
    checkpoint = None if args.checkpoint.lower() == "none" else args.checkpoint
    files = report_files(args.out)
    options.check_outputs({"--out" if f == args.out else f"--out (its {f.name})": f for f in files})
    if checkpoint not in (None, "auto"):
        fj.check_checkpoint(checkpoint, what="--checkpoint")
    options.make_config(args.surface, horizon=args.horizon, **options.run_options(args))
    launched = options.join_processes(args)  # the options are checked: start the processes
    if launched is not None:
        return launched
    data = run_robustness(
        args.n, seed=args.seed, surface=args.surface, ranges=ranges,
        chunk_size=args.chunk_size, checkpoint=checkpoint, fresh=args.fresh,
        progress=not args.no_progress, out=args.out, horizon=args.horizon,
        params=params, params_file=path, **options.run_options(args),
    )  # fmt: skip
    if fj.is_main_process():
        print(format_summary(data))
    return None


def extra_range(spec: Sequence[str]) -> tuple[str, tuple]:
    """``--range PATH LOW HIGH [log]`` as ``(path, (low, high[, "log"]))``."""
    if len(spec) not in (3, 4) or (len(spec) == 4 and spec[3] != "log"):
        raise ValueError(f"--range {' '.join(spec)}; allowed: PATH LOW HIGH [log]")
    try:
        low, high = float(spec[1]), float(spec[2])
    except ValueError:
        raise ValueError(f"--range {' '.join(spec)}: LOW and HIGH must be numbers") from None
    return spec[0], ((low, high, "log") if len(spec) == 4 else (low, high))


def default_ranges(
    params: fj.Params | None = None,
    *,
    k_e: Sequence[float] = K_E,
    v_e: Sequence[float] = V_E,
    m_rel: Sequence[float] = M_REL,
    v_rel: Sequence[float] = V_REL,
    gamma_c_rel: Sequence[float] = GAMMA_C_REL,
) -> dict[str, tuple]:
    """The ``fj.sample`` ranges of the report: k_e, v_e log-uniform (absolute); m, v,
    Gamma_c uniform, relative to ``params`` (default: the paper preset)."""
    params = fj.preset("paper") if params is None else params
    return {
        "environment.k_e": (float(k_e[0]), float(k_e[1]), "log"),
        "environment.v_e": (float(v_e[0]), float(v_e[1]), "log"),
        "plant.m": fj.relative_range(params, "plant.m", *m_rel),
        "plant.v": fj.relative_range(params, "plant.v", *v_rel),
        "plant.gamma_c": fj.relative_range(params, "plant.gamma_c", *gamma_c_rel),
    }


def column_names(paths: Sequence[str]) -> dict[str, str]:
    """Row column of each sampled path: its field name, or the path where that is taken."""
    fields = [p.split(".", 1)[1] for p in paths]
    return {p: f if fields.count(f) == 1 else p for p, f in zip(paths, fields)}


def source_files() -> dict[str, bytes]:
    """flexjax's source, file by file (a changed simulator never reuses a checkpoint)."""
    root = Path(fj.__file__).parent
    return {str(path.relative_to(root)): path.read_bytes() for path in root.rglob("*.py")}


def fingerprint(batch: fj.Batch, config: fj.Config, params: fj.Params, chunk: int) -> str:
    """A hash of everything the checkpointed chunks depend on."""
    return fj.fingerprint(fj.__version__, source_files(), config, chunk, params, dict(batch.values))


def run_robustness(
    n: int = DEFAULT_N,
    *,
    seed: int = DEFAULT_SEED,
    surface: str = "pd_mu",
    ranges: Mapping[str, Sequence] | None = None,
    dtype: str = "float64",
    chunk_size: int | None = DEFAULT_CHUNK,
    checkpoint: str | Path | None = "auto",
    fresh: bool = False,
    progress: bool = True,
    out: str | Path = DEFAULT_OUT,
    plots: bool = True,
    params: fj.Params | None = None,
    params_file: str | None = None,
    **run_options,
) -> dict:
    """Sample, simulate, summarise and write the report; returns the JSON data.

    Args:
        n, seed: number of scenarios and the seed of ``fj.sample``.
        ranges: ``{parameter path: (low, high) | (low, high, "log")}`` (default:
            :func:`default_ranges`); any flexjax parameter path may be sampled.
        chunk_size: scenarios per compiled call and per checkpoint, >= 1 (None: all).
        checkpoint: ``"auto"`` (a fingerprinted file beside ``out``, removed after
            success), a path (kept), or None (no checkpoint).
        fresh: discard the checkpoint's chunks instead of resuming from them.
        out: the JSON path; the CSV and the PNGs are written beside it (:func:`report_files`;
            checked before sampling).
        params, params_file: the scenario (default: the paper preset), the file it came from.
        run_options: ``observer``, ``history_length``, ``horizon``, ``base`` (make_config).

    With several processes (``jax.distributed``) every process calls this with the same
    arguments and gets the data; only process 0 writes the files.
    """
    out = Path(out)
    for path in report_files(out, plots=plots):
        fj.check_output_file(path, what="out" if path == out else f"out's {path.name}")
    whole = isinstance(chunk_size, (int, np.integer)) and not isinstance(chunk_size, bool)
    if chunk_size is not None and not (whole and chunk_size >= 1):
        raise ValueError(f"chunk_size = {chunk_size!r}; allowed: an integer >= 1, or None (all)")
    params = scenario(params, dtype)
    ranges = default_ranges(params) if ranges is None else dict(ranges)
    config = options.make_config(surface, dtype=dtype, **run_options)
    batch = fj.sample(params, ranges, n, seed=seed)
    chunk = n if chunk_size is None else min(int(chunk_size), n)
    auto = checkpoint == "auto"
    if auto:
        key = fingerprint(batch, config, params, chunk)
        checkpoint = out.parent / f".{out.stem}-{key}.ckpt.npz"
    result = fj.simulate_batch(
        batch,
        config,
        chunk_size=chunk,
        progress=progress,
        checkpoint=None if checkpoint is None else str(checkpoint),
        fresh=fresh,
    )
    F_d = float(params.impedance.F_d)
    summary = fj.summarize(result.metrics, F_d=F_d, band=BAND)
    rows = scenario_rows(batch, result.metrics, F_d)
    data = {
        "run": {
            "n": n,
            "seed": seed,
            **config_record(config),
            "chunk_size": chunk,
            "F_d_N": F_d,
            "band": BAND,
            "ranges": {k: list(v) for k, v in ranges.items()},
            "columns": column_names(list(batch.values)),
            **options.params_record(params_file),
        },
        "summary": summary,
        "scenarios": rows,
    }
    if fj.is_main_process():
        files = write_report(data, out, plots=plots)
    else:
        files = report_files(out, plots=plots)
    data["files"] = [str(f) for f in files]
    if auto and checkpoint is not None:
        fj.sync_processes("robustness: report written")  # then no chunk is needed again
        fj.process_checkpoint(checkpoint).unlink(missing_ok=True)
    return data


def scenario_rows(batch: fj.Batch, metrics: fj.Metrics, F_d: float) -> list[dict]:
    """One row per scenario: index, sampled values, metrics, force error, regulates."""
    names = column_names(list(batch.values))
    rows = []
    for i in range(batch.size):
        row = {"index": i}
        row.update({names[p]: float(v[i]) for p, v in batch.values.items()})
        row.update(metrics_dict(jax.tree.map(lambda a, i=i: a[i], metrics), ROW_METRICS))
        diverged = row["status"] == "diverged"
        error = abs(row["f_steady_N"] - F_d)
        row["force_error_N"] = None if diverged else error
        row["regulates"] = (not diverged) and error <= BAND * F_d
        rows.append(row)
    return rows


def report_files(out: Path, *, plots: bool = True) -> list[Path]:
    """The report's files: the JSON ``out``, the CSV and (``plots``) the two PNGs beside it."""
    files = [out, out.with_suffix(".csv")]
    if plots:
        files += [out.with_name(out.stem + "_hist.png"), out.with_name(out.stem + "_scatter.png")]
    return files


def write_report(data: Mapping, out: Path, *, plots: bool = True) -> list[Path]:
    """The JSON, the CSV and (``plots``) the two PNGs; returns their paths."""
    files = report_files(out, plots=plots)
    if plots:
        plot_histograms(data, files[2])
        plot_scatter(data, files[3])
    write_csv(files[1], data["scenarios"])
    fj.write_json_atomic(out, {**data, "files": [str(f) for f in files]})
    return files


def write_csv(path: Path, rows: Sequence[Mapping]) -> Path:
    with fj.atomic_path(path) as tmp, open(tmp, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        for row in rows:
            writer.writerow(
                {k: "" if v is None or (isinstance(v, float) and not math.isfinite(v)) else v
                 for k, v in row.items()}
            )  # fmt: skip
    return path


# ---------------------------------------------------------------------------------------
# Figures
# ---------------------------------------------------------------------------------------
def _valid(rows, key) -> np.ndarray:
    values = [r[key] for r in rows if r["status"] != "diverged" and r[key] is not None]
    values = np.asarray(values, dtype=float)
    return values[np.isfinite(values)]


def plot_histograms(data: Mapping, path: Path) -> Path:
    """Histograms of e_p, e_f, RMSV and |F_ss - F_d| over the non-diverged scenarios."""
    import matplotlib.pyplot as plt

    from .style import FIGSIZE, STYLE, save_figure

    rows, summary = data["scenarios"], data["summary"]
    panels = (
        ("e_p_deg", "(a) Position error $e_p$", r"$e_p$ [deg]"),
        ("e_f_N", "(b) Force error $e_f$", r"$e_f$ [N]"),
        ("rmsv_V", "(c) RMS voltage", "RMSV [V]"),
        ("force_error_N", "(d) Steady-force error", r"$|F_{ss} - F_d|$ [N]"),
    )
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(2, 2, figsize=FIGSIZE, layout="constrained")
        for ax, (key, title, xlabel) in zip(axes.flat, panels):
            values = _valid(rows, key)
            positive = values[values > 0]
            log = positive.size > 0 and positive.max() / max(positive.min(), 1e-300) > 300
            if log:
                bins = np.geomspace(positive.min(), positive.max(), 40)
                ax.set_xscale("log")
                values = positive
            else:
                bins = 40
            ax.hist(values, bins=bins, color="#0072B2", alpha=0.85, edgecolor="white", lw=0.3)
            stats = summary[key]
            for name, ls in (("mean", "--"), ("p95", ":")):
                if stats[name] is not None and (not log or stats[name] > 0):
                    ax.axvline(stats[name], color="k", ls=ls, lw=0.9, label=f"{name}")
            if key == "force_error_N":
                band = BAND * data["run"]["F_d_N"]
                ax.axvline(band, color="#D55E00", lw=1.0, label=f"±{BAND:.0%} of $F_d$")
            ax.set_title(title, loc="left", fontweight="bold")
            ax.set_xlabel(xlabel)
            ax.set_ylabel("scenarios")
            ax.legend(frameon=True, framealpha=0.85, edgecolor="none", loc="best")
        fig.suptitle(_title(data), fontsize=9)
    return save_figure(fig, path)


OUTCOME_STYLE = {
    "regulates": dict(color="#009E73", marker="o", label="regulates (±{band})"),
    "off": dict(color="#0072B2", marker="^", label="ok, outside ±{band}"),
    "saturated": dict(color="#E69F00", marker="s", label="saturated"),
    "diverged": dict(color="#D55E00", marker="x", label="diverged (not in statistics)"),
}


def plot_scatter(data: Mapping, path: Path) -> Path:
    """Steady-force error against k_e (log x, log y), by outcome; diverged on top."""
    import matplotlib.pyplot as plt

    from .style import STYLE, save_figure

    rows = data["scenarios"]
    column = data["run"]["columns"].get("environment.k_e")
    if column is None:
        raise ValueError("the scatter needs k_e among the sampled parameters")
    band = BAND * data["run"]["F_d_N"]
    groups: dict[str, list] = {k: [] for k in OUTCOME_STYLE}
    for r in rows:
        if r["status"] == "diverged":
            groups["diverged"].append(r)
        elif r["status"] == "saturated":
            groups["saturated"].append(r)
        else:
            groups["regulates" if r["regulates"] else "off"].append(r)
    errors = [r["force_error_N"] for r in rows if r["force_error_N"] is not None]
    floor = max(min([e for e in errors if e > 0], default=1e-4) / 2, 1e-9)
    top = max(errors, default=1.0) * 3
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(figsize=(7.2, 3.6), layout="constrained")
        for name, group in groups.items():
            if not group:
                continue
            style = dict(OUTCOME_STYLE[name])
            label = style.pop("label").format(band=f"{BAND:.0%}") + f": {len(group)}"
            x = [r[column] for r in group]
            if name == "diverged":
                y = [top] * len(group)
            else:
                y = [max(r["force_error_N"], floor) for r in group]
            ax.scatter(x, y, s=10, lw=0.8, alpha=0.8, label=label, **style)
        ax.axhline(band, color="k", lw=0.8, ls="--")
        ax.annotate(
            f"±{BAND:.0%} of $F_d$ = {band:g} N", xy=(1.0, band),
            xycoords=("axes fraction", "data"), xytext=(-2, 2), textcoords="offset points",
            ha="right", va="bottom", fontsize=6.5, color="0.3",
        )  # fmt: skip
        if groups["diverged"]:
            ax.annotate(
                "diverged", xy=(0.0, top), xycoords=("axes fraction", "data"), xytext=(2, 4),
                textcoords="offset points", fontsize=6.5, color="#D55E00",
            )  # fmt: skip
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(r"environment stiffness $k_e$ [N/m]")
        ax.set_ylabel(r"steady-force error $|F_{ss} - F_d|$ [N]")
        ax.set_title("Steady-force error against the environment stiffness", loc="left",
                     fontweight="bold")  # fmt: skip
        ax.legend(frameon=False, loc="upper right", fontsize=7)
        fig.suptitle(_title(data), fontsize=9)
    return save_figure(fig, path)


def _title(data: Mapping) -> str:
    run = data["run"]
    n_div = data["summary"]["n_diverged"]
    return (
        f"Monte Carlo, {run['n']} scenarios (seed {run['seed']}), "
        f"{surface_tex(run['surface'])} SMC, "
        f"observer {'on' if run['observer'] else 'off'}; {n_div} diverged (left out)"
    )


# ---------------------------------------------------------------------------------------
# Text
# ---------------------------------------------------------------------------------------
def format_summary(data: Mapping) -> str:
    """The printed report: ranges, the statistics table, fractions, files."""
    run, s = data["run"], data["summary"]
    lines = [
        f"Monte Carlo robustness: {run['n']} scenarios, seed {run['seed']}, "
        f"{surface_text(run['surface'])} SMC, observer "
        f"{'on' if run['observer'] else 'off'}, {run['dtype']}, t_f = {run['horizon_s']:g} s",
        "ranges: "
        + "; ".join(
            f"{k} {v[0]:.4g}-{v[1]:.4g}{' (log-uniform)' if len(v) > 2 else ''}"
            for k, v in run["ranges"].items()
        ),
        f"{'':<18}{'mean':>10}{'p95':>10}{'worst':>10}",
    ]
    for key, label in STATS:
        stats = s[key]
        cells = "".join(
            f"{stats[n]:>10.4f}" if stats[n] is not None else f"{'-':>10}"
            for n in ("mean", "p95", "worst")
        )
        lines.append(f"{label:<18}{cells}")
    n_valid = s["n"] - s["n_diverged"]
    lines += [
        f"statistics over the {n_valid} non-diverged scenarios ({s['n_diverged']} diverged "
        "are counted, not averaged)",
        f"regulating within ±{s['band']:.0%} of F_d: {s['fraction_regulating']:.1%} "
        f"({round(s['fraction_regulating'] * s['n'])}/{s['n']})",
        f"diverged: {s['fraction_diverged']:.1%} ({s['n_diverged']}/{s['n']}); "
        f"saturated: {s['n_saturated']}/{s['n']}",
    ]
    lines += [f"wrote {f}" for f in data.get("files", [])]
    return "\n".join(lines)


def load(path: str | Path) -> dict:
    return json.loads(Path(path).read_text())
