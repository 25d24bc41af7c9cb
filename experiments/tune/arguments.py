"""The options of ``flexjax tune``: :class:`Options` (checked when made), the command-line
arguments that give them, and the Options of parsed arguments."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np

import tuning as tu

from .. import options
from ..common import RESULTS_DIR
from . import surfaces as tune_surfaces
from .setup import DEFAULT_METHOD, METHODS

MODES = ("nominal", "robust")
# Options fields that count (command-line option, smallest value).
COUNTS = {
    "iters": ("--iters", 1), "n_train": ("--n-train", 1), "n_held_out": ("--n-held-out", 1),
    "popsize": ("--popsize", 2), "seed": ("--seed", 0), "budget": ("--budget", 16),
}  # fmt: skip


@dataclasses.dataclass(frozen=True)
class Options:
    """What ``flexjax tune`` runs (the command-line options)."""

    mode: str = "nominal"
    method: str = DEFAULT_METHOD
    budget: int = 1024
    iters: int | None = None  # the plain gradient: iterations (None: what the budget pays)
    surface: str = "pd_mu"
    optimizer: str = "adam"
    smoothing: bool = False
    seed: int = 0
    resume: bool = False
    out_dir: Path | None = None
    learning_rate: float = 0.2
    extras: tuple = ()
    split_L: bool = False
    aggregation: str = "mean"
    uncertainty: str = "full"
    n_train: int = 12
    n_held_out: int = 64
    history: int | None = None  # None: full memory (fractional="soe"); N: GL history
    rmsv_cap: float | None = None
    popsize: int = 16
    # J + w * chatter in the search (reported J stays RMSE + RMSV): the smallest weight of the
    # measured trade-off (docs/data/chatter_tradeoff.json) at which every winner chatters at
    # most 1.5x Table II's 0.23 V/s and the best J stays within 1e-3 of the run without it
    chatter_weight: float = 1e-3
    price: str = "measured"
    params_file: str | None = None  # --params: the arm (and gains) to tune, for the preset
    identified: str | None = None  # --identified: a flexjax identify folder (robust mode)
    progress: bool = True

    def __post_init__(self):
        if self.mode not in MODES:
            raise ValueError(f"mode {self.mode!r}; allowed: {list(MODES)}")
        if self.method not in METHODS:
            raise ValueError(f"--method {self.method!r}; allowed: {list(METHODS)}")
        if self.price not in options.PRICES:
            raise ValueError(f"--price {self.price!r}; allowed: {list(options.PRICES)}")
        if not (np.isfinite(self.chatter_weight) and 0 <= self.chatter_weight <= MAX_WEIGHT):
            raise ValueError(f"--chatter-weight {self.chatter_weight!r}; allowed: a number in "
                             f"[0, {MAX_WEIGHT:g}] s")  # fmt: skip
        for name, (option, low) in COUNTS.items():
            value = getattr(self, name)
            if value is None and name == "iters":
                continue
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
                raise ValueError(f"{option} {value!r}; allowed: a whole number >= {low}")
        tune_surfaces.check_extras(self.surface, self.extras)
        options.check_work("--budget", self.budget, 3.0 * self.budget)  # three methods
        if self.identified is not None and self.mode != "robust":
            raise ValueError(f"--identified {self.identified}: its scenarios are the robust "
                             "mode's batches; allowed: with --mode robust")  # fmt: skip
        if self.identified is not None and self.params_file is not None:
            raise ValueError("--params and --identified both name the arm; allowed: one of "
                             "them (--identified reads the identified params itself)")  # fmt: skip

    def tuning_history(self) -> int | None:
        return self.history

    def directory(self) -> Path:
        if self.out_dir is not None:
            return Path(self.out_dir)
        return RESULTS_DIR / "tune" / f"{self.mode}_{self.surface}"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    d = Options()
    parser.add_argument(
        "--params", dest="params_file", default=None, metavar="FILE",
        help="params file whose arm and gains are tuned instead of the paper preset's (e.g. "
        "results/identify/identified.json); its config is not used: the tuning's is",
    )  # fmt: skip
    parser.add_argument(
        "--identified", default=None, metavar="DIR",
        help="with --mode robust: the folder flexjax identify wrote; the training and "
        "held-out batches are drawn from its estimate and covariance (what the data left "
        "uncertain) instead of the fixed ranges",
    )  # fmt: skip
    parser.add_argument(
        "--mode", default=d.mode, choices=MODES,
        help="nominal: the paper's scenario; robust: a seeded training batch, "
        "reported on a disjoint held-out batch (default: nominal)",
    )  # fmt: skip
    parser.add_argument(
        "--method", default=d.method, choices=METHODS,
        help=f"tuning method (default {d.method}: random search + a batched line search along "
        "the L-BFGS direction of the exact gradient, the lowest median J of flexjax tune-study; "
        "gradient-cma-es: CMA-ES + the gradient line; guided: random search + the RMSprop-"
        "scaled gradient line; gradient: the plain gradient, --optimizer)",
    )  # fmt: skip
    parser.add_argument(
        "--budget", type=options.count(16), default=None, metavar="SIMS",
        help=f"simulations per method (default {d.budget}; with --surface all "
        f"{tune_surfaces.DEFAULT_BUDGET} per surface); a gradient is charged its measured "
        "wall clock (tuning/_cost.py)",
    )  # fmt: skip
    parser.add_argument(
        "--iters", type=options.count(1), default=None, metavar="N",
        help="--method gradient: iterations (default: as many as the budget pays for)",
    )  # fmt: skip
    parser.add_argument(
        "--surface", default=d.surface,
        help=f"sliding surface (default {d.surface}), or all: --method alone (no baselines) "
        "tunes each of the four surfaces with the same settings, a short run by default "
        f"({tune_surfaces.DEFAULT_BUDGET} simulations each), and prints Table III with "
        "Table II's, the tuned and the paper's numbers (table3_tuned.json/.csv, "
        "params_<surface>.json)",
    )  # fmt: skip
    parser.add_argument(
        "--optimizer", default=d.optimizer, choices=tu.OPTIMIZERS,
        help="--method gradient: adam (clipped, default) or lbfgs (zoom line search)",
    )  # fmt: skip
    parser.add_argument(
        "--smoothing", action="store_true",
        help="tune on the smoothed model (tanh friction, smooth wall, contact "
        "gate and sat); results are still evaluated on the exact model",
    )  # fmt: skip
    _add_count(parser, "seed", "seed of the training batch and of the baselines, >= 0")
    start = parser.add_mutually_exclusive_group()
    for flag, text in (
        ("--resume", "continue from the checkpoints in --out-dir (refused unless this run "
         "wrote them)"),
        ("--fresh", "start over, overwriting the checkpoints in --out-dir (the default)"),
    ):  # fmt: skip
        start.add_argument(flag, action="store_true", help=text)
    parser.add_argument(
        "--out-dir", type=Path, default=None, metavar="DIR",
        help="output folder (default results/tune/<mode>_<surface>); the gains of each "
        "method go there as params_<method>.json, for --params of the other commands",
    )  # fmt: skip
    parser.add_argument(
        "--json", type=Path, default=None, metavar="PATH", help="also write the results JSON here"
    )
    _add_tuning_arguments(parser.add_argument_group("tuning"), d)


def _add_tuning_arguments(group, d: Options) -> None:
    group.add_argument(
        "--lr", type=options.positive, default=d.learning_rate,
        help=f"Adam learning rate in z (default {d.learning_rate})",
    )  # fmt: skip
    group.add_argument(
        "--extras", nargs="*", default=[], metavar="NAME",
        help=f"more tunables: {', '.join(tu.EXTRA_NAMES)}",
    )  # fmt: skip
    group.add_argument(
        "--split-L", action="store_true", help="tune dp/dsigma of free motion and contact apart"
    )
    group.add_argument(
        "--aggregate", default=d.aggregation, choices=tu.AGGREGATIONS,
        help="robust mode: mean (default), smoothmax or cvar over the batch",
    )  # fmt: skip
    group.add_argument(
        "--uncertainty", default=d.uncertainty, choices=tu.UNCERTAINTIES,
        help="scenario ranges of the training and held-out batches: full (k_e, v_e, m, v, "
        "Gamma_c; default) or k_e (k_e in [10, 1000] N/m only)",
    )  # fmt: skip
    _add_count(group, "n_train", "robust mode: training scenarios")
    _add_count(group, "n_held_out", "held-out scenarios")
    group.add_argument(
        "--history", type=options.history, default=None, metavar="N|full",
        help="GL history while tuning (default full: full memory in O(1) per step, "
        "fractional='soe'); reported numbers always use full memory",
    )  # fmt: skip
    group.add_argument(
        "--rmsv-cap", type=options.positive, default=None, metavar="V",
        help="penalise RMSV above this (V) in J",
    )  # fmt: skip
    _add_count(group, "popsize", "CMA-ES and random-search population, >= 2")
    group.add_argument(
        "--chatter-weight", type=options.nonnegative, default=d.chatter_weight, metavar="S",
        help="add this weight (s) times the chattering measure (total variation of u per "
        f"second, V/s) to J of every scenario in the search; the reported J stays RMSE + RMSV "
        f"(default {d.chatter_weight:g}: keeps the winners' chattering near Table II's at a "
        "J cost of ~1e-4, docs/tuning.md; 0: J alone)",
    )  # fmt: skip
    options.add_price(group)
    group.add_argument("--quiet", action="store_true", help="no progress lines")


def _add_count(parser, name: str, text: str) -> None:
    """The option of the count ``name`` of COUNTS (refused below its smallest value when
    parsed), defaulting to Options'."""
    option, low = COUNTS[name]
    default = getattr(Options, name)
    parser.add_argument(
        option, type=options.count(low), default=default, help=f"{text} (default {default})"
    )


# Options fields whose command-line option has another name ("progress" is not --quiet).
MAX_WEIGHT = tu.MAX_CHATTER_WEIGHT
_OPTION_NAMES = {"learning_rate": "lr", "aggregation": "aggregate"}


def options_from_args(args: argparse.Namespace) -> Options:
    """The Options of parsed command-line arguments."""
    values = {
        f.name: getattr(args, _OPTION_NAMES.get(f.name, f.name))
        for f in dataclasses.fields(Options)
        if f.name != "progress"
    }
    if values["budget"] is None:
        every = values["surface"] == tune_surfaces.ALL
        values["budget"] = tune_surfaces.DEFAULT_BUDGET if every else Options.budget
    return Options(**{**values, "extras": tuple(args.extras)}, progress=not args.quiet)
