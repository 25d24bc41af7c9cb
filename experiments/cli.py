"""The ``flexjax`` command line: ``flexjax simulate | table3 | fig7 ...``.

Each subcommand is one entry of :data:`COMMANDS`: a help line, a function that adds its
arguments to an ``argparse`` parser, and a function that runs it from the parsed namespace
(returning an exit code or None). The work itself lives in the experiment modules; this
file parses, calls and prints. A ``ValueError`` (flexjax names the field, its value and the
allowed range) is printed as one line and exits with code 2, as argparse does.

To add a subcommand (fig8, robustness, tune, ...): write ``_add_x(parser)`` and
``_run_x(args)`` and register them in :data:`COMMANDS`.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import NamedTuple

import flexjax as fj

from . import common

PROG = "flexjax"


class Command(NamedTuple):
    help: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int | None]


# ---------------------------------------------------------------------------------------
# Shared options
# ---------------------------------------------------------------------------------------
def _history(text: str) -> int | None:
    if text.lower() in ("full", "none"):
        return None
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not 'full' or a whole number of samples"
        ) from None


def _add_run_options(parser: argparse.ArgumentParser) -> None:
    """--dtype, --history, --no-observer (the static Config choices shared by experiments)."""
    group = parser.add_argument_group("simulation")
    group.add_argument("--dtype", default="float64", help="float64 (default) or float32")
    group.add_argument(
        "--history", type=_history, default=None, metavar="N|full",
        help="Grunwald-Letnikov history length in samples (default: full memory)",
    )  # fmt: skip
    group.add_argument(
        "--no-observer", action="store_true",
        help="disturbance observer off (the conventional SMC of section 6.5)",
    )  # fmt: skip


def _run_options(args: argparse.Namespace) -> dict:
    return dict(observer=not args.no_observer, history_length=args.history, dtype=args.dtype)


def _add_surfaces(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--surfaces", nargs="+", default=list(common.SURFACES), metavar="SURFACE",
        help=f"sliding surfaces to run (default: all of {', '.join(common.SURFACES)})",
    )  # fmt: skip


# ---------------------------------------------------------------------------------------
# simulate
# ---------------------------------------------------------------------------------------
# option -> (override name of common.PARAMETERS, help)
SIM_PARAMETERS = (
    ("--k-e", "k_e", "environment stiffness k_e [N/m]"),
    ("--v-e", "v_e", "environment damping v_e [N s/m]"),
    ("--m", "m", "payload m of the true plant [kg]"),
    ("--v", "v", "viscous friction v of the true plant [kg m^2/s]"),
    ("--gamma-c", "gamma_c", "Coulomb friction of the true plant [N m]"),
    ("--k-e-star", "k_e_star", "hypothetical object stiffness k_e* [N/m]"),
    ("--F-d", "F_d", "desired contact force F_d [N]"),
    ("--S-p", "S_p", "surface coefficient S_p"),
    ("--S-i", "S_i", "surface coefficient S_i"),
    ("--S-d", "S_d", "surface coefficient S_d > 0"),
    ("--mu", "mu", "derivative order mu in (0, 1]"),
    ("--lam", "lam", "integral order lambda in (0, 1]"),
    ("--k-s", "k_s", "feedback gain k_s"),
    ("--k-st", "k_st", "switching gain k_st"),
    ("--L", "L", "observer gain dp/dsigma, both phases [1/s]"),
    ("--phi", "phi", "boundary layer of sat()"),
)


def _add_simulate(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--surface", default="pd_mu",
        help=f"sliding surface, one of {', '.join(common.SURFACES)} (default: pd_mu)",
    )  # fmt: skip
    parser.add_argument(
        "--horizon", type=float, default=None, metavar="S",
        help="simulated time t_f in s (default 10; metric windows are clipped to it)",
    )  # fmt: skip
    _add_run_options(parser)
    preset = fj.preset("paper")
    group = parser.add_argument_group(
        "parameters (default: the paper preset; --m, --v, --gamma-c change the true plant, "
        "the nominal model keeps the preset)"
    )
    for option, name, text in SIM_PARAMETERS:
        where, fields = common.PARAMETERS[name]
        value = float(getattr(getattr(preset, where), fields[0]))
        group.add_argument(
            option, dest=name, type=float, default=None, metavar="X",
            help=f"{text} (preset: {value:g})",
        )  # fmt: skip
    out = parser.add_argument_group("output")
    out.add_argument("--json", type=Path, metavar="PATH", help="write the metrics as JSON")
    out.add_argument("--plot", type=Path, metavar="PATH", help="write a Fig. 7-style PNG")


def _run_simulate(args: argparse.Namespace) -> None:
    from . import fig7

    overrides = {name: getattr(args, name) for _, name, _ in SIM_PARAMETERS}
    overrides = {k: v for k, v in overrides.items() if v is not None}
    params, config, result = common.run_single(
        overrides,
        surface=args.surface,
        horizon=args.horizon,
        series=args.plot is not None,
        **_run_options(args),
    )
    try:
        fj.check_lyapunov(params.gains)
    except ValueError as exc:
        print(f"note: {exc} (a sufficient condition only)", file=sys.stderr)
    metrics = common.metrics_dict(result.metrics, common.RUN_METRIC_KEYS)
    run = common.run_record(config, overrides)
    print(common.format_run(run))
    print(common.format_metrics(metrics))
    if args.json is not None:
        common.write_json(args.json, {"run": run, "metrics": metrics})
        print(f"wrote {args.json}")
    if args.plot is not None:
        fig7.save_run_plot(args.plot, params, config.surface, result.series, common.format_run(run))
        print(f"wrote {args.plot}")


# ---------------------------------------------------------------------------------------
# table3
# ---------------------------------------------------------------------------------------
def _add_table3(parser: argparse.ArgumentParser) -> None:
    _add_surfaces(parser)
    _add_run_options(parser)
    parser.add_argument("--json", type=Path, metavar="PATH", help="write the rows as JSON")


def _run_table3(args: argparse.Namespace) -> None:
    from . import table3

    rows = table3.run_table3(surfaces=args.surfaces, **_run_options(args))
    print(table3.format_table3(rows, title=table3.describe(**_run_options(args))))
    if args.json is not None:
        table3.write_table3(args.json, rows)
        print(f"wrote {args.json}")


# ---------------------------------------------------------------------------------------
# fig7
# ---------------------------------------------------------------------------------------
def _add_fig7(parser: argparse.ArgumentParser) -> None:
    from .fig7 import DEFAULT_OUT

    parser.add_argument(
        "--out", type=Path, default=DEFAULT_OUT, metavar="PATH",
        help=f"PNG to write, the data beside it as .npz (default: {DEFAULT_OUT})",
    )  # fmt: skip
    _add_surfaces(parser)
    _add_run_options(parser)


def _run_fig7(args: argparse.Namespace) -> None:
    from . import fig7

    png, npz = fig7.make_fig7(args.out, surfaces=args.surfaces, **_run_options(args))
    print(f"wrote {png}\nwrote {npz}")


# ---------------------------------------------------------------------------------------
# fig8 ... fig12 (robustness figures)
# ---------------------------------------------------------------------------------------
def _add_figure_options(parser: argparse.ArgumentParser, name: str, observer: bool = True):
    """--out, --json, --surface, --horizon and the run options of a robustness figure."""
    default = common.RESULTS_DIR / f"{name}.png"
    parser.add_argument(
        "--out", type=Path, default=default, metavar="PATH",
        help=f"PNG to write, its plotted data beside it as .npz (default: {default})",
    )  # fmt: skip
    parser.add_argument(
        "--json", type=Path, default=None, metavar="PATH",
        help="per-scenario metrics and the paper's claims as JSON (default: --out as .json)",
    )  # fmt: skip
    parser.add_argument(
        "--surface", default="pd_mu",
        help=f"sliding surface, one of {', '.join(common.SURFACES)} (default: pd_mu, as the "
        "paper from section 6.2 on)",
    )  # fmt: skip
    parser.add_argument(
        "--horizon", type=float, default=None, metavar="S",
        help="simulated time t_f in s (default 10; metric windows are clipped to it)",
    )  # fmt: skip
    if observer:
        _add_run_options(parser)
    else:
        group = parser.add_argument_group("simulation")
        group.add_argument("--dtype", default="float64", help="float64 (default) or float32")
        group.add_argument(
            "--history", type=_history, default=None, metavar="N|full",
            help="Grunwald-Letnikov history length in samples (default: full memory)",
        )  # fmt: skip


def _figure_options(args: argparse.Namespace) -> dict:
    options = dict(
        out=args.out, json_path=args.json, surface=args.surface, horizon=args.horizon,
        history_length=args.history, dtype=args.dtype,
    )  # fmt: skip
    if hasattr(args, "no_observer"):
        options["observer"] = not args.no_observer
    return options


def _add_values(parser: argparse.ArgumentParser, default, unit: str) -> None:
    parser.add_argument(
        "--values", type=float, nargs="+", default=list(default), metavar="X",
        help=f"values of the swept parameter [{unit}] (default: "
        f"{' '.join(f'{v:g}' for v in default)})",
    )  # fmt: skip


def _print_figure(data: dict) -> None:
    from .sweep import format_report

    print(format_report(data))


def _add_fig8(parser: argparse.ArgumentParser) -> None:
    from .fig8 import VALUES

    _add_figure_options(parser, "fig8")
    _add_values(parser, VALUES, "N/m")


def _run_fig8(args: argparse.Namespace) -> None:
    from .fig8 import run_fig8

    _print_figure(run_fig8(args.values, **_figure_options(args)))


def _add_fig9(parser: argparse.ArgumentParser) -> None:
    from .fig9 import VALUES

    _add_figure_options(parser, "fig9")
    _add_values(parser, VALUES, "N s/m")


def _run_fig9(args: argparse.Namespace) -> None:
    from .fig9 import run_fig9

    _print_figure(run_fig9(args.values, **_figure_options(args)))


def _add_fig10(parser: argparse.ArgumentParser) -> None:
    from .fig10 import VALUES

    _add_figure_options(parser, "fig10")
    _add_values(parser, VALUES, "N/m")


def _run_fig10(args: argparse.Namespace) -> None:
    from .fig10 import run_fig10

    _print_figure(run_fig10(args.values, **_figure_options(args)))


def _add_fig11(parser: argparse.ArgumentParser) -> None:
    from .fig11 import SPREAD

    _add_figure_options(parser, "fig11")
    parser.add_argument(
        "--spread", type=float, default=SPREAD, metavar="R",
        help=f"relative spread of m and v around the nominal values (default: {SPREAD:g})",
    )  # fmt: skip


def _run_fig11(args: argparse.Namespace) -> None:
    from .fig11 import run_fig11

    _print_figure(run_fig11(spread=args.spread, **_figure_options(args)))


def _add_fig12(parser: argparse.ArgumentParser) -> None:
    _add_figure_options(parser, "fig12", observer=False)


def _run_fig12(args: argparse.Namespace) -> None:
    from .fig12 import run_fig12

    _print_figure(run_fig12(**_figure_options(args)))


# ---------------------------------------------------------------------------------------
# robustness (Monte Carlo)
# ---------------------------------------------------------------------------------------
def _add_robustness(parser: argparse.ArgumentParser) -> None:
    from . import robustness as rb

    parser.add_argument(
        "--n", type=int, default=rb.DEFAULT_N, metavar="N",
        help=f"number of random scenarios (default: {rb.DEFAULT_N})",
    )  # fmt: skip
    parser.add_argument(
        "--seed", type=int, default=rb.DEFAULT_SEED, help="seed of the sampling (default: 0)"
    )
    parser.add_argument(
        "--surface", default="pd_mu",
        help=f"sliding surface, one of {', '.join(common.SURFACES)} (default: pd_mu)",
    )  # fmt: skip
    ranges = parser.add_argument_group(
        "ranges (k_e, v_e log-uniform; m, v, Gamma_c uniform, relative to the nominal value)"
    )
    for option, default, text in (
        ("--k-e", rb.K_E, "environment stiffness k_e [N/m]"),
        ("--v-e", rb.V_E, "environment damping v_e [N s/m]"),
        ("--m-rel", rb.M_REL, "payload m of the true plant, relative"),
        ("--v-rel", rb.V_REL, "viscous friction v of the true plant, relative"),
        ("--gamma-c-rel", rb.GAMMA_C_REL, "Coulomb friction Gamma_c of the true plant, relative"),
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
    parser.add_argument(
        "--chunk-size", type=int, default=rb.DEFAULT_CHUNK, metavar="N",
        help=f"scenarios per compiled call and per checkpoint (default: {rb.DEFAULT_CHUNK})",
    )  # fmt: skip
    parser.add_argument(
        "--checkpoint", default="auto", metavar="PATH|auto|none",
        help="NPZ of finished chunks: auto (default: fingerprinted, beside --out, removed "
        "after success), a path (kept), or none",
    )  # fmt: skip
    parser.add_argument(
        "--out", type=Path, default=rb.DEFAULT_OUT, metavar="PATH",
        help=f"JSON to write; the CSV and the PNGs go beside it (default: {rb.DEFAULT_OUT})",
    )  # fmt: skip
    parser.add_argument(
        "--horizon", type=float, default=None, metavar="S",
        help="simulated time t_f in s (default 10; metric windows are clipped to it)",
    )  # fmt: skip
    parser.add_argument("--no-progress", action="store_true", help="no progress line")
    _add_run_options(parser)


def _run_robustness(args: argparse.Namespace) -> None:
    from . import robustness as rb

    ranges = rb.default_ranges(
        k_e=args.k_e, v_e=args.v_e, m_rel=args.m_rel, v_rel=args.v_rel,
        gamma_c_rel=args.gamma_c_rel,
    )  # fmt: skip
    for spec in args.range:
        if len(spec) not in (3, 4) or (len(spec) == 4 and spec[3] != "log"):
            raise ValueError(f"--range {' '.join(spec)}; allowed: PATH LOW HIGH [log]")
        try:
            low, high = float(spec[1]), float(spec[2])
        except ValueError:
            raise ValueError(f"--range {' '.join(spec)}: LOW and HIGH must be numbers") from None
        ranges[spec[0]] = (low, high, "log") if len(spec) == 4 else (low, high)
    checkpoint = None if args.checkpoint.lower() == "none" else args.checkpoint
    data = rb.run_robustness(
        args.n, seed=args.seed, surface=args.surface, ranges=ranges,
        chunk_size=args.chunk_size, checkpoint=checkpoint, progress=not args.no_progress,
        out=args.out, horizon=args.horizon, **_run_options(args),
    )  # fmt: skip
    print(rb.format_summary(data))


# ---------------------------------------------------------------------------------------
# tune
# ---------------------------------------------------------------------------------------
def _add_tune(parser: argparse.ArgumentParser) -> None:
    from . import tune

    tune.add_arguments(parser)


def _run_tune(args: argparse.Namespace) -> int | None:
    from . import tune

    return tune.run(args)


# ---------------------------------------------------------------------------------------
# fidelity (Table III against the paper: operator, units, missing values)
# ---------------------------------------------------------------------------------------
def _add_fidelity(parser: argparse.ArgumentParser) -> None:
    from .fidelity import add_arguments

    add_arguments(parser)


def _run_fidelity(args: argparse.Namespace) -> None:
    from .fidelity import run_from_args

    run_from_args(args)


COMMANDS: dict[str, Command] = {
    "simulate": Command("one closed-loop run; print its metrics", _add_simulate, _run_simulate),
    "table3": Command("Table III: the four surfaces beside the paper", _add_table3, _run_table3),
    "fig7": Command("Fig. 7: transient response of the four surfaces", _add_fig7, _run_fig7),
    "tune": Command(
        "gradient tuning of the gains vs CMA-ES and random search", _add_tune, _run_tune
    ),
    "fig8": Command("Fig. 8: environment stiffness k_e sweep", _add_fig8, _run_fig8),
    "fig9": Command("Fig. 9: environment damping v_e sweep", _add_fig9, _run_fig9),
    "fig10": Command("Fig. 10: hypothetical stiffness k_e* sweep", _add_fig10, _run_fig10),
    "fig11": Command("Fig. 11: payload m x viscous friction v", _add_fig11, _run_fig11),
    "fig12": Command("Fig. 12: observer on vs conventional SMC", _add_fig12, _run_fig12),
    "robustness": Command(
        "Monte Carlo report over random plants and environments", _add_robustness, _run_robustness
    ),
    "fidelity": Command(
        "Table III vs the paper: operator, units, missing values", _add_fidelity, _run_fidelity
    ),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG,
        allow_abbrev=False,
        description="Fractional-order sliding-mode impedance control of a flexible arm: "
        "simulations and the paper's experiments.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {fj.__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, command in COMMANDS.items():
        command.add_arguments(
            sub.add_parser(name, help=command.help, description=command.help, allow_abbrev=False)
        )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code (0 ok, 2 bad usage or value)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse has printed its message (or --help)
        return exc.code if isinstance(exc.code, int) else 0
    try:
        code = COMMANDS[args.command].run(args)
    except ValueError as exc:
        message = " ".join(str(exc).split())
        print(f"{PROG} {args.command}: error: {message}", file=sys.stderr)
        return 2
    return 0 if code is None else int(code)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
