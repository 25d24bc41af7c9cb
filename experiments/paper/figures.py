"""The robustness figures (Figs. 8-12) as commands: their options, the PNG + NPZ + JSON they
write, and :class:`SweepFigure`, the spec of a figure that sweeps one parameter (Figs. 8, 9
and 10 are three specs run by :func:`run_sweep_figure`).
"""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import flexjax as fj

from .. import options
from .. import sweep as sw
from ..common import RESULTS_DIR, surface_tex
from ..plotting import Curve, Panel, plot_grid, save_curves
from ..plotting import sweep_curves as sequential_curves
from ..style import RAD2DEG, save_figure

SURFACE_NOTE = ", as the paper from section 6.2 on"


# ---------------------------------------------------------------------------------------
# Options of a figure command
# ---------------------------------------------------------------------------------------
def add_figure_options(
    parser: argparse.ArgumentParser, command: str, *, observer: bool = True
) -> None:
    """--out, --json, --surface, --horizon, the run options (--no-observer only with
    ``observer``), --params and the processes' options of a robustness figure."""
    default = RESULTS_DIR / f"{command}.png"
    parser.add_argument(
        "--out", type=Path, default=default, metavar="PATH",
        help=f"PNG to write, its plotted data beside it as .npz (default: {default})",
    )  # fmt: skip
    parser.add_argument(
        "--json", type=Path, default=None, metavar="PATH",
        help="per-scenario metrics and the paper's claims as JSON (default: --out as .json)",
    )  # fmt: skip
    options.add_surface(parser, note=SURFACE_NOTE)
    options.add_horizon(parser)
    options.add_run_options(parser, observer=observer)
    options.add_params(parser, options.VARIED)
    options.add_processes(parser)


def figure_options(args: argparse.Namespace) -> dict:
    """The keyword arguments of a figure function that :func:`add_figure_options` parsed,
    once the files it will write are known to be writable (``ValueError`` naming the option
    otherwise)."""
    options.check_outputs(
        {
            "--out": args.out,
            "--out (its .npz)": Path(args.out).with_suffix(".npz"),
            "--json": json_path_for(args.out, args.json),
        }
    )
    params, path = options.loaded_params(args)
    return dict(
        out=args.out, json_path=args.json, surface=args.surface, horizon=args.horizon,
        params=params, params_file=path, **options.run_options(args),
    )  # fmt: skip


def print_report(data: Mapping) -> None:
    """What a figure command prints: title, table, files written, verdicts."""
    print(sw.format_report(data))


def run_figure(args: argparse.Namespace, make: Callable[..., dict], **arguments) -> int | None:
    """A figure command: check its options and files, start or join its processes
    (--local-processes, --coordinator), then ``make(**arguments, **figure options)`` and
    (process 0) print the report."""
    kwargs = figure_options(args)
    options.make_config(args.surface, horizon=args.horizon, **options.run_options(args))
    launched = options.join_processes(args)
    if launched is not None:
        return launched
    data = make(**arguments, **kwargs)
    if fj.is_main_process():
        print_report(data)
    return None


# ---------------------------------------------------------------------------------------
# One-parameter sweeps (Figs. 8, 9, 10)
# ---------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class SweepFigure:
    """A figure sweeping one parameter: its command, what it sweeps, draws and claims.

    The title reads ``"<title>, <held> = <value> <unit>; <run>"``.
    """

    command: str  # the command and the default output name ("fig8")
    name: str  # the swept parameter (a key of sweep.SWEPT)
    values: tuple[float, ...]  # the paper's values
    title: str
    held: str  # the parameter named beside the title (a key of sweep.SWEPT)
    panels: Sequence[Panel] | Callable[[str], Sequence[Panel]]  # or the surface's panels
    claims: Callable[[sw.Sweep], list[dict]]  # the paper's claims, measured

    @property
    def figure(self) -> str:
        return f"Fig. {self.command.removeprefix('fig')}"

    @property
    def unit(self) -> str:
        return sw.PLAIN_UNITS[self.name]

    @property
    def default_out(self) -> Path:
        return RESULTS_DIR / f"{self.command}.png"

    def add_arguments(self, parser: argparse.ArgumentParser) -> None:
        """The options of the figure's command: those of every figure and --values."""
        add_figure_options(parser, self.command)
        parser.add_argument(
            "--values", type=float, nargs="+", default=list(self.values), metavar="X",
            help=f"values of the swept parameter [{self.unit}] (default: "
            f"{' '.join(f'{v:g}' for v in self.values)})",
        )  # fmt: skip

    def run(self, args: argparse.Namespace) -> int | None:
        """The figure's command: simulate, write, print the report."""
        return run_figure(args, run_sweep_figure, spec=self, values=args.values)


def run_sweep_figure(
    spec: SweepFigure,
    values: Sequence[float] | None = None,
    *,
    out: str | Path | None = None,
    json_path: str | Path | None = None,
    params: fj.Params | None = None,
    params_file: str | None = None,
    **run_options,
) -> dict:
    """Simulate, plot and save the figure of ``spec`` over ``values`` (default: the
    paper's); returns the JSON data (``scenarios``: one row per value with the swept
    parameter, the metrics, ``status``, ``outcome``, ``note``; ``claims``).
    ``params_file``: the file ``params`` came from (named in the JSON's run).
    ``run_options``: ``surface``, ``observer``, ``history_length``, ``dtype``,
    ``horizon``, ``base``."""
    values = spec.values if values is None else values
    sweep = sw.run_sweep({spec.name: values}, params=params, **run_options)
    held = sw.value_label(spec.held, sw.preset_value(sweep.params, spec.held))
    panels = spec.panels(sweep.config.surface) if callable(spec.panels) else spec.panels
    title = f"{spec.title}, {held}; {describe(sweep.config)}"
    curves, claims = sweep_curves(sweep, spec.name), spec.claims(sweep)
    out = spec.default_out if out is None else out
    return finish_figure(
        spec.figure, sweep, title=title, curves=curves, panels=panels, claims=claims, out=out,
        json_path=json_path, params_file=params_file,
    )  # fmt: skip


# ---------------------------------------------------------------------------------------
# Curves, titles, files
# ---------------------------------------------------------------------------------------
def tex_note(note: str) -> str:
    """An outcome note for a legend (mathtext symbols)."""
    return note.replace("F_e", "$F_e$").replace("t = ", "$t$ = ")


def curve_label(name: str, value: float, outcome: sw.Outcome) -> str:
    """``$k_e$ = 10 N/m``, with the outcome unless the scenario regulates."""
    label = sw.value_label(name, value)
    return label if outcome.tag == "regulates" else f"{label}: {tex_note(outcome.note)}"


def off_scale(outcome: sw.Outcome) -> bool:
    """A diverged or saturated run is drawn (up to where it froze) but sets no y range."""
    return outcome.tag in ("diverged", "saturated")


def outcome_curve(label: str, series, outcome: sw.Outcome, **look) -> Curve:
    """The curve of one scenario with its outcome (see :func:`off_scale`)."""
    return Curve(label, series, on_scale=not off_scale(outcome), end=outcome.end, **look)


def sweep_curves(sweep: sw.Sweep, name: str) -> list[Curve]:
    """One curve per scenario of a one-parameter sweep, in sequential colours."""
    values = sweep.values[name]
    return sequential_curves(
        sweep.series,
        [curve_label(name, v, o) for v, o in zip(values, sweep.outcomes)],
        shorts=[f"{sw.SWEPT[name][0]} = {v:g}" for v in values],
        on_scale=[not off_scale(o) for o in sweep.outcomes],
        ends=[o.end for o in sweep.outcomes],
    )


def describe(config: fj.Config, observer: bool = True) -> str:
    """``PD^mu SMC with observer, float64, t_f = 10 s`` for figure titles (``observer``:
    say whether the observer is on)."""
    history = "" if config.history_length is None else f", GL history {config.history_length}"
    on = " with observer" if config.observer else " without observer"
    return (
        f"{surface_tex(config.surface)} SMC{on if observer else ''}, {config.dtype}{history}, "
        f"$t_f$ = {config.horizon:g} s"
    )


def json_path_for(out: str | Path, json_path: str | Path | None) -> Path:
    """The JSON path: ``json_path``, or the PNG path with ``.json``."""
    return Path(out).with_suffix(".json") if json_path is None else Path(json_path)


def finish_figure(
    figure: str,
    sweep: sw.Sweep,
    *,
    title: str,
    curves: Sequence[Curve],
    panels: Sequence[Panel],
    claims: list[dict],
    out: str | Path,
    json_path: str | Path | None = None,
    rows: list[dict] | None = None,
    record: dict | None = None,
    extra: Mapping | None = None,
    params_file: str | None = None,
    **plot_options,
) -> dict:
    """Plot and save the PNG (+ its data as NPZ) and the JSON; return the JSON data.

    The JSON holds ``figure``, ``title``, ``run`` (with a ``params_file``, its path),
    ``extra``'s keys, ``scenarios`` (one row per scenario), ``claims`` (``{"claim",
    "holds", "measured"}``) and ``files``. With several processes only process 0 writes.
    """
    params = sweep.params
    png, npz, path = Path(out), Path(out).with_suffix(".npz"), json_path_for(out, json_path)
    if fj.is_main_process():
        fig, _ = plot_grid(
            curves,
            panels,
            F_d=float(params.impedance.F_d),
            theta_c_deg=float(params.environment.theta_c) * RAD2DEG,
            v_sat=float(params.plant.v_sat),
            title=title,
            **plot_options,
        )
        png = save_figure(fig, out)
        npz = save_curves(curves, panels, npz)
    data = {
        "figure": figure,
        "title": title,
        "run": {
            **(sweep.record() if record is None else record),
            **options.params_record(params_file),
        },
        **(extra or {}),
        "scenarios": sweep.rows() if rows is None else rows,
        "claims": claims,
        "files": [str(png), str(npz), str(path)],
    }
    if fj.is_main_process():
        fj.write_json_atomic(path, data)
    return data
