"""The ``flexjax`` command line (also ``python -m experiments``): ``flexjax simulate |
table3 | fig7 ...``.

Each command is one entry of :data:`COMMANDS`: the module that implements it and a help
line. A command module exposes ``add_arguments(parser)`` and ``run(args)`` (returning an
exit code or None) and is imported only when its command runs (``flexjax --help`` imports
none). This file sets the matplotlib backend, parses and calls. Every expected failure is
one line on stderr and exit code 2: a usage error (argparse's message, naming the option), a
``ValueError`` (flexjax and the commands name the field, option or path, the value and what
is allowed; commands check their paths and options before any computation) and an
``OSError`` (with its path). A traceback means a bug. To add a command, write its module and
register it here. ``args.argv`` is the command line, for commands that start copies of
themselves (``--local-processes``); the error of a failed copy is that one line, once.
"""

from __future__ import annotations

import argparse
import importlib
import signal
import sys
import threading
from collections.abc import Iterable, Sequence
from types import ModuleType
from typing import NamedTuple

import flexjax as fj

PROG = "flexjax"


class Command(NamedTuple):
    module: str  # imported when the command runs
    help: str


COMMANDS: dict[str, Command] = {
    "simulate": Command("experiments.simulate", "one closed-loop run; print its metrics"),
    "table3": Command("experiments.paper.table3", "Table III: the four surfaces beside the paper"),
    "fig7": Command("experiments.paper.fig7", "Fig. 7: transient response of the four surfaces"),
    "tune": Command(
        "experiments.tune.command", "gradient tuning of the gains vs CMA-ES and random search"
    ),
    "tune-study": Command(
        "experiments.tune.study", "every tuning method on every problem, several seeds (JSON)"
    ),
    "landscape": Command(
        "experiments.tune.landscape", "J along segments between tuned optima, both integrations"
    ),
    "fig8": Command("experiments.paper.fig8", "Fig. 8: environment stiffness k_e sweep"),
    "fig9": Command("experiments.paper.fig9", "Fig. 9: environment damping v_e sweep"),
    "fig10": Command("experiments.paper.fig10", "Fig. 10: hypothetical stiffness k_e* sweep"),
    "fig11": Command("experiments.paper.fig11", "Fig. 11: payload m x viscous friction v"),
    "fig12": Command("experiments.paper.fig12", "Fig. 12: observer on vs conventional SMC"),
    "robustness": Command(
        "experiments.robustness", "Monte Carlo report over random plants and environments"
    ),
    "fidelity": Command(
        "experiments.fidelity", "Table III vs the paper: operator, units, missing values"
    ),
    "convergence": Command(
        "experiments.convergence", "does J depend on the plant's step? both integrations"
    ),
    "identify": Command(
        "experiments.identify.command", "fit the plant and the wall to logged traces"
    ),
    "bench": Command(
        "experiments.bench", "performance suite: throughput, gradient cost, memory, targets"
    ),
}


class Parser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line (the option and what is wrong)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def load(name: str) -> ModuleType:
    """The module of command ``name`` (imported on first use)."""
    return importlib.import_module(COMMANDS[name].module)


def build_parser(commands: Iterable[str] | None = None) -> argparse.ArgumentParser:
    """The parser of every command; the arguments only of ``commands`` (default: all, which
    imports every command module)."""
    full = set(COMMANDS if commands is None else commands)
    parser = Parser(
        prog=PROG,
        allow_abbrev=False,
        description="Fractional-order sliding-mode impedance control of a flexible arm: "
        "simulations and the paper's experiments.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {fj.__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, command in COMMANDS.items():
        sub_parser = sub.add_parser(
            name, help=command.help, description=command.help, allow_abbrev=False
        )
        if name in full:
            load(name).add_arguments(sub_parser)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code (0 ok, 2 bad usage or value)."""
    import matplotlib

    matplotlib.use("Agg")  # files only; a notebook importing the commands keeps its backend
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(argv[:1] if argv and argv[0] in COMMANDS else ())
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse has printed its message (or --help)
        return exc.code if isinstance(exc.code, int) else 0
    args.argv = argv
    prefix = f"{PROG} {args.command}: error: "
    import flexjax as fj

    interrupts = _Interrupts()
    try:
        if threading.current_thread() is threading.main_thread():  # Ctrl-C: KeyboardInterrupt
            signal.signal(signal.SIGINT, signal.default_int_handler)
            interrupts.watch()
        fj.use_compilation_cache()  # a second run on this machine loads what the first compiled
        code = load(args.command).run(args)
        if interrupts.swallowed:  # Ctrl-C came, was swallowed, and the command still ended
            raise KeyboardInterrupt
    except (ValueError, OSError) as exc:
        print(prefix + error_line(exc).replace(prefix, ""), file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # Ctrl-C: what was saved stays (checkpoints are atomic)
        print(f"{PROG} {args.command}: interrupted (Ctrl-C); the files it wrote are complete",
              file=sys.stderr)  # fmt: skip
        return 130
    finally:
        interrupts.stop()
    return 0 if code is None else int(code)


class _Interrupts:
    """Ctrl-C that Python would lose. A KeyboardInterrupt is raised in whatever Python code
    the main thread runs; raised inside a garbage-collector callback (JAX registers one) or a
    finalizer, Python prints it as an "Exception ignored in ..." traceback and goes on. While
    a command runs, such a KeyboardInterrupt prints nothing: SIGINT is sent again a moment
    later, so it lands in the command's own code, and a command that still ends is reported
    interrupted."""

    def __init__(self):
        self.swallowed = False
        self._hook = None
        self._timer = None

    def watch(self) -> None:
        self._hook = sys.unraisablehook
        sys.unraisablehook = self._unraisable

    def _unraisable(self, unraisable) -> None:
        if not issubclass(unraisable.exc_type, KeyboardInterrupt):
            self._hook(unraisable)
            return
        self.swallowed = True
        if self._timer is None or not self._timer.is_alive():
            # sent from another thread a moment later, not from here: this hook itself may
            # run inside a collector callback, where the next KeyboardInterrupt is lost too
            self._timer = threading.Timer(0.01, signal.raise_signal, (signal.SIGINT,))
            self._timer.daemon = True
            self._timer.start()

    def stop(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
        if self._hook is not None:
            sys.unraisablehook = self._hook
            self._hook = None


def error_line(exc: ValueError | OSError) -> str:
    """The one-line message of an expected failure: an ``OSError`` as its reason and path(s)
    (``Permission denied: results/x.json``), a ``ValueError`` as its text."""
    if isinstance(exc, OSError) and exc.strerror:
        paths = [str(p) for p in (exc.filename, exc.filename2) if p is not None]
        text = ": ".join([exc.strerror, " -> ".join(paths)] if paths else [exc.strerror])
    else:
        text = str(exc) or type(exc).__name__
    return " ".join(text.split())


def run_script(main_function, prog: str) -> int:
    """Run a ``python -m experiments...`` script's ``main()`` as the commands run: a
    ``ValueError`` or ``OSError`` is one line on stderr and exit 2, Ctrl-C exit 130."""
    try:
        code = main_function()
    except (ValueError, OSError) as exc:
        print(f"{prog}: error: {error_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{prog}: interrupted (Ctrl-C); the files it wrote are complete", file=sys.stderr)
        return 130
    return 0 if code is None else int(code)
