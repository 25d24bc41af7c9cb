"""``flexjax simulate``: one closed-loop run of the paper preset (or of a ``--params`` file)
with parameters changed on the command line; prints its metrics, optionally writes them as
JSON and a Fig. 7-style PNG.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import flexjax as fj

from . import common, options

# Override name of common.PARAMETERS -> help; the option is --name with "-" for "_".
PARAMETER_HELP = {
    "k_e": "environment stiffness k_e [N/m]",
    "v_e": "environment damping v_e [N s/m]",
    "m": "payload m of the true plant [kg]",
    "v": "viscous friction v of the true plant [kg m^2/s]",
    "gamma_c": "Coulomb friction of the true plant [N m]",
    "k_e_star": "hypothetical object stiffness k_e* [N/m]",
    "F_d": "desired contact force F_d [N]",
    "S_p": "surface coefficient S_p",
    "S_i": "surface coefficient S_i",
    "S_d": "surface coefficient S_d > 0",
    "mu": "derivative order mu in (0, 1]",
    "lam": "integral order lambda in (0, 1]",
    "k_s": "feedback gain k_s",
    "k_st": "switching gain k_st",
    "L": "observer gain dp/dsigma, both phases [1/s]",
    "phi": "boundary layer of sat()",
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    options.add_surface(parser)
    options.add_horizon(parser)
    options.add_run_options(parser)
    options.add_params(parser, "; the parameter options below change the file's values")
    preset = fj.preset("paper")
    group = parser.add_argument_group(
        "parameters (default: the paper preset; --m, --v, --gamma-c change the true plant, "
        "the nominal model keeps the preset)"
    )
    for name, text in PARAMETER_HELP.items():
        where, fields = common.PARAMETERS[name]
        value = float(getattr(getattr(preset, where), fields[0]))
        group.add_argument(
            "--" + name.replace("_", "-"), dest=name, type=float, default=None, metavar="X",
            help=f"{text} (preset: {value:g})",
        )  # fmt: skip
    out = parser.add_argument_group("output")
    out.add_argument("--json", type=Path, metavar="PATH", help="write the metrics as JSON")
    out.add_argument("--plot", type=Path, metavar="PATH", help="write a Fig. 7-style PNG")


def run(args: argparse.Namespace) -> None:
    options.check_outputs({"--json": args.json, "--plot": args.plot})
    overrides = {name: getattr(args, name) for name in PARAMETER_HELP}
    overrides = {k: v for k, v in overrides.items() if v is not None}
    loaded, path = options.loaded_params(args)
    params, config, result = common.run_single(
        overrides,
        params=loaded,
        surface=args.surface,
        horizon=args.horizon,
        series=args.plot is not None,
        **options.run_options(args),
    )
    try:
        fj.check_lyapunov(params.gains)
    except ValueError as exc:
        print(f"note: {exc} (a sufficient condition only)", file=sys.stderr)
    metrics = common.metrics_dict(result.metrics, common.RUN_METRIC_KEYS)
    record = {**common.run_record(config, overrides), **options.params_record(path)}
    print(common.format_run(record))
    print(common.format_metrics(metrics))
    if args.json is not None:
        fj.write_json_atomic(args.json, {"run": record, "metrics": metrics})
        print(f"wrote {args.json}")
    if args.plot is not None:
        from .transients import save_run_plot

        save_run_plot(args.plot, params, config.surface, result.series, common.format_run(record))
        print(f"wrote {args.plot}")
