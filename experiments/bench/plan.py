"""What one run of the suite measures (the default, ``--quick`` and ``--full`` plans) and
the plan the command-line options make."""

from __future__ import annotations

import argparse
import dataclasses
import os
from collections.abc import Sequence

import flexjax as fj

from .settings import FRACTIONAL_SURFACES, GRADIENT_MODES, METHODS, n_ops, parse_method

ALL_CORES = os.cpu_count() or 1


@dataclasses.dataclass(frozen=True)
class Plan:
    """What one run of the suite measures: the product of surfaces x methods x dtypes x
    sizes x devices (several devices only from ``multi_min_size`` scenarios on), plus the
    ``extra`` rows (surface, size, dtype, method, devices[, integration]), all on the
    converged (hybrid) plant unless an extra row names ``"paper"``, and the gradient rows."""

    surfaces: tuple[str, ...] = ("pd_mu",)
    sizes: tuple[int, ...] = (1, 64, 256)
    dtypes: tuple[str, ...] = ("float64",)
    methods: tuple[str, ...] = METHODS
    devices: tuple[int, ...] = (1, ALL_CORES)
    multi_min_size: int = 256
    extra: tuple[tuple, ...] = (
        ("pd_mu", 256, "float32", "soe", 1),
        ("pi_lambda_d_mu", 256, "float64", "gl-full", 1),
        ("pi_lambda_d_mu", 256, "float64", "soe", 1),
        ("pi_lambda_d_mu", 256, "float64", "gl-full", ALL_CORES),
        ("pi_lambda_d_mu", 256, "float64", "soe", ALL_CORES),
        ("pd", 1, "float64", "-", 1),  # the loop body without a fractional operator
        ("pd", 256, "float64", "-", 1),
        ("pd", 256, "float64", "-", ALL_CORES),
        ("pd", 1024, "float64", "-", ALL_CORES),  # against the compiled scalar loop
        # the converged plant against the paper integration, the same scenarios
        ("pd", 1024, "float64", "-", ALL_CORES, "paper"),
        ("pd_mu", 256, "float64", "soe", 1, "paper"),
        ("pd_mu", 16, "float64", "soe", 1, "hybrid"),
        ("pd_mu", 16, "float64", "soe", 1, "paper"),
    )
    gradient_surfaces: tuple[str, ...] = ("pd_mu",)
    gradient_methods: tuple[str, ...] = METHODS
    gradient_modes: tuple[str, ...] = GRADIENT_MODES
    gradient_size: int = 64
    horizon: float | None = None
    repeats: int = 3
    gradient_repeats: int = 2
    max_repeat_s: float = 12.0
    reference_repeats: int = 1
    micro: bool = True
    isolate: bool = True
    compile_surfaces: tuple[str, ...] = ("pd", "pd_mu")  # simulate_batch of 100, 256, 1000
    paper_twins: bool = False  # every throughput row also on the paper integration

    def throughput_specs(self) -> list[tuple]:
        """(surface, size, dtype, method, devices, integration) of every throughput row."""
        specs = []
        for surface in self.surfaces:
            methods = self.methods if n_ops(surface) else ("-",)
            for method in methods:
                for dtype in self.dtypes:
                    for size in self.sizes:
                        for devices in self.devices:
                            if devices > 1 and size < self.multi_min_size:
                                continue
                            specs.append((surface, size, dtype, method, devices, "hybrid"))
        extra = [(*s, "hybrid") if len(s) == 5 else tuple(s) for s in self.extra]
        specs += [s for s in extra if s not in specs]
        if self.paper_twins:
            twins = [(*s[:5], "paper") for s in specs if s[5] == "hybrid"]
            specs += [s for s in twins if s not in specs]
        return specs

    def gradient_specs(self) -> list[dict]:
        """The ``gradient_row`` arguments of every gradient row (without the repeats)."""
        return [
            dict(surface=s, method=m, size=self.gradient_size, mode=mode)
            for s in self.gradient_surfaces
            for m in self.gradient_methods
            for mode in self.gradient_modes
        ]


QUICK = Plan(
    sizes=(16,),
    methods=("gl-full", "soe"),
    multi_min_size=16,
    extra=(),
    gradient_methods=("gl-1000",),
    gradient_modes=("primal", "grad"),
    gradient_size=8,
    repeats=2,
    gradient_repeats=1,
    max_repeat_s=3.0,
    micro=False,
    compile_surfaces=("pd",),
)
FULL = Plan(
    surfaces=tuple(fj.SURFACES),
    sizes=(1, 64, 256, 1024),
    dtypes=("float64", "float32"),
    multi_min_size=1,
    extra=(),
    gradient_surfaces=FRACTIONAL_SURFACES,
    max_repeat_s=20.0,
)


def _devices(values: Sequence[str]) -> tuple[int, ...]:
    out = []
    for v in values:
        n = (os.cpu_count() or 1) if v == "all" else int(v) if v.strip().isdigit() else 0
        if n < 1:
            raise ValueError(f"--devices {v!r}; allowed: integers >= 1 or 'all'")
        if n not in out:
            out.append(n)
    return tuple(out)


def plan_from_args(args: argparse.Namespace) -> Plan:
    """The plan of ``--quick`` / ``--full`` / the default with the options' changes;
    ``ValueError`` for an unknown surface, method or gradient mode or a size below 1."""
    plan = QUICK if args.quick else FULL if args.full else Plan()
    changes: dict = {}
    for name in ("surfaces", "sizes", "dtypes", "methods", "gradient_methods", "gradient_modes"):
        value = getattr(args, name)
        if value is not None:
            changes[name] = tuple(value)
    if args.devices is not None:  # asked for: every batch size on every device count
        changes["devices"] = _devices(args.devices)
        changes["multi_min_size"] = 1
    for name in ("horizon", "repeats", "gradient_size", "max_repeat_s"):
        value = getattr(args, name)
        if value is not None:
            changes[name] = value
    if args.gradient_surface is not None:
        changes["gradient_surfaces"] = tuple(args.gradient_surface)
    if args.no_gradient:
        changes["gradient_modes"] = ()
    if args.no_reference:
        changes["reference_repeats"] = 0
    if args.no_micro:
        changes["micro"] = False
    if getattr(args, "paper", False):
        changes["paper_twins"] = True
    if args.no_extra or any(
        k in changes for k in ("surfaces", "sizes", "dtypes", "methods", "devices")
    ):
        changes["extra"] = ()
    if args.no_isolate:
        changes["isolate"] = False
    plan = dataclasses.replace(plan, **changes)
    for s in (*plan.surfaces, *plan.gradient_surfaces):
        if s not in fj.SURFACES:
            raise ValueError(f"surface {s!r}; allowed: {list(fj.SURFACES)}")
    for m in (*plan.methods, *plan.gradient_methods):
        parse_method(m)
    for mode in plan.gradient_modes:
        if mode not in GRADIENT_MODES:
            raise ValueError(f"gradient mode {mode!r}; allowed: {list(GRADIENT_MODES)}")
    if plan.gradient_modes and "primal" not in plan.gradient_modes:
        plan = dataclasses.replace(plan, gradient_modes=("primal", *plan.gradient_modes))
    if any(n < 1 for n in (*plan.sizes, plan.gradient_size, plan.repeats)):
        raise ValueError("batch sizes, --gradient-size and --repeats must be >= 1")
    return plan
