"""Command-line options shared by the experiments, the checks of their counts and output
paths (before any computation), the processes of a run (``jax.distributed``), the params
files of ``--params`` (read when parsed), and the one place that turns them into a
:class:`flexjax.Config`."""

from __future__ import annotations

import argparse
import math
import os
import sys
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import NamedTuple

import flexjax as fj


def count(minimum: int = 1, maximum: int | None = None) -> Callable[[str], int]:
    """An argparse type: a whole number >= ``minimum`` (and <= ``maximum``, if given: counts,
    sizes, seeds), refused at parse time with the option's name."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or value < minimum or (maximum is not None and value > maximum):
            allowed = f">= {minimum}" if maximum is None else f"in [{minimum}, {maximum}]"
            raise argparse.ArgumentTypeError(f"{text!r}; allowed: a whole number {allowed}")
        return value

    return parse


def _finite(text: str, accept: Callable[[float], bool], allowed: str) -> float:
    """``text`` as a finite float that ``accept`` takes, else ``argparse.ArgumentTypeError``
    (``allowed``: the condition as the message states it)."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and accept(value)):
        raise argparse.ArgumentTypeError(f"{text!r}; allowed: a finite number {allowed}")
    return value


def positive(text: str) -> float:
    """An argparse type: a finite number > 0 (rates, caps, durations)."""
    return _finite(text, lambda value: value > 0, "> 0")


def nonnegative(text: str) -> float:
    """An argparse type: a finite number >= 0 (weights)."""
    return _finite(text, lambda value: value >= 0, ">= 0")


# One rule for work that no run can finish: at most this many simulations in one command
# (about 6 days at ~5 ms a 10 s simulation on 2 cores; each option's refusal says its share).
MAX_SIMULATIONS = 10**8
SIMULATION_S = 5e-3


def check_work(option: str, value, simulations: float) -> None:
    """``ValueError`` naming ``option`` and ``value`` when the work it asks for exceeds
    :data:`MAX_SIMULATIONS` simulations."""
    if not simulations <= MAX_SIMULATIONS:
        days = simulations * SIMULATION_S / 86400
        raise ValueError(
            f"{option} {value}: about {simulations:.3g} simulations (~{days:.3g} days at "
            f"~{SIMULATION_S * 1e3:g} ms each); allowed: work of at most {MAX_SIMULATIONS:.0e} "
            "simulations a command"
        )


def check_outputs(files: Mapping[str, str | os.PathLike | None]) -> None:
    """``ValueError`` naming the option and the path of the first output file (option ->
    path; None: not asked for) that cannot be written (:func:`flexjax.check_output_file`)."""
    for what, path in files.items():
        if path is not None:
            fj.check_output_file(path, what=what)


def check_folder(directory: str | os.PathLike, names: Iterable[str], *, what: str) -> None:
    """``ValueError`` naming ``what`` (``--out-dir``) unless ``directory`` is a writable
    folder, or can be created, and every file of ``names`` can be written in it."""
    fj.check_output_dir(directory, what=what)
    for name in names:
        fj.check_output_file(Path(directory) / name, what=f"{what} ({name})")


def coordinator(text: str) -> str:
    """An argparse type: ``HOST:PORT`` (:func:`flexjax.check_coordinator`)."""
    try:
        fj.check_coordinator(text, what="")
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc).strip()) from None
    return text


PRICES = ("measured", "model")


def add_price(parser: argparse.ArgumentParser) -> None:
    """--price: what a gradient is charged in simulations."""
    parser.add_argument(
        "--price", choices=PRICES, default="measured",
        help="a gradient's price in simulations: 'measured' on this machine at the start "
        "(cached per machine, tuning.priced; default) or the fixed cost 'model' of "
        "tuning/_cost.py",
    )  # fmt: skip


def add_processes(parser: argparse.ArgumentParser) -> None:
    """--coordinator, --num-processes, --process-id (a cluster) and --local-processes."""
    group = parser.add_argument_group(
        "processes (jax.distributed: one run over several processes; docs/distributed.md)"
    )
    group.add_argument(
        "--coordinator", type=coordinator, default=None, metavar="HOST:PORT",
        help="address of process 0, the same for every process of the run",
    )  # fmt: skip
    group.add_argument(
        "--num-processes", type=count(1), default=None, metavar="N",
        help="number of processes of the run (with --coordinator)",
    )  # fmt: skip
    group.add_argument(
        "--process-id", type=count(0), default=None, metavar="I",
        help="this process, 0 to N-1 (with --coordinator); process 0 writes the outputs",
    )  # fmt: skip
    group.add_argument(
        "--local-processes", type=count(1), default=None, metavar="N",
        help="start N processes of this command on this machine (coordinator on 127.0.0.1, "
        "a free port) and wait for them",
    )  # fmt: skip


CLUSTER = ("--coordinator", "--num-processes", "--process-id")


def check_processes(args: argparse.Namespace) -> None:
    """``ValueError`` naming the option unless the options of :func:`add_processes` fit
    together: the three of a cluster run all or none, a process id below their number,
    --local-processes alone."""
    given = [o for o in CLUSTER if getattr(args, o[2:].replace("-", "_")) is not None]
    cores = fj.available_cores()
    if args.local_processes is not None and args.local_processes > cores:
        raise ValueError(
            f"--local-processes {args.local_processes}: this machine has {cores} core(s), and "
            f"each process runs on at least one; allowed: 1-{cores}"
        )
    if args.local_processes is not None and given:
        raise ValueError(
            f"--local-processes with {given[0]}; allowed: --local-processes alone (it "
            "chooses the coordinator and the process ids), or " + ", ".join(CLUSTER)
        )
    if given and len(given) < len(CLUSTER):
        missing = [o for o in CLUSTER if o not in given]
        raise ValueError(f"{given[0]} without {missing[0]}; allowed: {', '.join(CLUSTER)} together")
    if given and args.process_id >= args.num_processes:
        raise ValueError(
            f"--process-id {args.process_id}; allowed: 0-{args.num_processes - 1} "
            f"(--num-processes {args.num_processes})"
        )


def without_option(argv: Sequence[str], option: str) -> list[str]:
    """``argv`` less ``option VALUE`` and ``option=VALUE``."""
    kept, skip = [], False
    for token in argv:
        if skip or token == option or token.startswith(option + "="):
            skip = token == option
            continue
        kept.append(token)
    return kept


def join_processes(args: argparse.Namespace) -> int | None:
    """Start or join the processes of the run, once its options are checked.

    ``--local-processes N`` (N > 1): run N copies of this command line (``args.argv``,
    which the command line sets) as processes 0 ... N-1 of one run on this machine, wait for
    them and return 0 (``ChildProcessError`` naming the process that failed). With
    ``--coordinator``: join the run (:func:`flexjax.start_processes`) and return None, as
    for a run of one process: the command goes on.
    """
    check_processes(args)
    if args.local_processes is not None and args.local_processes > 1:
        argv = without_option(args.argv, "--local-processes")
        address, n = fj.local_coordinator(), args.local_processes
        fj.run_local_processes(
            [
                [sys.executable, "-m", "experiments", *argv, "--coordinator", address,
                 "--num-processes", str(n), "--process-id", str(i)]
                for i in range(n)
            ]
        )  # fmt: skip
        return 0
    if args.coordinator is not None:
        fj.start_processes(
            args.coordinator, num_processes=args.num_processes, process_id=args.process_id
        )
    return None


class ParamsFile(NamedTuple):
    """A ``--params`` file as :func:`flexjax.load_json` reads it."""

    path: str
    params: fj.Params  # the file's params over the paper preset
    config: fj.Config  # the file's config over flexjax.Config's defaults


def params_file(text: str) -> ParamsFile:
    """An argparse type: a params file ``{"params": {...}, "config": {...}}`` (what ``flexjax
    tune`` writes as ``params_<method>.json``); a bad one is refused when parsed, with the
    message of :func:`flexjax.load_json` (the file's path first) on one line."""
    try:
        params, config = fj.load_json(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(" ".join(str(exc).split())) from None
    return ParamsFile(text, params, config)


GIVEN = "given_options"  # the namespace's set of the dests given on the command line

# Run options a params file gives the defaults of: Config field -> (dest, option value).
FILE_DEFAULTS = {
    "surface": ("surface", lambda value: value),
    "history_length": ("history", lambda value: value),
    "dtype": ("dtype", lambda value: value),
    "observer": ("no_observer", lambda value: not value),
    "integration": ("integration", lambda value: value),
    "substeps": ("substeps", lambda value: value),
}


class _Given(argparse.Action):
    """Store an option's value (``const`` for a flag) and note that it was given: a params
    file sets only the run options not given (:class:`_ParamsAction`), in any order."""

    def __call__(self, parser, namespace, values, option_string=None):
        setattr(namespace, self.dest, self.const if self.nargs == 0 else values)
        setattr(namespace, GIVEN, {*getattr(namespace, GIVEN, ()), self.dest})


class _ParamsAction(argparse.Action):
    """Store the :class:`ParamsFile` and set the run options of this command that were not
    given (:data:`FILE_DEFAULTS`) from the file's config."""

    def __call__(self, parser, namespace, values, option_string=None):
        setattr(namespace, self.dest, values)
        given = getattr(namespace, GIVEN, ())
        for field, (dest, value) in FILE_DEFAULTS.items():
            if hasattr(namespace, dest) and dest not in given:
                setattr(namespace, dest, value(getattr(values.config, field)))


PARAMS_HELP = (
    "params file (JSON: {'params': ..., 'config': ...}; flexjax tune writes "
    "params_<method>.json): its params (the gains and any others) replace the paper "
    "preset's; its config gives the defaults of the run options (--surface, --history, "
    "--dtype, --no-observer, --integration, --substeps, --horizon where the command has "
    "them) and every Config field "
    "without an option (dt, fractional, ...); options given here win"
)

# The end of the --params help of the commands that run several surfaces (table3, fig7).
EVERY_SURFACE = (
    "; the file's gains run on every surface of --surfaces (gains tuned for one surface are "
    "applied to all of them), the file's surface is not used"
)

# The end of the --params help of the figures and the Monte Carlo report.
VARIED = (
    "; what the command varies (swept or sampled values; the observer of Fig. 12) replaces "
    "the file's values, ranges relative to the nominal value are relative to the file's; the "
    "JSON's run names the file (params_file)"
)


def add_params(parser: argparse.ArgumentParser, note: str = "") -> None:
    """--params FILE (:func:`params_file`), stored as ``params_file``; ``note`` ends the help
    with what the command does with it."""
    parser.add_argument(
        "--params", dest="params_file", type=params_file, action=_ParamsAction, default=None,
        metavar="FILE", help=PARAMS_HELP + note,
    )  # fmt: skip


def loaded_params(args: argparse.Namespace) -> tuple[fj.Params | None, str | None]:
    """(the --params file's params, its path), or (None, None) without --params."""
    loaded = getattr(args, "params_file", None)
    return (None, None) if loaded is None else (loaded.params, loaded.path)


def params_record(path: str | None) -> dict:
    """What a run's JSON record says of --params: ``{"params_file": path}``, or nothing."""
    return {} if path is None else {"params_file": str(path)}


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
    """--dtype, --history, --integration, --substeps and (unless ``observer=False``)
    --no-observer."""
    group = parser.add_argument_group("simulation")
    group.add_argument(
        "--integration", action=_Given, default="hybrid", choices=("hybrid", "paper"),
        help="plant integration: hybrid (default: stick-slip friction and the wall as modes, "
        "events located; converged, docs/model.md) or paper (eq. (5) in every RK4 stage, "
        "as Table III was first reproduced; its answer depends on the step)",
    )  # fmt: skip
    group.add_argument(
        "--substeps", type=count(1), action=_Given, default=1, metavar="K",
        help="plant substeps per 1 ms controller sample (default 1)",
    )  # fmt: skip
    group.add_argument(
        "--dtype", action=_Given, default="float64", help="float64 (default) or float32"
    )
    group.add_argument(
        "--history", type=history, action=_Given, default=None, metavar="N|full",
        help="Grunwald-Letnikov history length in samples (default: full memory)",
    )  # fmt: skip
    if observer:
        group.add_argument(
            "--no-observer", action=_Given, nargs=0, const=True, default=False,
            help="disturbance observer off (the conventional SMC of section 6.5)",
        )  # fmt: skip


def run_options(args: argparse.Namespace) -> dict:
    """The keyword arguments of :func:`make_config` that :func:`add_run_options` parsed
    (with --params, ``base``: the file's config)."""
    options = dict(history_length=args.history, dtype=args.dtype)
    options.update(integration=args.integration, substeps=args.substeps)
    if hasattr(args, "no_observer"):
        options["observer"] = not args.no_observer
    loaded = getattr(args, "params_file", None)
    if loaded is not None:
        options["base"] = loaded.config
    return options


def add_horizon(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--horizon", type=float, default=None, metavar="S",
        help="simulated time t_f in s (default 10; metric windows are clipped to it)",
    )  # fmt: skip


def add_surface(parser: argparse.ArgumentParser, default: str = "pd_mu", note: str = "") -> None:
    parser.add_argument(
        "--surface", action=_Given, default=default,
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
    base: fj.Config | None = None,
    **fields,
) -> fj.Config:
    """The Config of an experiment; with a horizon shorter than the paper's 10 s the metric
    windows (t_c = 3, t_p = 4.5, t_steady = 8 s) are clipped to it. ``fields`` are other
    Config fields (``fractional="soe"``, ...); the fields not set come from ``base`` (a
    --params file's config; default: flexjax.Config's defaults)."""
    start = fj.Config() if base is None else base
    changes = dict(surface=surface, observer=observer, history_length=history_length, dtype=dtype)
    if horizon is not None:
        changes["horizon"] = horizon
        if isinstance(horizon, (int, float)) and math.isfinite(horizon) and horizon > 0:
            for name in ("t_c", "t_p", "t_steady"):
                changes[name] = min(getattr(start, name), float(horizon))
    if base is None:
        return fj.Config(**changes, **fields)
    return base.replace(**changes, **fields)
