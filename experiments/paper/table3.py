"""Table III of the paper: the four sliding surfaces with the paper preset (or with the
gains of a ``--params`` file, the same for every surface).

Run ``flexjax table3``. Prints our e_p, e_f, RMSE and RMSV beside the paper's values, with
the contact time, the steady force and max |u|.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

import flexjax as fj

from .. import options
from ..common import METRIC_KEYS, PAPER_TABLE3, SURFACES, metrics_dict, run_surfaces, surface_text


def add_arguments(parser: argparse.ArgumentParser) -> None:
    options.add_surfaces(parser)
    options.add_run_options(parser)
    options.add_params(parser, options.EVERY_SURFACE)
    parser.add_argument(
        "--json", type=Path, metavar="PATH",
        help="write the rows as JSON (with --params, each row names the file: params_file)",
    )  # fmt: skip


def run(args: argparse.Namespace) -> None:
    options.check_outputs({"--json": args.json})
    params, path = options.loaded_params(args)
    rows = run_table3(params, surfaces=args.surfaces, **options.run_options(args))
    rows = {surface: {**row, **options.params_record(path)} for surface, row in rows.items()}
    config = options.make_config(SURFACES[0], **options.run_options(args))
    setting = paper_setting(config)
    title = describe(not args.no_observer, args.history, args.dtype, params_file=path)
    if setting:
        title = title.replace(": ours beside the paper", f": NOT the paper's setting ({setting})")
    print(format_table3(rows, title=title))
    for row in rows.values():  # what each row was run at
        row.update(horizon_s=config.horizon, dt_s=config.dt, paper_setting=not setting)
    if args.json is not None:
        write_table3(args.json, rows)
        print(f"wrote {args.json}")


def run_table3(
    params: fj.Params | None = None, *, surfaces: Sequence[str] = SURFACES, **run_options
) -> dict[str, dict]:
    """Simulate each surface; ``{surface: {e_p_deg, ..., status}}`` (floats, status name).

    Args:
        params: the scenario (default: ``flexjax.preset("paper")``).
        surfaces: which sliding surfaces, in output order.
        run_options: ``observer``, ``history_length``, ``dtype``, as ``flexjax.Config``.
    """
    results = run_surfaces(surfaces, params, **run_options)
    return {surface: metrics_dict(r.metrics, METRIC_KEYS) for surface, r in results.items()}


def format_table3(rows: dict[str, dict], *, title: str | None = None) -> str:
    """Our metrics beside the paper's Table III, as a fixed-width text table."""
    pairs = (
        ("e_p_deg", "e_p [deg]"),
        ("e_f_N", "e_f [N]"),
        ("rmse", "RMSE"),
        ("rmsv_V", "RMSV [V]"),
    )
    head1 = f"{'surface':<16}" + "".join(f"{label:^17}" for _, label in pairs)
    head1 += f"{'t_contact':>10}{'F_steady':>10}{'max|u|':>8}  status"
    head2 = f"{'':<16}" + f"{'ours':>8} {'paper':>7} " * len(pairs)
    head2 += f"{'[s]':>10}{'[N]':>10}{'[V]':>8}"
    lines = [title] if title else []
    lines += [head1, head2, "-" * len(head1)]
    for surface, row in rows.items():
        paper = PAPER_TABLE3.get(surface, {})
        line = f"{surface_text(surface):<16}"
        for key, _ in pairs:
            ref = paper.get(key)
            line += f"{row[key]:>8.4f} " + (f"{ref:>7.4f} " if ref is not None else f"{'-':>7} ")
        line += f"{row['t_contact_s']:>10.3f}{row['f_steady_N']:>10.3f}{row['u_max_V']:>8.3f}"
        line += f"  {row['status']}"
        lines.append(line)
    lines += [
        "RMSE = e_p [deg] + e_f [N], as the paper adds them. The paper's RMSV (2.04-2.08 V)",
        "is out of reach in SI units (SPEC: it is the motor equation evaluated with degree",
        "numbers); ours is lower by construction.",
    ]
    return "\n".join(lines)


def paper_setting(config: fj.Config) -> str:
    """How ``config``'s time setting differs from the paper's Table III (10 s at T = 1 ms,
    the default windows); "" where it does not."""
    paper = fj.Config(surface=config.surface)
    fields = ("horizon", "dt", "t_c", "t_p", "t_steady")
    diff = [f"{k} {getattr(config, k):g} s, the paper's {getattr(paper, k):g} s" for k in fields
            if getattr(config, k) != getattr(paper, k)]  # fmt: skip
    return "; ".join(diff)


def write_table3(path, rows: dict[str, dict]) -> None:
    """Write ``{surface: {metric: value}}`` atomically as JSON."""
    fj.write_json_atomic(path, rows)


def describe(
    observer: bool, history_length: int | None, dtype: str, params_file: str | None = None
) -> str:
    history = "full" if history_length is None else f"{history_length} samples"
    source = "paper preset" if params_file is None else f"params {params_file}"
    return (
        f"Table III ({source}, {dtype}, GL history {history}, "
        f"observer {'on' if observer else 'off'}): ours beside the paper"
    )
