"""Table III of the paper: the four sliding surfaces with the paper preset.

Run ``flexjax table3`` (or ``python -m experiments.table3``). Prints our e_p, e_f, RMSE and
RMSV beside the paper's values, with the contact time, the steady force and max |u|.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

import flexjax as fj

from .common import (
    METRIC_KEYS,
    PAPER_TABLE3,
    SURFACE_TEXT,
    SURFACES,
    enable_x64,
    make_config,
    metrics_dict,
    write_json,
)


def run_table3(
    params: fj.Params | None = None,
    *,
    surfaces: Sequence[str] = SURFACES,
    observer: bool = True,
    history_length: int | None = None,
    dtype: str = "float64",
) -> dict[str, dict]:
    """Simulate each surface; ``{surface: {e_p_deg, ..., status}}`` (floats, status name).

    Args:
        params: the scenario (default: ``flexjax.preset("paper")``).
        surfaces: which sliding surfaces, in output order.
        observer, history_length, dtype: as ``flexjax.Config``.
    """
    if dtype == "float64":
        enable_x64()
    params = fj.preset("paper") if params is None else params
    rows = {}
    for surface in surfaces:
        config = make_config(surface, observer=observer, history_length=history_length, dtype=dtype)
        result = fj.simulate(params, config, series=False)
        rows[surface] = metrics_dict(result.metrics, METRIC_KEYS)
    return rows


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
        line = f"{SURFACE_TEXT.get(surface, surface):<16}"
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


def write_table3(path, rows: dict[str, dict]) -> None:
    """Write ``{surface: {metric: value}}`` atomically as JSON."""
    write_json(path, rows)


def describe(observer: bool, history_length: int | None, dtype: str) -> str:
    history = "full" if history_length is None else f"{history_length} samples"
    return (
        f"Table III (paper preset, {dtype}, GL history {history}, "
        f"observer {'on' if observer else 'off'}): ours beside the paper"
    )


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m experiments.table3``: the same as ``flexjax table3``."""
    from .cli import main as cli_main

    return cli_main(["table3", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
