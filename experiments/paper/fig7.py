"""Fig. 7 of the paper: transient response of the four sliding surfaces.

(a) tip angle against the desired trajectory (51), deg; (b) contact force against F_d, N;
(c) coupling torque Gamma_l, N m; (d) control voltage u, V. Saved as a PNG (dpi 200) with the
plotted data as an NPZ beside it. Run ``flexjax fig7 [--out PATH] [--params FILE]``.
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

import flexjax as fj

from .. import options
from ..common import RESULTS_DIR, SURFACES, run_surfaces, series_numpy
from ..style import RAD2DEG, save_figure
from ..transients import PANELS, plot_panels

DEFAULT_OUT = RESULTS_DIR / "fig7.png"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--out", type=Path, default=DEFAULT_OUT, metavar="PATH",
        help=f"PNG to write, the data beside it as .npz (default: {DEFAULT_OUT})",
    )  # fmt: skip
    options.add_surfaces(parser)
    options.add_run_options(parser)
    options.add_params(parser, options.EVERY_SURFACE + " (the NPZ names the file: params_file)")


def run(args: argparse.Namespace) -> None:
    options.check_outputs({"--out": args.out, "--out (its .npz)": args.out.with_suffix(".npz")})
    params, path = options.loaded_params(args)
    png, npz = make_fig7(
        args.out, params, surfaces=args.surfaces, params_file=path, **options.run_options(args)
    )
    print(f"wrote {png}\nwrote {npz}")


def run_fig7(
    params: fj.Params | None = None, *, surfaces: Sequence[str] = SURFACES, **run_options
) -> dict[str, dict[str, np.ndarray]]:
    """Time series of each surface (``{surface: {series name: float64 array}}``);
    ``run_options``: ``observer``, ``history_length``, ``dtype``, as ``flexjax.Config``."""
    results = run_surfaces(surfaces, params, series=True, **run_options)
    return {surface: series_numpy(r.series) for surface, r in results.items()}


def save_data(
    runs: Mapping[str, Mapping[str, np.ndarray]],
    F_d: float,
    out: str | Path,
    params_file: str | None = None,
) -> Path:
    """The plotted data as NPZ: ``t``, ``theta_d_deg``, ``F_d``, ``surfaces`` and, per
    surface, ``<surface>__theta_t_deg``, ``__F_e_N``, ``__Gamma_l_Nm``, ``__u_V``; with a
    ``params_file`` (--params), its path as ``params_file``."""
    out = Path(out)
    first = next(iter(runs.values()))
    data = {
        "t": first["t"],
        "theta_d_deg": first["theta_d"] * RAD2DEG,
        "F_d": np.asarray(F_d, dtype=np.float64),
        "surfaces": np.asarray(list(runs)),
    }
    if params_file is not None:
        data["params_file"] = np.asarray(str(params_file))
    units = {"theta_t": "deg", "F_e": "N", "Gamma_l": "Nm", "u": "V"}
    for name, run in runs.items():
        for key, scale, _, _ in PANELS:
            data[f"{name}__{key}_{units[key]}"] = run[key] * scale
    return fj.save_npz_atomic(out, **data)


def make_fig7(
    out: str | Path = DEFAULT_OUT,
    params: fj.Params | None = None,
    params_file: str | None = None,
    **run_options,
) -> tuple[Path, Path]:
    """Simulate, plot and save Fig. 7; returns (PNG path, NPZ path). ``params_file``: the
    file ``params`` came from (recorded in the NPZ)."""
    params = fj.preset("paper") if params is None else params
    runs = run_fig7(params, **run_options)
    F_d = float(params.impedance.F_d)
    theta_c_deg = float(params.environment.theta_c) * RAD2DEG
    fig = plot_panels(runs, F_d, theta_c_deg=theta_c_deg)
    png = save_figure(fig, out)
    npz = save_data(runs, F_d, Path(out).with_suffix(".npz"), params_file)
    return png, npz
