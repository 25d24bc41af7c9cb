"""``flexjax identify``: the plant and the wall fitted to logged traces (``flexjax.identify``).

    flexjax identify --closed-loop task.csv --open-loop excitation.csv --validate held_out.csv

writes to ``--out-dir`` (default results/identify): ``identified.json`` (a params file every
command's ``--params`` reads), ``identify.json`` (estimates, standard errors, 95 % intervals,
correlations, warnings, per-trace fits, validation, statistics), ``fit_<k>_<kind>.png`` per
trace and ``estimates.png``. ``--synthetic SEED`` first writes a seeded arm's traces (made by
the independent NumPy reference loop) under ``<out-dir>/traces`` and fits those. Ctrl-C
keeps the best point so far (``identify.json`` says ``"interrupted": true``) and exits 130.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import flexjax as fj

from .. import options
from ..common import enable_x64

OUTPUTS = ("identified.json", "identify.json", "estimates.png")
KINDS = {"open": "open", "closed": "closed"}


def _noise(text: str) -> tuple[str, float]:
    channel, sep, value = text.partition("=")
    if not sep:
        raise argparse.ArgumentTypeError(f"{text!r}: allowed CHANNEL=SIGMA, e.g. gamma_l=0.01")
    try:
        return channel, options.positive(value)
    except argparse.ArgumentTypeError as exc:
        raise argparse.ArgumentTypeError(f"{text!r}: {exc}") from None


def _range(text: str) -> tuple[str, tuple[float, float]]:
    name, sep, span = text.partition("=")
    low, colon, high = span.partition(":")
    if not (sep and colon):
        raise argparse.ArgumentTypeError(
            f"{text!r}: allowed NAME=LOW:HIGH, e.g. environment.k_e=10:1000"
        )
    return name, (options.positive(low), options.positive(high))


def _validate(text: str) -> tuple[str, str]:
    kind, sep, path = text.partition(":")
    if sep and kind in KINDS:
        return kind, path
    return "open", text


def add_arguments(parser: argparse.ArgumentParser) -> None:
    data = parser.add_argument_group("traces (CSV or NPZ, columns t,u,theta_l,gamma_l)")
    data.add_argument("--closed-loop", nargs="+", action="extend", default=[], metavar="FILE",
                      help="logged under flexjax's controller (the --params gains, nominal "
                      "model and surface); compared on theta_l, gamma_l and u")  # fmt: skip
    data.add_argument("--open-loop", nargs="+", action="extend", default=[], metavar="FILE",
                      help="its u replayed into the plant from rest; compared on theta_l and "
                      "gamma_l")  # fmt: skip
    data.add_argument("--validate", nargs="+", action="extend", default=[], type=_validate,
                      metavar="[open:|closed:]FILE", help="held-out traces, simulated with the "
                      "estimate, not fitted (default kind: open)")  # fmt: skip
    data.add_argument("--synthetic", type=options.count(0, 10**6), default=None, metavar="SEED",
                      help="write the traces of a seeded arm (10-30 %% from the preset, a "
                      "random wall; the recovery study's) under OUT_DIR/traces and fit "
                      "them")  # fmt: skip
    fit = parser.add_argument_group("the fit")
    fit.add_argument("--free", nargs="+", default=None, metavar="NAME",
                     help="fitted fields of plant / environment / nominal (default: "
                     + " ".join(fj.IDENTIFY_FREE) + ")")  # fmt: skip
    options.add_params(parser, "; its params are the start and everything not fitted")
    fit.add_argument("--noise", nargs="+", action="extend", default=[], type=_noise,
                     metavar="CH=SIGMA", help="a channel's noise level (theta_l rad, gamma_l "
                     "N m, u V); default: its residual RMS after a first fit")  # fmt: skip
    fit.add_argument("--range", nargs="+", action="extend", default=[], type=_range,
                     metavar="NAME=LO:HI", help="search range scanned before the descent "
                     "(default: environment.k_e=10:1000 environment.v_e=0.1:10)")  # fmt: skip
    fit.add_argument("--scan-points", type=options.count(2, 100_000), default=256,
                     help="runs of each fine scan (default 256)")  # fmt: skip
    fit.add_argument("--starts", type=options.count(1, 100), default=4,
                     help="descents from the best local minima of each scan "
                     "(default 4)")  # fmt: skip
    out = parser.add_argument_group("output")
    out.add_argument("--out-dir", type=Path, default=Path("results/identify"))
    out.add_argument("--no-figures", action="store_true", help="write the JSON files only")


def _experiments(args) -> tuple[list, list]:
    fitted = [fj.Experiment("closed", fj.read_trace(p)) for p in args.closed_loop]
    fitted += [fj.Experiment("open", fj.read_trace(p)) for p in args.open_loop]
    checked = [fj.Experiment(kind, fj.read_trace(p)) for kind, p in args.validate]
    return fitted, checked


def _synthetic(args, directory: Path) -> tuple[list, list, dict]:
    from .truth import reference_traces, true_arm

    if args.closed_loop or args.open_loop:
        raise ValueError("--synthetic makes its own traces; allowed: --synthetic without "
                         "--closed-loop / --open-loop")  # fmt: skip
    truth = true_arm(args.synthetic)
    closed, opened, held_out = reference_traces(truth, args.synthetic)
    folder = directory / "traces"
    folder.mkdir(parents=True, exist_ok=True)
    for label, e in (("closed_loop", closed), ("open_loop", opened), ("held_out", held_out)):
        path = folder / f"{label}.csv"
        fj.write_trace(path, e.trace)
        print(f"wrote {path}")
    values = {f"{g}.{f}": float(getattr(getattr(truth, g), f))
              for g, f in (n.split(".") for n in fj.IDENTIFY_FREE)}  # fmt: skip
    read = [fj.Experiment(e.kind, fj.read_trace(folder / f"{label}.csv"))
            for label, e in (("closed_loop", closed), ("open_loop", opened))]  # fmt: skip
    return read, [fj.Experiment("open", fj.read_trace(folder / "held_out.csv"))], values


def run(args: argparse.Namespace) -> int | None:
    directory = args.out_dir
    options.check_folder(directory, OUTPUTS, what="--out-dir")
    if args.synthetic is None:
        if not (args.closed_loop or args.open_loop):
            raise ValueError("no trace to fit; allowed: --closed-loop FILE and/or --open-loop "
                             "FILE (or --synthetic SEED)")  # fmt: skip
        fitted, checked = _experiments(args)  # each file read and checked before any work
    enable_x64()
    loaded = getattr(args, "params_file", None)
    params = None if loaded is None else loaded.params
    config = None if loaded is None else loaded.config
    kwargs = dict(params=params, config=config, noise=dict(args.noise) or None,
                  ranges=dict(args.range) or None, scan_points=args.scan_points,
                  starts=args.starts, progress=sys.stderr.isatty())  # fmt: skip
    if args.free is not None:
        kwargs["free"] = args.free
    if args.synthetic is None:  # every argument checked before any work
        fj.check_identify(fitted, validate=checked, **{k: v for k, v in kwargs.items()
                                                        if k != "progress"})  # fmt: skip
    seen = [name for name, _ in args.noise + args.range]
    for name in {n for n in seen if seen.count(n) > 1}:
        raise ValueError(f"{name} is given twice in --noise / --range; allowed: once each")
    with fj.hold_folder(directory, what="--out-dir"):
        truth = None
        if args.synthetic is not None:
            fitted, checked, truth = _synthetic(args, directory)
        try:
            result = fj.identify(fitted, validate=checked, **kwargs)
        except fj.IdentifyInterrupted as stop:
            _write(directory, stop.result, fitted, checked, args, truth, figures=False)
            raise KeyboardInterrupt from None
        _write(directory, result, fitted, checked, args, truth, figures=not args.no_figures)
    _report(result, truth)
    return 0


def _write(directory, result, fitted, checked, args, truth, *, figures: bool) -> None:
    record = result.to_dict()
    for entry, e in zip(record["traces"], fitted):
        entry["file"] = e.trace.name
    for entry, e in zip(record["validation"], checked):
        entry["file"] = e.trace.name
    if truth is not None:
        record["truth"] = truth
    loaded = getattr(args, "params_file", None)
    record["params_file"] = None if loaded is None else str(loaded.path)
    fj.write_json_atomic(directory / "identified.json", result.params_file())
    fj.write_json_atomic(directory / "identify.json", _finite(record))
    print(f"wrote {directory / 'identified.json'}\nwrote {directory / 'identify.json'}")
    if not figures:
        return
    from .figures import save_estimates, save_fit

    fits = list(zip(fitted, result.traces)) + list(zip(checked, result.validation))
    for k, (e, fit) in enumerate(fits, 1):
        label = e.kind if k <= len(fitted) else f"{e.kind}_validation"
        model = result.models[k - 1]
        print(f"wrote {save_fit(directory / f'fit_{k}_{label}.png', e, model, fit)}")
    print(f"wrote {save_estimates(directory / 'estimates.png', result, truth)}")


def _finite(value):
    """JSON without NaN / inf: an unbounded interval end or an unknown correlation is null."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    return value


def _report(result: fj.Identification, truth: dict | None) -> None:
    width = max(len(e.name) for e in result.estimates)
    for e in result.estimates:
        line = f"{e.name:<{width}}  {e.estimate:12.6g}"
        if e.identifiable:
            line += f"  +- {e.std_error:.3g}  (95 %: {e.ci95[0]:.6g} .. {e.ci95[1]:.6g})"
        else:
            line += "  not identifiable"
        if truth and e.name in truth:
            line += f"  truth {truth[e.name]:.6g}"
        print(line)
    for fit in result.traces + result.validation:
        parts = ", ".join(f"{c} {v:.1f} %" for c, v in fit.fit_percent.items())
        print(f"fit of {fit.name}: {parts}")
    stats = result.stats
    print(f"{stats['iterations']} iterations, {stats['simulations']} simulations, "
          f"{stats['wall_s']:.1f} s")  # fmt: skip
    for warning in result.warnings:
        print(f"warning: {warning}", file=sys.stderr)
