"""The fidelity study: which Table III differences come from the fractional operator, which
from the paper's units and which from values the paper never gives -- measured, not guessed.

Run ``flexjax fidelity`` (``--quick`` for a reduced study). It writes ``results/fidelity.json``,
the report ``results/fidelity.md`` with four figures beside it (``fidelity_operator.png``,
``fidelity_gamma_c.png``, ``fidelity_phi.png``, ``fidelity_degree.png``) and, in the full
study, the committed copy ``docs/fidelity.md``. Run it from the repository root.

1. **Operator.** Table III under Grunwald-Letnikov full memory (the default), GL short memory
   (``history_length`` 1000 samples), the sum-of-exponentials GL (``soe``, the same sums) and
   the Oustaloup/CRONE filter the paper used (orders N = 3, 5, 7, band 1e-3...1e3 rad/s, plus a
   few other bands). PD and PID have no fractional operator: their rows are the same under every
   method by construction (no operator is built for them), so they are run once.
2. **Values the paper never gives** (VARIANTS of the preset, never new defaults):
   the Coulomb friction Gamma_c (sweep, and the Gamma_c that reproduces the paper's e_p of each
   surface, found by a bracketed Illinois false-position search) and the boundary layer phi of
   sat() (sweep; and along the curve where Gamma_c is refitted to the paper's e_p at each phi,
   the e_f it leaves, i.e. whether one (Gamma_c, phi) pair reproduces the paper's e_p and e_f).
3. **The paper's units.** Hypotheses that the paper evaluated the motor equation (4) with
   angles in degree numbers: J and v multiplied by 180/pi in the true plant, in the controller's
   nominal model, in both, or only one of the two terms; the inner loop computed in degree
   numbers; and the degree-number motor equation evaluated along the desired trajectory (ideal
   tracking) and along our closed-loop trajectory. All are Params replacements or
   post-processing; they are physically inconsistent and stay out of the presets.

Sweeps use ``flexjax.simulate_batch``: for each Config all the scenarios of a surface share one
batch layout and one chunk size, hence one compile (the searches reuse it).

Modules by job: :mod:`.plan` (what runs), :mod:`.runs` (scenarios, the Gamma_c search),
:mod:`.voltage` (the motor equation's voltages), :mod:`.study` (the runs and their results),
:mod:`.analysis` (the sentences), :mod:`.plots` (the figures), :mod:`.report` (Markdown, files).
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import flexjax as fj

from .. import options
from ..common import RESULTS_DIR
from .analysis import conclusion, findings
from .plan import COLUMNS, DEG, FULL, QUICK, VARIANTS, Plan, Variant
from .plots import FIGURES, figure_path, write_figures
from .report import format_markdown, write_outputs
from .runs import Runner, crossings, grid_bracket, match_gamma_c, scenario
from .study import run_fidelity
from .voltage import ideal_tracking_voltage, rms_by_phase

__all__ = [
    "COLUMNS", "DEG", "DOCS_PATH", "FIGURES", "FULL", "QUICK", "VARIANTS", "Plan", "Runner",
    "Variant", "add_arguments", "check_outputs", "conclusion", "crossings", "figure_path",
    "findings", "format_markdown", "grid_bracket", "ideal_tracking_voltage", "match_gamma_c",
    "rms_by_phase", "run", "run_fidelity", "scenario", "write_figures", "write_outputs",
]  # fmt: skip

DOCS_PATH = Path("docs") / "fidelity.md"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``flexjax fidelity``."""
    parser.add_argument(
        "--quick", action="store_true",
        help="reduced study (PD^mu only, Oustaloup N = 5, 3-point sweeps; about a minute)",
    )  # fmt: skip
    parser.add_argument(
        "--surfaces", nargs="+", default=None, metavar="SURFACE",
        help=f"sliding surfaces (default: all of {', '.join(fj.SURFACES)}; --quick: pd_mu)",
    )  # fmt: skip
    parser.add_argument(
        "--out-dir", type=Path, default=RESULTS_DIR, metavar="DIR",
        help=f"folder of fidelity.json, fidelity.md and the PNGs (default: {RESULTS_DIR})",
    )  # fmt: skip
    parser.add_argument(
        "--docs", default=None, metavar="PATH|none",
        help=f"committed copy of the report (default: {DOCS_PATH} for the full study, none "
        "with --quick)",
    )  # fmt: skip
    parser.add_argument("--no-figures", action="store_true", help="skip the PNGs")


def _plan(args: argparse.Namespace) -> Plan:
    plan = QUICK if args.quick else FULL
    if args.surfaces:
        unknown = [s for s in args.surfaces if s not in fj.SURFACES]
        if unknown:
            raise ValueError(f"--surfaces {unknown}: allowed: {list(fj.SURFACES)}")
        plan = dataclasses.replace(plan, surfaces=tuple(args.surfaces))
    return plan


def _docs(args: argparse.Namespace) -> Path | str | None:
    if args.docs is None:
        return None if args.quick else DOCS_PATH
    return None if args.docs.lower() == "none" else args.docs


def check_outputs(out_dir: str | Path, docs: str | Path | None, *, figures: bool) -> None:
    """``ValueError`` naming ``--out-dir`` or ``--docs`` unless every file the study writes
    (:func:`write_outputs`) can be written."""
    names = ["fidelity.json", "fidelity.md"]
    names += [figure_path(out_dir, name).name for name in FIGURES] if figures else []
    options.check_folder(out_dir, names, what="--out-dir")
    options.check_outputs({"--docs": docs})


def run(args: argparse.Namespace) -> None:
    """``flexjax fidelity``: check the options and paths, run the study, print the findings,
    write the files."""
    plan, docs = _plan(args), _docs(args)
    check_outputs(args.out_dir, docs, figures=not args.no_figures)
    print(f"fidelity study ({'quick' if plan.quick else 'full'}): "
          f"{', '.join(fj.get_surface(s).label for s in plan.surfaces)}", flush=True)  # fmt: skip
    data = run_fidelity(plan, log=lambda text: print(text, flush=True))
    print()
    print(data["conclusion"])
    for col, label in COLUMNS:
        print(f"\n{label}: {data['findings'][col]}")
    print()
    for path in write_outputs(data, args.out_dir, docs=docs, figures=not args.no_figures):
        print(f"wrote {path}")
    print(f"({data['meta']['runs']} runs in {data['meta']['elapsed_s']:.0f} s)")
