"""The study: Table III under each operator, the Gamma_c and phi sweeps with the searches for
the paper's e_p (and e_f), and the degree-number readings; the JSON-ready results."""

from __future__ import annotations

import contextlib
import dataclasses
import math
import time
from collections.abc import Callable, Iterator, Mapping, Sequence

import jax
import numpy as np

import flexjax as fj

from ..common import METRIC_KEYS, PAPER_TABLE3, enable_x64, metrics_dict
from ..options import make_config
from .analysis import conclusion, findings
from .plan import (
    COLUMNS,
    COMMAND,
    DEG,
    FRACTIONAL_SURFACES,
    FULL,
    METHOD_LABELS,
    VARIANTS,
    Plan,
    oustaloup_key,
)
from .runs import (
    Runner,
    batch_rows,
    crossings,
    grid_bracket,
    match_gamma_c,
    preset_values,
    scenario,
)
from .voltage import degree_voltage_along, ideal_tracking_voltage, outcome, rms_by_phase


def _table_row(metrics: Mapping) -> dict:
    return {k: metrics[k] for k in METRIC_KEYS}


@contextlib.contextmanager
def _timed(timings: dict[str, float], key: str) -> Iterator[None]:
    start = time.perf_counter()
    yield
    timings[key] = time.perf_counter() - start


# ---------------------------------------------------------------------------------------
# GL full memory: one compile per surface for the (Gamma_c, phi) grid, whose rows are the
# two sweeps and Table III, the unit variants and the searches
# ---------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Axes:
    """The (Gamma_c, phi) grid, ascending, and where the preset's values are on it."""

    gamma_c: list[float]
    phi: list[float]
    i_gamma_c: int
    i_phi: int

    @classmethod
    def of(cls, plan: Plan, preset: Mapping[str, float]) -> Axes:
        gammas, phis = sorted(plan.gamma_c), sorted(plan.phi)
        if preset["plant.gamma_c"] not in gammas or preset["gains.phi"] not in phis:
            raise ValueError(
                f"the Gamma_c grid {gammas} and the phi grid {phis} must contain the preset "
                f"values {preset['plant.gamma_c']!r} and {preset['gains.phi']!r}"
            )
        i_g, i_p = gammas.index(preset["plant.gamma_c"]), phis.index(preset["gains.phi"])
        return cls(gammas, phis, i_g, i_p)


def _grid(runner: Runner, plan: Plan, axes: Axes) -> dict:
    """The (Gamma_c, phi) grid and the unit variants of one surface, with what each table
    takes from them."""
    params, config = runner.params, runner.config
    gammas, phis, i_g, i_p = axes.gamma_c, axes.phi, axes.i_gamma_c, axes.i_phi
    others = [k for k in plan.variants if k != "rad"]
    cells = [scenario(params, gamma_c=g, phi=p) for p in phis for g in gammas]
    cells += [scenario(params, VARIANTS[k].factors) for k in others]
    rows, series = runner(cells)
    n_g = len(gammas)
    grid_rows = [rows[j * n_g : (j + 1) * n_g] for j in range(len(phis))]  # [phi][gamma]
    at_preset = i_p * n_g + i_g
    by_variant = {"rad": at_preset} | {k: len(phis) * n_g + j for j, k in enumerate(others)}
    variants, traces = {}, {}
    for key in plan.variants:
        i = by_variant[key]
        variants[key] = {**_table_row(rows[i]), **outcome(rows[i], series[i], params, config)}
        traces[key] = {k: series[i][k] for k in ("t", "u", "F_e")}
    return {
        "grid_rows": grid_rows,
        "grid": {col: [[r[col] for r in row] for row in grid_rows] for col, _ in COLUMNS}
        | {"status": [[r["status"] for r in row] for row in grid_rows]},
        "gamma_c": [{"gamma_c": g, **_table_row(r)} for g, r in zip(gammas, grid_rows[i_p])],
        "phi": [{"phi": p, **_table_row(grid_rows[j][i_g])} for j, p in enumerate(phis)],
        "variants": variants,
        "traces": traces,  # u(t), F_e(t) of the variants, for the figure
        "table3": _table_row(rows[at_preset]),
        "post_hoc": {
            "closed_loop_rad": rms_by_phase(series[at_preset]["u"], config),
            "closed_loop_deg_numbers": rms_by_phase(
                degree_voltage_along(series[at_preset], params, config.dt), config
            ),
        },
    }


def _pair_targets(found: Sequence[Mapping], paper: Mapping) -> list[dict]:
    """Search targets where e_f along the refitted curve crosses the paper's e_f (phi
    interpolated in log phi), Gamma_c bracketed by the curve's neighbours there."""
    ok = [f for f in found if f["converged"]]
    cross = (
        crossings([f["phi"] for f in ok], [f["metrics"]["e_f_N"] for f in ok], paper["e_f_N"])
        if len(ok) > 1
        else []
    )
    targets = []
    for phi_star in cross:
        pos = int(np.searchsorted([f["phi"] for f in ok], phi_star))
        near = ok[max(pos - 1, 0)], ok[min(pos, len(ok) - 1)]
        g_lo, g_hi = (f(x["gamma_c"] for x in near) for f in (min, max))
        pad = max(0.02 * (g_hi - g_lo), 1e-5)
        targets.append(
            {"phi": phi_star, "e_p_deg": paper["e_p_deg"], "lo": max(g_lo - pad, 0.0),
             "hi": g_hi + pad}
        )  # fmt: skip
    return targets


def _searches(runner: Runner, plan: Plan, surface: str, axes: Axes, grid_rows) -> dict:
    """Gamma_c refitted to the paper's e_p at each phi of the grid (the preset's among them),
    and the (Gamma_c, phi) pairs that also give the paper's e_f; ``grid_rows``: the grid's
    metrics, [phi][Gamma_c]."""
    paper = PAPER_TABLE3[surface]
    search = dict(tolerance=plan.tolerance_deg, max_iterations=plan.max_iterations)
    targets = [
        {"phi": p, "e_p_deg": paper["e_p_deg"], **grid_bracket(axes.gamma_c, grid_rows[j],
                                                                 paper["e_p_deg"])}
        for j, p in enumerate(axes.phi)
    ]  # fmt: skip
    found = match_gamma_c(runner, targets, **search)
    return {
        "matched_curve": found,
        "best_match": found[axes.i_phi],
        "joint_match": match_gamma_c(runner, _pair_targets(found, paper), **search),
    }


# ---------------------------------------------------------------------------------------
# The other operators, fractional surfaces only
# ---------------------------------------------------------------------------------------
def _operators(plan: Plan) -> dict[str, dict]:
    """The Table III operators besides GL full memory: label and Config fields."""
    methods = {}
    if plan.gl_short:
        methods["gl_short"] = {
            "label": f"{METHOD_LABELS['gl_short']} ({plan.short_history} samples)",
            "config": {"fractional": "gl", "history_length": plan.short_history},
        }
    methods["soe"] = {"label": METHOD_LABELS["soe"], "config": {"fractional": "soe"}}
    for order in plan.oustaloup_orders:
        methods[oustaloup_key(order)] = {
            "label": f"Oustaloup N = {order}",
            "config": {"fractional": "oustaloup", "oustaloup_order": order},
            "band_rad_s": list(plan.band),
        }
    return methods


def _bands(plan: Plan) -> list[tuple[float, float]]:
    """The Oustaloup bands: the Table III band first."""
    return [tuple(plan.band)] + [tuple(b) for b in plan.bands if tuple(b) != tuple(plan.band)]


def _operator_rows(params: fj.Params, surface: str, method: Mapping, plan: Plan) -> list[dict]:
    """The metrics of ``surface`` under ``method``: one run, or one per band for Oustaloup."""
    config = make_config(surface, **method["config"])
    if "band_rad_s" not in method:
        return [metrics_dict(fj.simulate(params, config, series=False).metrics)]
    bands = _bands(plan)
    band = fj.Band(omega_b=np.array([b[0] for b in bands]), omega_h=np.array([b[1] for b in bands]))
    result = fj.simulate_batch(params.replace(band=band), config, chunk_size=len(bands))
    return batch_rows(result.metrics, len(bands))


def _diff_vs_gl_full(method: Mapping, gl_full: Mapping, fractional: Sequence[str]) -> dict:
    """Largest absolute and relative difference from GL full memory, per Table III column."""
    diffs = {}
    for col, _ in COLUMNS:
        pairs = [(method[s][col], gl_full[s][col]) for s in fractional if s in method]
        diffs[col] = {
            "max_abs": max((abs(a - b) for a, b in pairs), default=0.0),
            "max_rel": max((abs(a - b) / max(abs(b), 1e-300) for a, b in pairs), default=0.0),
        }
    return diffs


def _other_operators(params, plan, fractional, *, timings, log) -> tuple[dict, dict, int]:
    """Table III of the fractional surfaces under each operator of :func:`_operators`: the
    methods (label, config, rows), Oustaloup's rows by band, and the number of runs."""
    methods: dict[str, dict] = {}
    band_rows: dict[str, dict[str, list]] = {}
    runs = 0
    for key, method in _operators(plan).items():
        methods[key] = method | {"rows": {}}
        if "band_rad_s" in method:
            band_rows[key] = {}
        for surface in fractional:
            with _timed(timings, f"{key}/{surface}"):
                rows = _operator_rows(params, surface, method, plan)
            methods[key]["rows"][surface] = _table_row(rows[0])
            runs += len(rows)
            if key in band_rows:
                band_rows[key][surface] = [
                    {"omega_b": b[0], "omega_h": b[1], **_table_row(r)}
                    for b, r in zip(_bands(plan), rows)
                ]
            name = method["label"] if key in band_rows else key  # "Oustaloup N = 5", "soe"
            log(f"  {name}, {fj.get_surface(surface).label}: {timings[f'{key}/{surface}']:.0f} s")
    return methods, band_rows, runs


# ---------------------------------------------------------------------------------------
# The study
# ---------------------------------------------------------------------------------------
def run_fidelity(
    plan: Plan = FULL,
    params: fj.Params | None = None,
    *,
    log: Callable[[str], None] | None = None,
) -> dict:
    """Run the study; returns the JSON-ready results (see :func:`format_markdown`)."""
    enable_x64()
    params = fj.preset("paper") if params is None else params
    log = log or (lambda text: None)
    start = time.perf_counter()
    timings: dict[str, float] = {}
    surfaces = tuple(plan.surfaces)
    fractional = [s for s in surfaces if s in FRACTIONAL_SURFACES]
    preset = preset_values(params)
    trace_surface = "pd_mu" if "pd_mu" in surfaces else surfaces[0]
    axes = Axes.of(plan, preset)

    per: dict[str, dict] = {}  # GL full memory, by surface
    runs = 0
    for surface in surfaces:
        with _timed(timings, f"gl_full/{surface}"):
            runner = Runner(params, make_config(surface), plan.chunk, series=True)
            per[surface] = _grid(runner, plan, axes)
            per[surface] |= _searches(runner, plan, surface, axes, per[surface]["grid_rows"])
        runs += runner.n_runs
        log(f"  GL full, {fj.get_surface(surface).label}: {runner.n_runs} runs, "
            f"{timings[f'gl_full/{surface}']:.0f} s")  # fmt: skip
    gl_full = {"label": METHOD_LABELS["gl_full"], "config": {"fractional": "gl"}}
    others, band_rows, n_others = _other_operators(
        params, plan, fractional, timings=timings, log=log
    )
    methods = {"gl_full": gl_full | {"rows": {s: per[s]["table3"] for s in surfaces}}} | others
    for method in methods.values():
        method["diff_vs_gl_full"] = _diff_vs_gl_full(
            method["rows"], methods["gl_full"]["rows"], fractional
        )
    degree = {
        "factor": DEG,
        "variants": _variants(plan, preset, per),
        "ideal_tracking": _ideal_tracking(params, make_config(surfaces[0])),
        "post_hoc": {s: per[s]["post_hoc"] for s in surfaces},
    }

    def by_surface(key: str) -> dict:
        return {s: per[s][key] for s in surfaces}

    meta = _meta(
        plan, params, trace_surface, runs=runs + n_others, elapsed=time.perf_counter() - start,
        timings=timings,
    )  # fmt: skip
    data = {
        "meta": meta,
        "paper": {s: dict(PAPER_TABLE3[s]) for s in surfaces},
        "integration": _integrations(params, surfaces),
        "table3": methods,
        "oustaloup_bands": band_rows,
        "grid": {"gamma_c": axes.gamma_c, "phi": axes.phi, "surfaces": by_surface("grid")},
        "gamma_c": {
            "values": axes.gamma_c,
            "rows": by_surface("gamma_c"),
            "best_match": by_surface("best_match"),
        },
        "phi": {
            "values": axes.phi,
            "rows": by_surface("phi"),
            "matched_curve": by_surface("matched_curve"),
            "joint_match": by_surface("joint_match"),
        },
        "degree": degree,
    }
    data["findings"] = findings(data)
    data["conclusion"] = conclusion(data)
    data["_traces"] = per[trace_surface]["traces"]  # for the figure; not written to the JSON
    return data


def _integrations(params: fj.Params, surfaces: Sequence[str]) -> dict:
    """Table III (GL full memory) under each plant integration: {surface: {name: row}}."""
    out = {}
    for surface in surfaces:
        out[surface] = {}
        for integration in ("hybrid", "paper"):
            config = make_config(surface, integration=integration)
            metrics = fj.simulate(params, config, series=False).metrics
            out[surface][integration] = _table_row(metrics_dict(metrics))
    return out


def _variants(plan: Plan, preset: Mapping[str, float], per: Mapping[str, dict]) -> dict:
    """The degree-number readings: each surface's row, the label, the values set."""
    return {
        key: {
            "rows": {s: per[s]["variants"][key] for s in per},
            "label": VARIANTS[key].label,
            "description": VARIANTS[key].description,
            "values": {p: preset[p] * f for p, f in VARIANTS[key].factors.items()},
        }
        for key in plan.variants
    }


def _ideal_tracking(params: fj.Params, config: fj.Config) -> dict:
    """The ideal-tracking estimates of the paper's voltage, in rad and in degree numbers."""
    return {
        "rad_numbers": rms_by_phase(ideal_tracking_voltage(params, config, 1.0), config),
        "degree_numbers": rms_by_phase(ideal_tracking_voltage(params, config, DEG), config),
    }


def _meta(plan: Plan, params: fj.Params, trace_surface: str, *, runs, elapsed, timings) -> dict:
    """What was run, on what, and how long it took."""
    base = fj.Config()
    surfaces = list(plan.surfaces)
    return {
        "command": COMMAND + (" --quick" if plan.quick else ""),
        "quick": plan.quick,
        "surfaces": surfaces,
        "fractional_surfaces": [s for s in surfaces if s in FRACTIONAL_SURFACES],
        "no_fractional_operator": [s for s in surfaces if s not in FRACTIONAL_SURFACES],
        "trace_surface": trace_surface,
        "dt_s": base.dt,
        "horizon_s": base.horizon,
        "degree_factor": DEG,
        "preset": preset_values(params),
        "scalars": {
            "F_d_N": float(params.impedance.F_d),
            "l_m": float(params.plant.l),
            "k_e_N_m": float(params.environment.k_e),
            "theta_c_deg": math.degrees(float(params.environment.theta_c)),
            "v_sat_V": float(params.plant.v_sat),
        },
        "runs": runs,
        "elapsed_s": elapsed,
        "timings_s": timings,
        "flexjax_version": fj.__version__,
        "devices": [str(d) for d in jax.devices()],
    }
