"""The ``bench`` command: the suite, or one of its ``batch`` and ``core`` tables."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import jax

from ..common import enable_x64
from ..options import add_horizon, check_outputs, count, positive
from . import batch, core, identify, widths
from .gradient import gradient_row
from .machine import load_average, log
from .plan import plan_from_args
from .settings import bench_config
from .suite import run_suite
from .tables import format_suite, report

TABLES = {
    "batch": (batch, "batch throughput per surface and batch size (one configuration)"),
    "core": (core, "one simulation per surface, dtype and history, beside the NumPy loop"),
    "identify": (identify, "identification: exact-Jacobian LM beside scipy's 2-point FD"),
    "widths": (widths, "simulation, population and gradient by width, beside the Numba peer"),
}


def _add_suite_arguments(parser: argparse.ArgumentParser) -> None:
    size = parser.add_mutually_exclusive_group()
    size.add_argument(
        "--quick",
        action="store_true",
        help="a smoke run (about a minute on an idle 2-core machine)",
    )
    size.add_argument("--full", action="store_true", help="the whole matrix (hours on 2 cores)")
    parser.add_argument("--surfaces", nargs="+", help="throughput surfaces")
    parser.add_argument("--sizes", type=count(1), nargs="+", help="batch sizes")
    parser.add_argument("--dtypes", nargs="+", choices=["float64", "float32"])
    parser.add_argument("--methods", nargs="+", help="gl-full, gl-<N>, soe")
    parser.add_argument("--devices", nargs="+", help="device counts per row: integers or 'all'")
    add_horizon(parser)
    parser.add_argument("--repeats", type=count(1), help="throughput runs per row (best)")
    parser.add_argument("--max-repeat-s", type=positive, help="stop repeating a row after this")
    parser.add_argument("--gradient-surface", nargs="+", help="surfaces of the gradient rows")
    parser.add_argument("--gradient-methods", nargs="+", help="gl-full, gl-<N>, soe")
    parser.add_argument("--gradient-modes", nargs="+", help="primal, grad, jacfwd")
    parser.add_argument("--gradient-size", type=count(1), help="scenarios of J (default: 64)")
    parser.add_argument("--no-gradient", action="store_true", help="skip the gradient rows")
    parser.add_argument("--no-reference", action="store_true", help="skip the NumPy loop")
    parser.add_argument("--no-micro", action="store_true", help="skip the micro-benchmarks")
    parser.add_argument("--no-extra", action="store_true", help="skip the extra default rows")
    parser.add_argument(
        "--paper", action="store_true",
        help="also run every throughput row on the paper integration (the same scenarios), "
        "for the converged-plant / paper-integration targets",
    )  # fmt: skip
    parser.add_argument(
        "--no-isolate", action="store_true", help="1-device rows in this process (no clean RSS)"
    )
    parser.add_argument("--json", type=Path, metavar="PATH", help="also write the results as JSON")
    parser.add_argument("--gradient-child", metavar="SPEC", help=argparse.SUPPRESS)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The suite's options, and the ``batch`` and ``core`` tables as subcommands."""
    _add_suite_arguments(parser)
    tables = parser.add_subparsers(
        dest="bench_table",
        metavar="{batch,core,identify,widths}",
        help="one table alone (default: the suite)",
    )
    for name, (module, help_line) in TABLES.items():
        sub = tables.add_parser(
            name,
            help=help_line,
            description=module.__doc__,
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        module.add_arguments(sub)


def _suite_options_before(argv, table: str) -> list[str]:
    """The options of ``argv`` (``bench ... TABLE ...``) given before the table's name."""
    tokens = list(argv)
    if table not in tokens:
        return []
    return [t.split("=")[0] for t in tokens[: tokens.index(table)] if t.startswith("--")]


def run(args: argparse.Namespace) -> int:
    """Run the suite (or the table named by the subcommand) and print its tables; the
    ``--json`` path is checked first."""
    table = getattr(args, "bench_table", None)
    if table is not None:
        misplaced = _suite_options_before(getattr(args, "argv", []), table)
        if misplaced:
            raise ValueError(
                f"{misplaced[0]} given before '{table}': the suite's options do not reach a "
                f"table; allowed: flexjax bench {table} {misplaced[0]} ..."
            )
    check_outputs({"--json": args.json})
    if table is not None:
        return TABLES[table][0].run(args)
    if args.gradient_child:
        print(json.dumps(gradient_row(**json.loads(args.gradient_child))))
        return 0
    plan = plan_from_args(args)
    if plan.horizon is not None:
        bench_config("pd_mu", horizon=plan.horizon)
    enable_x64()
    log(f"devices: {jax.devices()}; load average {load_average()}")
    result = run_suite(plan, log=log)
    report(format_suite(result), result, args.json)
    return 0
