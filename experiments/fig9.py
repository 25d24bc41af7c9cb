"""Fig. 9 of the paper (section 6.2): the environment damping v_e.

v_e in {0.1, 0.3, 1, 3, 10} N s/m at k_e = 100 N/m, PD^mu SMC with the observer: the
panels of Fig. 8 ((a) contact force, (b) its detail at the collision, (c) control voltage,
(d) its detail), the PNG with its data as NPZ, a JSON of per-scenario metrics from one
``flexjax.simulate_batch`` and a verdict per claim of the paper. Run
``flexjax fig9 [--out PATH] [--json PATH] [--surface S]``.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

import flexjax as fj

from . import sweep as sw
from .common import RESULTS_DIR
from .fig8 import PANELS, environment_claims

FIGURE = "Fig. 9"
NAME = "v_e"
VALUES = (0.1, 0.3, 1.0, 3.0, 10.0)
DEFAULT_OUT = RESULTS_DIR / "fig9.png"


def run_fig9(
    values: Sequence[float] = VALUES,
    *,
    out: str | Path = DEFAULT_OUT,
    json_path: str | Path | None = None,
    surface: str = "pd_mu",
    observer: bool = True,
    history_length: int | None = None,
    dtype: str = "float64",
    horizon: float | None = None,
    params: fj.Params | None = None,
) -> dict:
    """Simulate, plot and save Fig. 9; returns the JSON data (``scenarios``: one row per
    v_e with ``v_e``, the metrics, ``status``, ``outcome``, ``note``; ``claims``)."""
    sweep = sw.run_sweep(
        {NAME: values},
        params=params,
        surface=surface,
        observer=observer,
        history_length=history_length,
        dtype=dtype,
        horizon=horizon,
    )
    k_e = float(sweep.params.environment.k_e)
    return sw.finish_figure(
        FIGURE,
        sweep,
        title=f"Environment damping, $k_e$ = {k_e:g} N/m; {sw.describe(sweep.config)}",
        curves=sw.sweep_curves(sweep, NAME),
        panels=PANELS,
        claims=environment_claims(sweep, NAME, "environment damping v_e"),
        out=out,
        json_path=json_path,
    )


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m experiments.fig9``: the same as ``flexjax fig9``."""
    from .cli import main as cli_main

    return cli_main(["fig9", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
