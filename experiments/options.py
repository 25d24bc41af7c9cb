"""Command-line options shared by the experiments, and the one place that turns them
into a :class:`flexjax.Config`."""

from __future__ import annotations

import argparse
import math

import flexjax as fj


def history(text: str) -> int | None:
    """``--history N|full``: a whole number of samples, or None (full memory)."""
    if text.lower() in ("full", "none"):
        return None
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not 'full' or a whole number of samples"
        ) from None


def add_run_options(parser: argparse.ArgumentParser, *, observer: bool = True) -> None:
    """--dtype, --history and (unless ``observer=False``) --no-observer."""
    group = parser.add_argument_group("simulation")
    group.add_argument("--dtype", default="float64", help="float64 (default) or float32")
    group.add_argument(
        "--history", type=history, default=None, metavar="N|full",
        help="Grunwald-Letnikov history length in samples (default: full memory)",
    )  # fmt: skip
    if observer:
        group.add_argument(
            "--no-observer", action="store_true",
            help="disturbance observer off (the conventional SMC of section 6.5)",
        )  # fmt: skip


def run_options(args: argparse.Namespace) -> dict:
    """The keyword arguments of :func:`make_config` that :func:`add_run_options` parsed."""
    options = dict(history_length=args.history, dtype=args.dtype)
    if hasattr(args, "no_observer"):
        options["observer"] = not args.no_observer
    return options


def add_horizon(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--horizon", type=float, default=None, metavar="S",
        help="simulated time t_f in s (default 10; metric windows are clipped to it)",
    )  # fmt: skip


def add_surface(parser: argparse.ArgumentParser, default: str = "pd_mu", note: str = "") -> None:
    parser.add_argument(
        "--surface", default=default,
        help=f"sliding surface, one of {', '.join(fj.SURFACES)} (default: {default}{note})",
    )  # fmt: skip


def add_surfaces(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--surfaces", nargs="+", default=list(fj.SURFACES), metavar="SURFACE",
        help=f"sliding surfaces to run (default: all of {', '.join(fj.SURFACES)})",
    )  # fmt: skip


def make_config(
    surface: str = "pd_mu",
    *,
    observer: bool = True,
    history_length: int | None = None,
    dtype: str = "float64",
    horizon: float | None = None,
    **fields,
) -> fj.Config:
    """The Config of an experiment; with a horizon shorter than the paper's 10 s the metric
    windows (t_c = 3, t_p = 4.5, t_steady = 8 s) are clipped to it. ``fields`` are other
    Config fields (``fractional="soe"``, ...)."""
    base = fj.Config()
    changes = dict(surface=surface, observer=observer, history_length=history_length, dtype=dtype)
    if horizon is not None:
        changes["horizon"] = horizon
        if isinstance(horizon, (int, float)) and math.isfinite(horizon) and horizon > 0:
            for name in ("t_c", "t_p", "t_steady"):
                changes[name] = min(getattr(base, name), float(horizon))
    return fj.Config(**changes, **fields)
