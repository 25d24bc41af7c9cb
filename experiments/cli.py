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


COMMANDS: dict[str, Command] = {
    "simulate": Command("one closed-loop run; print its metrics", _add_simulate, _run_simulate),
    "table3": Command("Table III: the four surfaces beside the paper", _add_table3, _run_table3),
    "fig7": Command("Fig. 7: transient response of the four surfaces", _add_fig7, _run_fig7),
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
