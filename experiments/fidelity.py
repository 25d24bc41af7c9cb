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
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import jax
import numpy as np

import flexjax as fj

from .common import (
    METRIC_KEYS,
    PAPER_TABLE3,
    RESULTS_DIR,
    SURFACE_TEXT,
    SURFACES,
    atomic_output,
    enable_x64,
    make_config,
    metrics_dict,
    write_json,
)

DEG = 180.0 / math.pi  # the degree-number factor of the unit hypotheses
DOCS_PATH = Path("docs") / "fidelity.md"
FRACTIONAL_SURFACES = ("pd_mu", "pi_lambda_d_mu")
COMMAND = "flexjax fidelity"

# Every scenario of a surface sets these leaves (1-D arrays, the preset where not varied), so
# all of them -- sweeps, unit variants, searches -- run under one compiled loop per Config.
BATCHED = (
    "plant.J",
    "plant.v",
    "plant.gamma_c",
    "nominal.J",
    "nominal.v",
    "nominal.m",
    "gains.phi",
    "gains.k_st",
)

# Labels of the Table III operators (Oustaloup's: "Oustaloup N = ...").
METHOD_LABELS = {
    "gl_full": "GL, full memory",
    "gl_short": "GL, short memory",
    "soe": "SOE (GL full memory, O(1))",
}


def oustaloup_key(order: int) -> str:
    return f"oustaloup_{order}"


@dataclasses.dataclass(frozen=True)
class Variant:
    """A degree-number reading of the motor equation: factors on the preset values."""

    key: str
    label: str  # short, for tables and figures
    description: str
    factors: Mapping[str, float]  # BATCHED path -> factor on the preset value


DEGREE_VARIANTS = (
    Variant("rad", "SI, rad (preset)", "the preset: SI units, angles in rad", {}),
    Variant(
        "plant_nominal_Jv",
        "J, v: plant + model",
        "J and v in degree numbers in the true plant and in the controller's nominal model "
        "(the motor equation (4) written with angles in degrees everywhere)",
        {"plant.J": DEG, "plant.v": DEG, "nominal.J": DEG, "nominal.v": DEG},
    ),
    Variant(
        "plant_Jv",
        "J, v: plant only",
        "J and v in degree numbers in the true plant only (the controller's model in SI)",
        {"plant.J": DEG, "plant.v": DEG},
    ),
    Variant(
        "nominal_Jv",
        "J, v: model only",
        "J and v in degree numbers in the controller's nominal model only (plant in SI)",
        {"nominal.J": DEG, "nominal.v": DEG},
    ),
    Variant(
        "plant_nominal_v",
        "v: plant + model",
        "only the viscous term in degree numbers, true plant and nominal model",
        {"plant.v": DEG, "nominal.v": DEG},
    ),
    Variant(
        "plant_v",
        "v: plant only",
        "only the viscous term in degree numbers, true plant only",
        {"plant.v": DEG},
    ),
    Variant(
        "nominal_v",
        "v: model only",
        "only the viscous term in degree numbers, nominal model only",
        {"nominal.v": DEG},
    ),
    Variant(
        "plant_nominal_J",
        "J: plant + model",
        "only the inertia term in degree numbers, true plant and nominal model",
        {"plant.J": DEG, "nominal.J": DEG},
    ),
    Variant(
        "plant_J",
        "J: plant only",
        "only the inertia term in degree numbers, true plant only",
        {"plant.J": DEG},
    ),
    Variant(
        "nominal_J",
        "J: model only",
        "only the inertia term in degree numbers, nominal model only",
        {"nominal.J": DEG},
    ),
    Variant(
        "controller_deg",
        "inner loop in degrees",
        "the inner loop (surface, control law, observer) computed in degree numbers on the SI "
        "plant; as Params: nominal J, v and m times 180/pi (M -> M 180/pi), phi and k_st "
        "divided by 180/pi (sat() and the switching gain act on sigma in degrees); Block III "
        "kept in rad",
        {
            "nominal.J": DEG,
            "nominal.v": DEG,
            "nominal.m": DEG,
            "gains.phi": 1.0 / DEG,
            "gains.k_st": 1.0 / DEG,
        },
    ),
)
VARIANTS = {v.key: v for v in DEGREE_VARIANTS}


@dataclasses.dataclass(frozen=True)
class Plan:
    """What the study runs (the full study or ``--quick``)."""

    surfaces: tuple[str, ...] = SURFACES
    gl_short: bool = True
    short_history: int = 1000
    oustaloup_orders: tuple[int, ...] = (3, 5, 7)
    band: tuple[float, float] = (1e-3, 1e3)  # the Table III rows of Oustaloup
    bands: tuple[tuple[float, float], ...] = ((1e-3, 1e3), (1e-2, 1e2), (1e-1, 1e2), (1e-4, 3e3))
    gamma_c: tuple[float, ...] = (0.0, 0.005, 0.01, 0.015, 0.02, 0.025, 0.03, 0.035, 0.04)
    phi: tuple[float, ...] = (0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0)
    variants: tuple[str, ...] = tuple(VARIANTS)
    tolerance_deg: float = 5e-5  # |e_p - paper| of a Gamma_c search (half the last digit)
    max_iterations: int = 30
    chunk: int = 16  # scenarios per compiled call (on CPU, 16 cost little more than 4)
    quick: bool = False


FULL = Plan()
QUICK = Plan(
    surfaces=("pd_mu",),
    gl_short=False,
    oustaloup_orders=(5,),
    bands=((1e-3, 1e3),),
    gamma_c=(0.0, 0.015, 0.04),
    phi=(0.01, 0.1, 1.0),
    variants=("rad", "plant_nominal_Jv", "plant_nominal_v", "plant_nominal_J"),
    chunk=4,
    quick=True,
)

# Metrics compared in the tables (the Table III columns) and their labels.
COLUMNS = (("e_p_deg", "e_p [deg]"), ("e_f_N", "e_f [N]"), ("rmse", "RMSE"), ("rmsv_V", "RMSV [V]"))


# ---------------------------------------------------------------------------------------
# Running scenarios
# ---------------------------------------------------------------------------------------
def _leaf(params: fj.Params, path: str):
    group, field = path.split(".")
    return getattr(getattr(params, group), field)


def preset_values(params: fj.Params) -> dict[str, float]:
    return {path: float(_leaf(params, path)) for path in BATCHED}


def scenario(params: fj.Params, factors: Mapping[str, float] | None = None, **values) -> dict:
    """A scenario: every BATCHED leaf, the preset times ``factors``, then ``values`` set
    (``gamma_c=..``, ``phi=..``: the plant's Gamma_c and the gains' phi)."""
    out = preset_values(params)
    for path, factor in (factors or {}).items():
        out[path] *= factor
    names = {"gamma_c": "plant.gamma_c", "phi": "gains.phi"}
    for name, value in values.items():
        out[names.get(name, name)] = float(value)
    return out


def batched_params(params: fj.Params, scenarios: Sequence[Mapping[str, float]]) -> fj.Params:
    """``params`` with every BATCHED leaf a 1-D array over ``scenarios``."""
    groups: dict[str, dict[str, np.ndarray]] = {}
    for path in BATCHED:
        group, field = path.split(".")
        groups.setdefault(group, {})[field] = np.array([s[path] for s in scenarios], float)
    return params.replace(**{g: getattr(params, g).replace(**f) for g, f in groups.items()})


SERIES_KEYS = ("t", "theta_d", "theta_l", "theta_t", "F_e", "u", "Gamma_l")


@dataclasses.dataclass
class Runner:
    """Runs lists of scenarios of one surface and Config, in chunks of one size (one compile)."""

    params: fj.Params
    config: fj.Config
    chunk: int
    series: bool = False
    n_runs: int = 0

    def __call__(self, scenarios: Sequence[Mapping[str, float]]):
        """Metrics dicts (and, with ``series``, dicts of the SERIES_KEYS arrays)."""
        if not scenarios:
            return [], []
        size = len(scenarios)
        # simulate_batch clips its chunk to the batch: pad to whole chunks (repeating the last
        # scenario) so that every call has the same shape and reuses the one compile
        padded = -(-size // self.chunk) * self.chunk
        scenarios = list(scenarios) + [scenarios[-1]] * (padded - size)
        result = fj.simulate_batch(
            batched_params(self.params, scenarios),
            self.config,
            series=self.series,
            chunk_size=self.chunk,
        )
        self.n_runs += padded
        rows = [
            metrics_dict(jax.tree.map(lambda a, i=i: a[i], result.metrics)) for i in range(size)
        ]
        if not self.series:
            return rows, [None] * size
        fields = result.series._asdict()
        series = [
            {k: np.asarray(fields[k][i], dtype=np.float64) for k in SERIES_KEYS}
            for i in range(size)
        ]
        return rows, series


# ---------------------------------------------------------------------------------------
# Gamma_c search: bracketed false position (Illinois), many targets at once
# ---------------------------------------------------------------------------------------
def match_gamma_c(
    runner: Runner,
    targets: Sequence[Mapping],
    *,
    tolerance: float,
    max_iterations: int,
) -> list[dict]:
    """For each target ``{"phi", "e_p_deg", "lo", "hi"}`` (optionally ``"at_lo"``, ``"at_hi"``:
    the metrics of runs at the ends, else they are run) the Gamma_c in [lo, hi] whose e_p is
    the target's within ``tolerance`` (deg), searched for all targets at once.

    Illinois false position on f(Gamma_c) = e_p(Gamma_c) - target. The answer is an evaluated
    point (its metrics are those of a run at exactly that Gamma_c): ``converged`` says it is
    within ``tolerance``; a target that [lo, hi] does not bracket is ``bracketed: False``.
    """
    params = runner.params
    n = len(targets)
    if n == 0:
        return []
    goal = np.array([t["e_p_deg"] for t in targets], float)
    a = np.array([t["lo"] for t in targets], float)
    b = np.array([t["hi"] for t in targets], float)

    def evaluate(index, x):
        rows, _ = runner(
            [scenario(params, gamma_c=x[j], phi=targets[i]["phi"]) for j, i in enumerate(index)]
        )
        return rows

    missing = [(i, end) for i in range(n) for end in ("at_lo", "at_hi") if end not in targets[i]]
    ran = evaluate([i for i, _ in missing], [a[i] if e == "at_lo" else b[i] for i, e in missing])
    known = {(i, e): row for (i, e), row in zip(missing, ran)}
    at_a = [known.get((i, "at_lo")) or targets[i]["at_lo"] for i in range(n)]
    at_b = [known.get((i, "at_hi")) or targets[i]["at_hi"] for i in range(n)]
    fa = np.array([r["e_p_deg"] for r in at_a]) - goal
    fb = np.array([r["e_p_deg"] for r in at_b]) - goal
    closer = np.abs(fa) <= np.abs(fb)
    best = [at_a[i] if closer[i] else at_b[i] for i in range(n)]
    best_x = np.where(closer, a, b)
    best_f = np.where(closer, np.abs(fa), np.abs(fb))
    bracketed = (fa * fb <= 0) & np.isfinite(fa) & np.isfinite(fb)
    iterations = np.zeros(n, int)
    for _ in range(max_iterations):
        active = np.flatnonzero(bracketed & (best_f > tolerance) & (np.abs(b - a) > 1e-12))
        if active.size == 0:
            break
        x = b[active] - fb[active] * (b[active] - a[active]) / (fb[active] - fa[active])
        x = np.clip(x, np.minimum(a[active], b[active]), np.maximum(a[active], b[active]))
        rows = evaluate(list(active), x)
        for j, i in enumerate(active):
            fx = rows[j]["e_p_deg"] - goal[i]
            iterations[i] += 1
            if abs(fx) < best_f[i]:
                best[i], best_x[i], best_f[i] = rows[j], x[j], abs(fx)
            if fx * fb[i] < 0:
                a[i], fa[i] = b[i], fb[i]
            else:
                fa[i] *= 0.5  # Illinois: halve the value kept at the stale end
            b[i], fb[i] = x[j], fx
    return [
        {
            "phi": float(target["phi"]),
            "target_e_p_deg": float(goal[i]),
            "gamma_c": float(best_x[i]),
            "bracket": [float(target["lo"]), float(target["hi"])],
            "bracketed": bool(bracketed[i]),
            "converged": bool(bracketed[i] and best_f[i] <= tolerance),
            "residual_deg": float(best[i]["e_p_deg"] - goal[i]),
            "tolerance_deg": float(tolerance),
            "iterations": int(iterations[i]),
            "metrics": best[i],
        }
        for i, target in enumerate(targets)
    ]


def grid_bracket(gammas: Sequence[float], rows: Sequence[Mapping], target: float) -> dict:
    """The first cell of a Gamma_c grid (ascending) where e_p - target changes sign, with the
    runs at its ends; the whole grid (no sign change) otherwise."""
    f = np.array([r["e_p_deg"] for r in rows]) - target
    for i in range(len(gammas) - 1):
        if np.isfinite(f[i]) and np.isfinite(f[i + 1]) and f[i] * f[i + 1] <= 0:
            return {"lo": gammas[i], "hi": gammas[i + 1], "at_lo": rows[i], "at_hi": rows[i + 1]}
    return {"lo": gammas[0], "hi": gammas[-1], "at_lo": rows[0], "at_hi": rows[-1]}


def crossings(x: Sequence[float], y: Sequence[float], level: float) -> list[float]:
    """x where the piecewise-linear (in log x) curve y(x) crosses ``level``."""
    x, y = np.log(np.asarray(x, float)), np.asarray(y, float) - level
    out = []
    for i in range(len(x) - 1):
        if not (np.isfinite(y[i]) and np.isfinite(y[i + 1])):
            continue
        if y[i] == 0:
            out.append(float(np.exp(x[i])))
        elif y[i] * y[i + 1] < 0:
            out.append(float(np.exp(x[i] - y[i] * (x[i + 1] - x[i]) / (y[i + 1] - y[i]))))
    if len(y) and y[-1] == 0:
        out.append(float(np.exp(x[-1])))
    return out


# ---------------------------------------------------------------------------------------
# Degree numbers: voltages from the motor equation
# ---------------------------------------------------------------------------------------
def phase_windows(config: fj.Config) -> dict[str, tuple[int, int]]:
    """Sample ranges of the three phases: free motion, contact transient, regulated."""
    k_c, k_p = round(config.t_c / config.dt), round(config.t_p / config.dt)
    return {
        f"free (t < {config.t_c:g} s)": (0, k_c),
        f"transient ({config.t_c:g} <= t < {config.t_p:g} s)": (k_c, k_p),
        f"regulated (t >= {config.t_p:g} s)": (k_p, config.n_samples),
    }


def rms_by_phase(u: np.ndarray, config: fj.Config) -> dict:
    """RMSV (50) and its square split over the phases (the squares add up)."""
    scale = config.dt / config.horizon
    parts = {
        name: float(np.sum(u[i:j] ** 2) * scale) for name, (i, j) in phase_windows(config).items()
    }
    return {"rmsv_V": float(math.sqrt(np.sum(u**2) * scale)), "rmsv_sq_by_phase_V2": parts}


def ideal_tracking_voltage(params: fj.Params, config: fj.Config, scale: float) -> np.ndarray:
    """V of (4) along the desired trajectory (51), Gamma_l = F_d l from contact (theta_d >=
    theta_c) on, the J and v terms multiplied by ``scale`` (1: rad numbers, 180/pi: degrees)."""
    plant = params.plant
    J, v, n, K, gc, l = (float(getattr(plant, k)) for k in ("J", "v", "n", "K", "gamma_c", "l"))
    t = np.arange(config.n_samples) * config.dt
    angle, rate, accel = (np.asarray(x, np.float64) for x in fj.desired_trajectory(t))
    contact = angle >= float(params.environment.theta_c) - 1e-12
    torque_l = np.where(contact, float(params.impedance.F_d) * l, 0.0)
    return (scale * (J * n**2 * accel + v * n**2 * rate) + n * gc * np.sign(rate) + torque_l) / (
        K * n
    )


def degree_voltage_along(series: Mapping[str, np.ndarray], params: fj.Params, dt: float):
    """u of a run plus the change of (4) when its J and v terms are read in degree numbers,
    along the run's own load angle: u + (180/pi - 1)(J n^2 theta_l'' + v n^2 theta_l')/(K n)."""
    plant = params.plant
    J, v, n, K = (float(getattr(plant, k)) for k in ("J", "v", "n", "K"))
    rate = np.gradient(series["theta_l"], dt)
    accel = np.gradient(rate, dt)
    return series["u"] + (DEG - 1.0) * (J * n**2 * accel + v * n**2 * rate) / (K * n)


def outcome(metrics: Mapping, series: Mapping | None, params: fj.Params, config: fj.Config):
    """'regulates', 'saturated', ... as the robustness figures classify a run."""
    from .sweep import classify

    if series is None:
        return {"outcome": metrics["status"], "note": ""}
    o = classify(metrics, series, params, config, float(params.impedance.k_e_star))
    return {"outcome": o.tag, "note": o.note}


# ---------------------------------------------------------------------------------------
# The study
# ---------------------------------------------------------------------------------------
def _rel(a: float, b: float) -> float:
    return abs(a - b) / max(abs(b), 1e-300)


def _table_row(metrics: Mapping) -> dict:
    return {k: metrics[k] for k in METRIC_KEYS}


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
    base = fj.Config()
    preset = preset_values(params)

    methods: dict[str, dict] = {
        "gl_full": {"label": METHOD_LABELS["gl_full"], "config": {"fractional": "gl"}, "rows": {}}
    }
    grid: dict[str, dict] = {}
    gamma_rows: dict[str, list] = {}
    phi_rows: dict[str, list] = {}
    phi_curve: dict[str, list] = {}
    joint: dict[str, list] = {}
    best: dict[str, dict] = {}
    variants: dict[str, dict] = {k: {"rows": {}} for k in plan.variants}
    post_hoc: dict[str, dict] = {}
    traces: dict[str, dict] = {}
    runs = 0
    trace_surface = "pd_mu" if "pd_mu" in surfaces else surfaces[0]

    # GL full memory: one compile per surface for the (Gamma_c, phi) grid, whose rows are the
    # two sweeps and Table III, the unit variants and the searches
    gammas, phis = sorted(plan.gamma_c), sorted(plan.phi)
    if preset["plant.gamma_c"] not in gammas or preset["gains.phi"] not in phis:
        raise ValueError(
            f"the Gamma_c grid {gammas} and the phi grid {phis} must contain the preset values "
            f"{preset['plant.gamma_c']!r} and {preset['gains.phi']!r}"
        )
    i_g, i_p = gammas.index(preset["plant.gamma_c"]), phis.index(preset["gains.phi"])
    others = [k for k in plan.variants if k != "rad"]
    for surface in surfaces:
        t0 = time.perf_counter()
        config = make_config(surface)
        runner = Runner(params, config, plan.chunk, series=True)
        cells = [scenario(params, gamma_c=g, phi=p) for p in phis for g in gammas]
        cells += [scenario(params, VARIANTS[k].factors) for k in others]
        rows, series = runner(cells)
        n_g = len(gammas)
        grid_rows = [rows[j * n_g : (j + 1) * n_g] for j in range(len(phis))]  # [phi][gamma]
        grid[surface] = {
            col: [[r[col] for r in row] for row in grid_rows] for col, _ in COLUMNS
        } | {"status": [[r["status"] for r in row] for row in grid_rows]}
        gamma_rows[surface] = [
            {"gamma_c": g, **_table_row(r)} for g, r in zip(gammas, grid_rows[i_p])
        ]
        phi_rows[surface] = [
            {"phi": p, **_table_row(grid_rows[j][i_g])} for j, p in enumerate(phis)
        ]
        at_preset = i_p * n_g + i_g
        by_variant = {"rad": at_preset} | {k: len(phis) * n_g + j for j, k in enumerate(others)}
        for key in plan.variants:
            i = by_variant[key]
            variants[key]["rows"][surface] = {
                **_table_row(rows[i]),
                **outcome(rows[i], series[i], params, config),
            }
            if surface == trace_surface:
                traces[key] = {k: series[i][k] for k in ("t", "u", "F_e")}
        methods["gl_full"]["rows"][surface] = _table_row(rows[at_preset])
        post_hoc[surface] = {
            "closed_loop_rad": rms_by_phase(series[at_preset]["u"], config),
            "closed_loop_deg_numbers": rms_by_phase(
                degree_voltage_along(series[at_preset], params, config.dt), config
            ),
        }
        del series

        # Gamma_c refitted to the paper's e_p at each phi of the grid (the preset's among them)
        paper = PAPER_TABLE3[surface]
        targets = [
            {"phi": p, "e_p_deg": paper["e_p_deg"], **grid_bracket(gammas, grid_rows[j],
                                                                     paper["e_p_deg"])}
            for j, p in enumerate(phis)
        ]  # fmt: skip
        found = match_gamma_c(
            runner, targets, tolerance=plan.tolerance_deg, max_iterations=plan.max_iterations
        )
        phi_curve[surface] = found
        best[surface] = found[i_p]

        # a (Gamma_c, phi) pair that also gives the paper's e_f: where e_f along the curve
        # crosses the paper's, refitted there
        ok = [f for f in found if f["converged"]]
        cross = (
            crossings([f["phi"] for f in ok], [f["metrics"]["e_f_N"] for f in ok], paper["e_f_N"])
            if len(ok) > 1
            else []
        )
        pair_targets = []
        for phi_star in cross:
            pos = int(np.searchsorted([f["phi"] for f in ok], phi_star))
            near = ok[max(pos - 1, 0)], ok[min(pos, len(ok) - 1)]
            g_lo, g_hi = (f(x["gamma_c"] for x in near) for f in (min, max))
            pad = max(0.02 * (g_hi - g_lo), 1e-5)
            pair_targets.append(
                {"phi": phi_star, "e_p_deg": paper["e_p_deg"], "lo": max(g_lo - pad, 0.0),
                 "hi": g_hi + pad}
            )  # fmt: skip
        joint[surface] = match_gamma_c(
            runner, pair_targets, tolerance=plan.tolerance_deg, max_iterations=plan.max_iterations
        )
        runs += runner.n_runs
        timings[f"gl_full/{surface}"] = time.perf_counter() - t0
        log(f"  GL full, {SURFACE_TEXT[surface]}: {runner.n_runs} runs, "
            f"{timings[f'gl_full/{surface}']:.0f} s")  # fmt: skip

    # other operators, fractional surfaces only
    if plan.gl_short:
        methods["gl_short"] = {
            "label": f"{METHOD_LABELS['gl_short']} ({plan.short_history} samples)",
            "config": {"fractional": "gl", "history_length": plan.short_history},
            "rows": {},
        }
    methods["soe"] = {"label": METHOD_LABELS["soe"], "config": {"fractional": "soe"}, "rows": {}}
    for key in ("gl_short", "soe"):
        if key not in methods:
            continue
        for surface in fractional:
            t0 = time.perf_counter()
            config = make_config(surface).replace(**methods[key]["config"])
            result = fj.simulate(params, config, series=False)
            methods[key]["rows"][surface] = _table_row(metrics_dict(result.metrics))
            runs += 1
            timings[f"{key}/{surface}"] = time.perf_counter() - t0
            log(f"  {key}, {SURFACE_TEXT[surface]}: {timings[f'{key}/{surface}']:.0f} s")
    bands = [tuple(plan.band)] + [tuple(b) for b in plan.bands if tuple(b) != tuple(plan.band)]
    band_rows: dict[str, dict[str, list]] = {}
    for order in plan.oustaloup_orders:
        key = oustaloup_key(order)
        methods[key] = {
            "label": f"Oustaloup N = {order}",
            "config": {"fractional": "oustaloup", "oustaloup_order": order},
            "band_rad_s": list(plan.band),
            "rows": {},
        }
        band_rows[key] = {}
        for surface in fractional:
            t0 = time.perf_counter()
            config = make_config(surface).replace(fractional="oustaloup", oustaloup_order=order)
            band = fj.Band(
                omega_b=np.array([b[0] for b in bands]), omega_h=np.array([b[1] for b in bands])
            )
            result = fj.simulate_batch(params.replace(band=band), config, chunk_size=len(bands))
            rows = [
                metrics_dict(jax.tree.map(lambda a, i=i: a[i], result.metrics))
                for i in range(len(bands))
            ]
            methods[key]["rows"][surface] = _table_row(rows[0])
            band_rows[key][surface] = [
                {"omega_b": b[0], "omega_h": b[1], **_table_row(r)} for b, r in zip(bands, rows)
            ]
            runs += len(bands)
            timings[f"{key}/{surface}"] = time.perf_counter() - t0
            log(f"  Oustaloup N = {order}, {SURFACE_TEXT[surface]}: "
                f"{timings[f'{key}/{surface}']:.0f} s")  # fmt: skip

    # differences from GL full memory (fractional surfaces)
    for method in methods.values():
        diffs = {}
        for col, _ in COLUMNS:
            d = [
                abs(method["rows"][s][col] - methods["gl_full"]["rows"][s][col])
                for s in fractional
                if s in method["rows"]
            ]
            r = [
                _rel(method["rows"][s][col], methods["gl_full"]["rows"][s][col])
                for s in fractional
                if s in method["rows"]
            ]
            diffs[col] = {"max_abs": max(d, default=0.0), "max_rel": max(r, default=0.0)}
        method["diff_vs_gl_full"] = diffs

    # ideal-tracking estimates of the paper's voltage
    config = make_config(surfaces[0])
    ideal = {
        "rad_numbers": rms_by_phase(ideal_tracking_voltage(params, config, 1.0), config),
        "degree_numbers": rms_by_phase(ideal_tracking_voltage(params, config, DEG), config),
    }
    for key in plan.variants:
        v = VARIANTS[key]
        variants[key].update(
            label=v.label,
            description=v.description,
            values={p: preset[p] * f for p, f in v.factors.items()},
        )

    elapsed = time.perf_counter() - start
    data = {
        "meta": {
            "command": COMMAND + (" --quick" if plan.quick else ""),
            "quick": plan.quick,
            "surfaces": list(surfaces),
            "fractional_surfaces": fractional,
            "no_fractional_operator": [s for s in surfaces if s not in FRACTIONAL_SURFACES],
            "trace_surface": trace_surface,
            "dt_s": base.dt,
            "horizon_s": base.horizon,
            "degree_factor": DEG,
            "preset": preset,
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
        },
        "paper": {s: dict(PAPER_TABLE3[s]) for s in surfaces},
        "table3": methods,
        "oustaloup_bands": band_rows,
        "grid": {"gamma_c": sorted(plan.gamma_c), "phi": sorted(plan.phi), "surfaces": grid},
        "gamma_c": {
            "values": sorted(plan.gamma_c),
            "rows": gamma_rows,
            "best_match": best,
        },
        "phi": {
            "values": sorted(plan.phi),
            "rows": phi_rows,
            "matched_curve": phi_curve,
            "joint_match": joint,
        },
        "degree": {
            "factor": DEG,
            "variants": variants,
            "ideal_tracking": ideal,
            "post_hoc": post_hoc,
        },
    }
    data["findings"] = findings(data)
    data["conclusion"] = conclusion(data)
    data["_traces"] = traces  # for the figure; not written to the JSON
    return data


# ---------------------------------------------------------------------------------------
# Findings: measured sentences, filled from the results
# ---------------------------------------------------------------------------------------
def _span(values: Sequence[float], digits: int = 2) -> str:
    values = [v for v in values if v is not None and math.isfinite(v)]
    if not values:
        return "-"
    low, high = min(values), max(values)
    return f"{low:.{digits}f}" if f"{low:.{digits}f}" == f"{high:.{digits}f}" else (
        f"{low:.{digits}f}-{high:.{digits}f}")  # fmt: skip


def _operator_spread(data: Mapping, col: str, kind: str = "oustaloup") -> float:
    return max(
        (m["diff_vs_gl_full"][col]["max_abs"] for k, m in data["table3"].items()
         if k.startswith(kind)),
        default=float("nan"),
    )  # fmt: skip


def _order(values: Mapping[str, float]) -> list[str]:
    return sorted(values, key=values.get)


def findings(data: Mapping) -> dict[str, str]:
    """Per Table III column, 2-3 sentences: what we match, what not, the measured reason."""
    meta = data["meta"]
    surfaces = meta["surfaces"]
    ours = data["table3"]["gl_full"]["rows"]
    paper = data["paper"]
    best = data["gamma_c"]["best_match"]
    joint = data["phi"]["joint_match"]
    curve = data["phi"]["matched_curve"]
    fitted = [s for s in surfaces if best[s]["converged"]]
    hits = [(s, f) for s in surfaces for f in joint[s] if f["converged"]]
    misses = [s for s in surfaces if s not in {h[0] for h in hits}]
    tol = _tolerance(data["gamma_c"])
    scalars = meta["scalars"]
    out = {}

    def col(key, src=None):
        return _span([(src or ours)[s][key] for s in surfaces], 3)

    def every(names):
        if len(names) == len(surfaces) > 1:
            return "every surface"
        return ", ".join(map(_name, names))

    # e_p
    free = [r["e_p_deg"] for s in surfaces for r in data["gamma_c"]["rows"][s] if r["gamma_c"] == 0]
    text = (
        f"Ours {col('e_p_deg')} deg, the paper's {col('e_p_deg', paper)} deg; the operator moves "
        f"e_p by at most {_operator_spread(data, 'e_p_deg'):.0e} deg, while the Coulomb friction "
        f"the paper never gives sets it (Γ_c = 0 leaves {_span(free, 3)} deg). "
    )
    if fitted:
        text += (
            f"Γ_c = {_span([best[s]['gamma_c'] for s in fitted], 4)} N·m (SPEC: "
            f"{meta['preset']['plant.gamma_c']:g}) reproduces the paper's e_p of {every(fitted)} "
            f"to {tol} deg."
        )
    integral = [s for s in ("pid", "pi_lambda_d_mu") if s in surfaces]
    plain = [s for s in ("pd", "pd_mu") if s in surfaces]
    if integral and plain:

        def above(src):
            return min(src[s]["e_p_deg"] for s in integral) > max(src[s]["e_p_deg"] for s in plain)

        sweep = data["gamma_c"]["rows"]
        at = [
            {s: sweep[s][i] for s in surfaces}
            for i, g in enumerate(data["gamma_c"]["values"])
            if g > 0
        ]
        everywhere = all(above(rows) == above(ours) for rows in at)
        if above(paper) != above(ours):
            text += (
                " Not matched: the ranking; the paper puts the surfaces with an integral term "
                f"{'above' if above(paper) else 'below'} PD and PD^μ, ours "
                f"{'above' if above(ours) else 'below'}"
                + (", at every Γ_c > 0 of the sweep." if everywhere else ".")
            )
    out["e_p_deg"] = text

    # e_f
    text = f"Ours {col('e_f_N')} N, the paper's {col('e_f_N', paper)} N"
    if len(surfaces) > 2:
        order = _order({s: ours[s]["e_f_N"] for s in surfaces})
        same = order == _order({s: paper[s]["e_f_N"] for s in surfaces})
        text += (f", in the paper's ranking ({' < '.join(map(_name, order))})" if same else
                 f", ranked {' < '.join(map(_name, order))} (not the paper's order)")  # fmt: skip
    text += f"; the operator moves e_f by at most {_operator_spread(data, 'e_f_N'):.0e} N"
    if "gl_short" in data["table3"]:
        text += f" (GL short memory: {_operator_spread(data, 'e_f_N', 'gl_short'):.0e} N)"
    text += ". "
    if fitted:
        text += (
            "The Γ_c fitted to e_p raises e_f only to "
            f"{_span([best[s]['metrics']['e_f_N'] for s in fitted], 3)} N; a thinner boundary "
            "layer φ trades e_p for e_f"
        )
        if hits:
            s, f = hits[0]
            text += (
                f", and with Γ_c refitted to e_p it reaches {_name(s)}'s e_f (φ = "
                f"{f['phi']:.3f}, Γ_c = {f['gamma_c']:.4f} N·m: e_f {f['metrics']['e_f_N']:.4f} "
                f"vs {paper[s]['e_f_N']:.4f} N)"
            )
        text += ". "
        if misses:
            tops = [
                max((f["metrics"]["e_f_N"] for f in curve[s] if f["converged"]), default=math.nan)
                for s in misses
            ]
            text += (
                f"For {', '.join(map(_name, misses))} it tops out at "
                f"{', '.join(f'{t:.3f}' for t in tops)} N (φ = {min(data['phi']['values']):g}, "
                "the end of the sweep), below the paper's "
                f"{', '.join(format(paper[s]['e_f_N'], '.3f') for s in misses)} N: the paper's "
                "spread between surfaces is explained by none of Γ_c, φ and the operator."
            )
    out["e_f_N"] = text

    # RMSE
    gap_p = sum(paper[s]["e_p_deg"] - ours[s]["e_p_deg"] for s in surfaces)
    gap_f = sum(paper[s]["e_f_N"] - ours[s]["e_f_N"] for s in surfaces)
    text = (
        f"RMSE = e_p + e_f (degrees plus newtons, as the paper adds them), so its gap is theirs: "
        f"ours {col('rmse')}, the paper's {col('rmse', paper)}, "
        f"{100 * gap_f / max(gap_p + gap_f, 1e-300):.0f} % of the gap from e_f."
    )
    if hits:
        s, f = hits[0]
        text += (f" With the (Γ_c, φ) pair above {_name(s)} gives RMSE {f['metrics']['rmse']:.4f} "
                 f"(paper {paper[s]['rmse']:.4f}).")  # fmt: skip
    out["rmse"] = text

    # RMSV
    deg = data["degree"]
    trace = meta["trace_surface"]
    post = deg["post_hoc"][trace]
    ideal = deg["ideal_tracking"]
    ours_sq = post["closed_loop_rad"]["rmsv_sq_by_phase_V2"]
    deg_sq = post["closed_loop_deg_numbers"]["rmsv_sq_by_phase_V2"]
    free_p, transient_p, held_p = list(ours_sq)
    loop_deg_free = math.sqrt(sum(ours_sq.values()) - ours_sq[free_p] + deg_sq[free_p])
    swept = [r["rmsv_V"] for s in surfaces for r in data["gamma_c"]["rows"][s]]
    swept += [r["rmsv_V"] for s in surfaces for r in data["phi"]["rows"][s]]
    torque = scalars["F_d_N"] * scalars["l_m"]
    text = (
        f"Ours {_span([ours[s]['rmsv_V'] for s in surfaces])} V, the paper's "
        f"{_span([paper[s]['rmsv_V'] for s in surfaces])} V; neither the operator (at most "
        f"{_operator_spread(data, 'rmsv_V'):.0e} V) nor Γ_c or φ ({_span(swept)} V over both "
        f"sweeps) closes it, since {100 * ours_sq[held_p] / sum(ours_sq.values()):.0f} % of our "
        f"RMSV² ({_name(trace)}) is holding F_d l = {torque:.1f} N·m in contact, which no unit "
        "choice changes. "
        f"Read with degree numbers, the J and v terms of (4) add {deg_sq[free_p]:.2f} V² in free "
        f"motion ({ideal['degree_numbers']['rmsv_sq_by_phase_V2'][free_p]:.2f} V² along (51)), "
        f"which brings the ideal-tracking estimate to {ideal['degree_numbers']['rmsv_V']:.2f} V "
        f"(rad: {ideal['rad_numbers']['rmsv_V']:.2f} V) and our loop to {loop_deg_free:.2f} V"
    )
    lo_p, hi_p = (f(paper[s]["rmsv_V"] for s in surfaces) for f in (min, max))
    ends = sorted((loop_deg_free, ideal["degree_numbers"]["rmsv_V"]))
    text += (", either side of the paper's level. " if ends[0] <= lo_p and hi_p <= ends[1]
             else ", near the paper's level. ")  # fmt: skip
    parts = []
    for key, words in (
        ("plant_nominal_Jv", "J, v in plant and model"),
        ("plant_nominal_v", "v in plant and model"),
        ("plant_Jv", "J, v in the plant only"),
        ("plant_nominal_J", "J in plant and model"),
    ):
        if key in deg["variants"]:
            r = deg["variants"][key]["rows"][trace]
            parts.append(f"{words} {r['rmsv_V']:.2f} V, {r['note']}")
    press = math.degrees(scalars["F_d_N"] / (scalars["k_e_N_m"] * scalars["l_m"]))
    text += (
        "But no closed loop with degree-number J, v regulates at that level ("
        + "; ".join(parts)
        + f"): the degree-number viscous term costs {deg_sq[transient_p]:.0f} V² while the arm "
        f"presses {press:.1f}° into the wall, a motion the ideal-tracking estimate leaves out."
    )
    out["rmsv_V"] = text
    return out


def conclusion(data: Mapping) -> str:
    """Two to three lines for the README."""
    surfaces = data["meta"]["surfaces"]
    best = data["gamma_c"]["best_match"]
    cols = [c for c, _ in COLUMNS]
    spread = max(_operator_spread(data, c) for c in cols)
    ok = [s for s in surfaces if best[s]["converged"]]
    hits = [(s, f) for s in surfaces for f in data["phi"]["joint_match"][s] if f["converged"]]
    ideal = data["degree"]["ideal_tracking"]["degree_numbers"]["rmsv_V"]
    text = (
        f"The fractional operator is not the cause: Oustaloup/CRONE (the paper's) and "
        f"Grünwald-Letnikov differ by at most {spread:.0e} in any Table III metric. "
    )
    if ok:
        text += (
            f"e_p is set by the Coulomb friction the paper never gives: Γ_c = "
            f"{_span([best[s]['gamma_c'] for s in ok], 4)} N·m reproduces the paper's e_p"
        )
        text += (
            f" and, with φ = {hits[0][1]['phi']:.3f}, {_name(hits[0][0])}'s e_f too. "
            if hits
            else ". "
        )
    text += (
        "The paper's larger e_f of the other surfaces and its RMSV ≈ 2.06 V are reproduced by "
        "no Γ_c, φ or degree-number reading that still regulates; degree numbers in the motor "
        f"equation give the paper's voltage level only open loop ({ideal:.2f} V along (51))."
    )
    return text


# ---------------------------------------------------------------------------------------
# Figures
# ---------------------------------------------------------------------------------------
FIGURES = ("operator", "gamma_c", "phi", "degree")
METHOD_MARKERS = {"gl_full": "o", "gl_short": "s", "soe": "D"}
ORDER_MARKERS = ("^", "v", "<", ">", "P", "X")
PAPER_STYLE = dict(color="k", marker="_", ms=16, mew=1.6, ls="none", zorder=4)
VARIANT_COLORS = ("#000000", "#E69F00", "#56B4E9", "#009E73", "#D55E00", "#0072B2", "#CC79A7")
OUTCOME_COLORS = {"regulates": "#009E73", "saturated": "#E69F00", "diverged": "#D55E00"}
TRACE_VARIANTS = ("rad", "plant_nominal_Jv", "plant_Jv", "plant_nominal_v", "plant_nominal_J")
TRACE_LIMIT_V = 40.0  # |u| beyond this: the run is left out of the time panels (named there)


def figure_path(out_dir: str | Path, name: str) -> Path:
    return Path(out_dir) / f"fidelity_{name}.png"


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _method_marker(key: str) -> str:
    if key in METHOD_MARKERS:
        return METHOD_MARKERS[key]
    order = int(key.rsplit("_", 1)[1])
    return ORDER_MARKERS[(order // 2 - 1) % len(ORDER_MARKERS)]


def plot_operator(data: Mapping, out: str | Path) -> Path:
    """Table III per surface: every operator (markers, side by side) and the paper (bar)."""
    from .common import SURFACE_COLOR, SURFACE_TEX
    from .fig7 import STYLE, save_figure

    plt = _pyplot()
    surfaces = data["meta"]["surfaces"]
    methods = data["table3"]
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(2, 2, figsize=(7.2, 5.0), layout="constrained")
        width = 0.6
        for ax, (col, label) in zip(axes.flat, COLUMNS):
            for x, surface in enumerate(surfaces):
                present = [k for k in methods if surface in methods[k]["rows"]]
                offsets = (
                    np.linspace(-width / 2, width / 2, len(present)) if len(present) > 1 else [0]
                )
                for dx, key in zip(offsets, present):
                    ax.plot(
                        x + dx, methods[key]["rows"][surface][col], _method_marker(key),
                        color=SURFACE_COLOR[surface], mfc="white" if key == "soe" else
                        SURFACE_COLOR[surface], ms=5, zorder=3,
                    )  # fmt: skip
                ax.plot(x, data["paper"][surface][col], **PAPER_STYLE)
            ax.set_xticks(range(len(surfaces)), [SURFACE_TEX[s] for s in surfaces])
            ax.set_xlim(-0.6, len(surfaces) - 0.4)
            ax.set_title(f"({'abcd'[COLUMNS.index((col, label))]}) {_tex_label(label)}",
                         loc="left", fontweight="bold")  # fmt: skip
            ax.grid(axis="x", visible=False)
            shown = [m["rows"][s][col] for m in methods.values() for s in m["rows"]]
            shown += [data["paper"][s][col] for s in surfaces]
            low, high = min(shown), max(shown)
            ax.set_ylim(low - 0.42 * (high - low), high + 0.12 * (high - low))  # room for notes
            notes = [f"|Oustaloup − GL full| ≤ {_operator_spread(data, col):.0e}"]
            if "gl_short" in methods:
                notes.append(
                    f"|GL short − GL full| ≤ {_operator_spread(data, col, 'gl_short'):.0e}"
                )
            ax.text(0.02, 0.04, "\n".join(notes), transform=ax.transAxes, fontsize=6.5,
                    color="0.3")  # fmt: skip
        handles = [
            plt.Line2D([], [], marker=_method_marker(k), ls="none", color="0.35",
                       mfc="white" if k == "soe" else "0.35", label=methods[k]["label"])
            for k in methods
        ]  # fmt: skip
        handles.append(plt.Line2D([], [], label="paper (Table III)", **PAPER_STYLE))
        fig.legend(handles=handles, loc="outside lower center", ncol=4, frameon=False)
        fig.suptitle(
            "Table III under each fractional operator (PD and PID have none: one row each)",
            fontsize=9,
        )
    return save_figure(fig, out)


def _tex_label(label: str) -> str:
    return label.replace("e_p", "$e_p$").replace("e_f", "$e_f$")


def _paper_line(ax, value: float, color) -> None:
    ax.axhline(value, color=color, lw=0.9, ls=(0, (1, 2)), zorder=1.5)


def plot_gamma_c(data: Mapping, out: str | Path) -> Path:
    """The four Table III metrics against Gamma_c (phi of the preset); the paper dotted."""
    from .common import SURFACE_COLOR, SURFACE_STYLE, SURFACE_TEX
    from .fig7 import STYLE, save_figure

    plt = _pyplot()
    study = data["gamma_c"]
    preset = data["meta"]["preset"]["plant.gamma_c"]
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(2, 2, figsize=(7.2, 5.0), sharex=True, layout="constrained")
        for n, (ax, (col, label)) in enumerate(zip(axes.flat, COLUMNS)):
            for surface, rows in study["rows"].items():
                color = SURFACE_COLOR[surface]
                ax.plot(
                    [r["gamma_c"] for r in rows], [r[col] for r in rows], marker=".",
                    color=color, ls=SURFACE_STYLE[surface], label=SURFACE_TEX[surface], zorder=2,
                )  # fmt: skip
                _paper_line(ax, data["paper"][surface][col], color)
                match = study["best_match"][surface]
                if match["converged"]:
                    ax.plot(match["gamma_c"], match["metrics"][col], "*", color=color, ms=9,
                            mec="k", mew=0.5, zorder=4)  # fmt: skip
            ax.axvline(preset, color="0.45", lw=0.8, ls="--", zorder=1.4)
            ax.set_title(f"({'abcd'[n]}) {_tex_label(label)}", loc="left", fontweight="bold")
        for ax in axes[1]:
            ax.set_xlabel(r"Coulomb friction $\Gamma_c$ [N$\cdot$m]")
        handles, names = axes[0, 0].get_legend_handles_labels()
        handles += [
            plt.Line2D([], [], color="0.3", lw=0.9, ls=(0, (1, 2)), label="paper (Table III)"),
            plt.Line2D(
                [], [], color="0.45", lw=0.8, ls="--", label=rf"preset $\Gamma_c$ = {preset:g}"
            ),
            plt.Line2D([], [], marker="*", color="0.3", mec="k", mew=0.5, ms=9, ls="none",
                       label=r"$\Gamma_c$ giving the paper's $e_p$"),
        ]  # fmt: skip
        fig.legend(handles=handles, loc="outside lower center", ncol=4, frameon=False)
        fig.suptitle(
            rf"Table III against the Coulomb friction $\Gamma_c$ (not in the paper; "
            rf"$\varphi$ = {data['meta']['preset']['gains.phi']:g})",
            fontsize=9,
        )
    return save_figure(fig, out)


def plot_phi(data: Mapping, out: str | Path) -> Path:
    """(a, b) e_p, e_f against phi; (c) e_f with Gamma_c refitted to the paper's e_p;
    (d) the (Gamma_c, phi) plane: where e_p and e_f equal the paper's."""
    from .common import SURFACE_COLOR, SURFACE_STYLE, SURFACE_TEX
    from .fig7 import STYLE, save_figure

    plt = _pyplot()
    study, grid = data["phi"], data["grid"]
    preset = data["meta"]["preset"]
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(2, 2, figsize=(7.2, 5.4), layout="constrained")
        (ax_p, ax_f), (ax_c, ax_g) = axes
        for surface, rows in study["rows"].items():
            color, style = SURFACE_COLOR[surface], SURFACE_STYLE[surface]
            phis = [r["phi"] for r in rows]
            for ax, col in ((ax_p, "e_p_deg"), (ax_f, "e_f_N")):
                ax.plot(phis, [r[col] for r in rows], marker=".", color=color, ls=style,
                        label=SURFACE_TEX[surface])  # fmt: skip
                _paper_line(ax, data["paper"][surface][col], color)
            curve = [f for f in study["matched_curve"][surface] if f["converged"]]
            ax_c.plot([f["phi"] for f in curve], [f["metrics"]["e_f_N"] for f in curve],
                      marker=".", color=color, ls=style)  # fmt: skip
            _paper_line(ax_c, data["paper"][surface]["e_f_N"], color)
            ax_g.plot([f["gamma_c"] for f in curve], [f["phi"] for f in curve], color=color,
                      lw=1.4)  # fmt: skip
            g = np.asarray(grid["gamma_c"])
            p = np.asarray(grid["phi"])
            e_f = np.asarray(grid["surfaces"][surface]["e_f_N"], float)
            if e_f.shape == (p.size, g.size) and min(e_f.shape) > 1:
                ax_g.contour(g, p, e_f, levels=[data["paper"][surface]["e_f_N"]], colors=[color],
                             linewidths=0.9, linestyles=[(0, (3, 1.5))])  # fmt: skip
            for f in study["joint_match"][surface]:
                if f["converged"]:
                    for ax, x, y in ((ax_c, f["phi"], f["metrics"]["e_f_N"]),
                                     (ax_g, f["gamma_c"], f["phi"])):  # fmt: skip
                        ax.plot(x, y, "*", color=color, ms=10, mec="k", mew=0.5, zorder=4)
        for ax in (ax_p, ax_f, ax_c):
            ax.set_xscale("log")
            ax.axvline(preset["gains.phi"], color="0.45", lw=0.8, ls="--", zorder=1.4)
            ax.set_xlabel(r"boundary layer $\varphi$ of sat()")
        ax_g.set_yscale("log")
        ax_g.axhline(preset["gains.phi"], color="0.45", lw=0.8, ls="--", zorder=1.4)
        ax_g.axvline(preset["plant.gamma_c"], color="0.45", lw=0.8, ls="--", zorder=1.4)
        ax_g.set_xlabel(r"Coulomb friction $\Gamma_c$ [N$\cdot$m]")
        ax_g.set_ylabel(r"$\varphi$")
        ax_p.set_ylabel(r"$e_p$ [deg]")
        ax_f.set_ylabel(r"$e_f$ [N]")
        ax_c.set_ylabel(r"$e_f$ [N]")
        g_pre = preset["plant.gamma_c"]
        ax_p.set_title(rf"(a) $e_p$, $\Gamma_c$ = {g_pre:g}", loc="left", fontweight="bold")
        ax_f.set_title(rf"(b) $e_f$, $\Gamma_c$ = {g_pre:g}", loc="left", fontweight="bold")
        ax_c.set_title(r"(c) $e_f$, $\Gamma_c$ refitted to the paper's $e_p$", loc="left",
                       fontweight="bold")  # fmt: skip
        ax_g.set_title(r"(d) paper's $e_p$ (solid), $e_f$ (dashed)", loc="left",
                       fontweight="bold")  # fmt: skip
        handles, _ = ax_p.get_legend_handles_labels()
        handles += [
            plt.Line2D([], [], color="0.3", lw=0.9, ls=(0, (1, 2)), label="paper (Table III)"),
            plt.Line2D([], [], color="0.45", lw=0.8, ls="--", label="preset"),
            plt.Line2D([], [], marker="*", color="0.3", mec="k", mew=0.5, ms=10, ls="none",
                       label=r"paper's $e_p$ and $e_f$ both"),
        ]  # fmt: skip
        fig.legend(handles=handles, loc="outside lower center", ncol=4, frameon=False)
        fig.suptitle(r"The boundary layer $\varphi$ of sat() (not in the paper) against "
                     r"$e_p$ and $e_f$", fontsize=9)  # fmt: skip
    return save_figure(fig, out)


def plot_degree(data: Mapping, out: str | Path) -> Path:
    """Degree-number readings of (4): u(t) and F_e(t) of the variants, their RMSV, and the
    RMSV^2 by phase of the closed loop and of the ideal-tracking estimates."""
    from .common import SURFACE_TEX
    from .fig7 import REF, STYLE, save_figure

    plt = _pyplot()
    study = data["degree"]
    surface = data["meta"]["trace_surface"]
    traces = data.get("_traces", {})
    keys = [k for k in TRACE_VARIANTS if k in traces and k in study["variants"]]
    on = [k for k in keys if study["variants"][k]["rows"][surface]["u_max_V"] <= TRACE_LIMIT_V]
    off = [k for k in keys if k not in on]
    paper = data["paper"][surface]["rmsv_V"]
    with plt.rc_context(STYLE):
        fig = plt.figure(figsize=(7.2, 6.2), layout="constrained")
        top, bottom = fig.subfigures(2, 1, height_ratios=[1.0, 1.05])
        ax_u, ax_f = top.subplots(1, 2, sharex=True)
        ax_r, ax_d = bottom.subplots(1, 2, width_ratios=[1.0, 1.1])
        for n, key in enumerate(on):
            tr = traces[key]
            style = dict(color=VARIANT_COLORS[n % len(VARIANT_COLORS)], lw=1.0,
                         ls=("-", "--", "-.", ":")[n // len(VARIANT_COLORS) % 4])  # fmt: skip
            label = study["variants"][key]["label"]
            ax_u.plot(tr["t"], tr["u"], label=label, **style)
            ax_f.plot(tr["t"], tr["F_e"], **style)
        v_sat = 10.0
        for level in (v_sat, -v_sat):
            ax_u.axhline(level, color="0.35", lw=0.8, ls=":")
        ax_f.axhline(20.0, label=r"$F_d$", **REF)
        if off:
            names = ", ".join(study["variants"][k]["label"] for k in off)
            ax_u.text(0.02, 0.97, f"off scale: {names}", transform=ax_u.transAxes, fontsize=6.5,
                      va="top", color="0.3", wrap=True)  # fmt: skip
        ax_u.set_title(f"(a) control voltage, {SURFACE_TEX[surface]}", loc="left",
                       fontweight="bold")  # fmt: skip
        ax_f.set_title("(b) contact force", loc="left", fontweight="bold")
        ax_u.set_ylabel("$u$ [V]")
        ax_f.set_ylabel("$F_e$ [N]")
        for ax in (ax_u, ax_f):
            ax.set_xlabel("time $t$ [s]")
            ax.set_xlim(0, tr["t"][-1] if on else 10)
        top.legend(*ax_u.get_legend_handles_labels(), loc="outside lower center", ncol=4,
                   frameon=False, fontsize=7)  # fmt: skip

        # (c) RMSV of each variant
        rows = [(study["variants"][k]["label"], study["variants"][k]["rows"][surface])
                for k in study["variants"]]  # fmt: skip
        y = np.arange(len(rows))[::-1]
        for yi, (_, row) in zip(y, rows):
            color = OUTCOME_COLORS.get(row["outcome"], "0.55")
            ax_r.barh(yi, row["rmsv_V"], color=color, height=0.7)
            value = row["rmsv_V"]
            text = (
                f"{value:.2f}" if value < 100 else f"{value:.0f}" if value < 1e4 else f"{value:.1e}"
            )
            ax_r.text(value * 1.08, yi, text, va="center", fontsize=6.5)
        ax_r.set_yticks(y, [r[0] for r in rows], fontsize=7)
        ax_r.set_xscale("log")
        ax_r.axvline(paper, color="k", lw=1.0, ls="--")
        ax_r.set_xlabel("RMSV [V]")
        ax_r.grid(axis="y", visible=False)
        ax_r.set_xlim(right=max(r[1]["rmsv_V"] for r in rows) * 4)
        ax_r.set_title(f"(c) RMSV by reading, {SURFACE_TEX[surface]}", loc="left",
                       fontweight="bold")  # fmt: skip
        outcome_handles = [
            plt.Rectangle((0, 0), 1, 1, color=c, label=k) for k, c in OUTCOME_COLORS.items()
        ] + [plt.Rectangle((0, 0), 1, 1, color="0.55", label="does not regulate"),
             plt.Line2D([], [], color="k", ls="--", label=f"paper {paper:.2f} V")]  # fmt: skip
        ax_r.legend(handles=outcome_handles, fontsize=6.5, loc="upper center",
                    bbox_to_anchor=(0.5, -0.2), ncol=3, frameon=False)  # fmt: skip

        # (d) RMSV^2 by phase, linear (the phases add up); an off-scale bar is cut and labelled
        post = study["post_hoc"][surface]
        ideal = study["ideal_tracking"]
        rad_sq = post["closed_loop_rad"]["rmsv_sq_by_phase_V2"]
        deg_sq = post["closed_loop_deg_numbers"]["rmsv_sq_by_phase_V2"]
        free = next(iter(rad_sq))
        mixed = {k: (deg_sq[k] if k == free else v) for k, v in rad_sq.items()}
        sources = [
            ("closed loop, rad (ours)", rad_sq),
            ("ours, free motion in deg", mixed),
            ("closed loop, (4) in deg", deg_sq),
            ("ideal tracking, rad", ideal["rad_numbers"]["rmsv_sq_by_phase_V2"]),
            ("ideal tracking, deg", ideal["degree_numbers"]["rmsv_sq_by_phase_V2"]),
        ]
        totals = [sum(src.values()) for _, src in sources]
        limit = 1.45 * max([paper**2] + [t for t in totals if t < 3 * paper**2])
        phase_colors = ("#56B4E9", "#E69F00", "#009E73")
        y = np.arange(len(sources))[::-1]
        for yi, (_, src), total in zip(y, sources, totals):
            left = 0.0
            for n, (phase, value) in enumerate(src.items()):
                width = max(min(left + value, limit) - left, 0.0)
                ax_d.barh(yi, width, left=left, color=phase_colors[n], height=0.65,
                          label=phase if yi == y[0] else None)  # fmt: skip
                left += value
            if total <= limit:
                ax_d.text(total + 0.03 * limit, yi, f"{math.sqrt(total):.2f} V", va="center",
                          fontsize=6.5, bbox=dict(fc="white", ec="none", pad=0.4))  # fmt: skip
            else:
                ax_d.text(0.98 * limit, yi, f"{total:.0f} V² → {math.sqrt(total):.2f} V",
                          va="center", ha="right", fontsize=6.5, color="white")  # fmt: skip
        ax_d.axvline(paper**2, color="k", lw=1.0, ls="--", label=f"paper ({paper:.2f} V)²")
        ax_d.set_yticks(y, [s[0] for s in sources], fontsize=7)
        ax_d.set_xlim(0, limit * 1.2)
        ax_d.set_xlabel(r"RMSV$^2$ [V$^2$] (the phases add up)")
        ax_d.grid(axis="y", visible=False)
        ax_d.set_title(f"(d) RMSV² by phase, {SURFACE_TEX[surface]}", loc="left",
                       fontweight="bold")  # fmt: skip
        ax_d.legend(fontsize=6.5, loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=2,
                    frameon=False)  # fmt: skip
        fig.suptitle("Degree-number readings of the motor equation (4): hypotheses, not the "
                     "model", fontsize=9)  # fmt: skip
    return save_figure(fig, out)


def write_figures(data: Mapping, out_dir: str | Path) -> list[Path]:
    return [
        plot_operator(data, figure_path(out_dir, "operator")),
        plot_gamma_c(data, figure_path(out_dir, "gamma_c")),
        plot_phi(data, figure_path(out_dir, "phi")),
        plot_degree(data, figure_path(out_dir, "degree")),
    ]


# ---------------------------------------------------------------------------------------
# Report
# ---------------------------------------------------------------------------------------
def _f(value, digits: int = 4) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return f"{value:.{digits}f}"


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    """A markdown table (a "|" inside a cell is escaped)."""

    def line(cells):
        return "| " + " | ".join(str(c).replace("|", "\\|") for c in cells) + " |"

    return [line(header), "|" + "|".join("---" for _ in header) + "|"] + [line(r) for r in rows]


def _name(surface: str) -> str:
    return {"pd": "PD", "pid": "PID", "pd_mu": "PD^μ", "pi_lambda_d_mu": "PI^λD^μ"}[surface]


def format_markdown(data: Mapping, *, figures: Sequence[str] = ()) -> str:
    """The report: conclusion, per-column findings, then the tables of each study.

    ``figures``: paths (relative to the report) of the PNGs to embed, each after its study;
    none in the docs copy (the figures are not committed).
    """
    meta = data["meta"]
    surfaces = meta["surfaces"]
    methods = data["table3"]
    lines = [
        "# Fidelity study: our Table III against the paper's",
        "",
        "Which differences come from the fractional operator, which from the paper's units and "
        "which from values the paper never gives, measured. Reproduce with "
        f"`{meta['command']}` (run from the repository root; it writes `results/fidelity.json`, "
        "`results/fidelity.md`, the figures `results/fidelity_*.png` and, without `--quick`, "
        "this file as `docs/fidelity.md`). Every variant below is a Params replacement or a "
        "post-processing of a run, never a new default: the presets are unchanged.",
        "",
    ]
    if meta["quick"]:
        lines += ["**Reduced study (`--quick`)**: fewer surfaces, operators and sweep points.", ""]
    lines += ["## Conclusion", "", data["conclusion"], "", "## Column by column", ""]
    for col, label in COLUMNS:
        lines += [f"- **{label}.** {data['findings'].get(col, '')}"]
    lines += [""]
    shown = {Path(f).stem.removeprefix("fidelity_"): f for f in figures}

    def figure(name: str, caption: str) -> list[str]:
        return [f"![{caption}]({shown[name]})", ""] if name in shown else []

    # 1. operator
    lines += [
        "## 1. The fractional operator",
        "",
        "Table III (paper preset) under each operator. PD and PID have no fractional operator "
        "(flexjax builds none for them), so their rows are the same under every method and are "
        "run once. Oustaloup: band "
        f"{_band_text(methods)} rad/s, Tustin at T = {meta['dt_s'] * 1e3:g} ms.",
        "",
    ]
    rows = []
    for surface in surfaces:
        present = [k for k in methods if surface in methods[k]["rows"]]
        for key in present:
            r = methods[key]["rows"][surface]
            label = methods[key]["label"] if surface in meta["fractional_surfaces"] else (
                "none (no fractional operator)")  # fmt: skip
            rows.append([_name(surface), label] + [_f(r[c]) for c, _ in COLUMNS])
        p = data["paper"][surface]
        rows.append([_name(surface), "**paper**"] + [f"**{_f(p[c])}**" for c, _ in COLUMNS])
    lines += _table(["surface", "operator"] + [lab for _, lab in COLUMNS], rows) + [""]
    rows = [
        [m["label"]] + [f"{m['diff_vs_gl_full'][c]['max_abs']:.1e}" for c, _ in COLUMNS]
        for k, m in methods.items()
        if k != "gl_full"
    ]
    lines += ["Largest |difference| from GL full memory over the fractional surfaces:", ""]
    lines += _table(["operator"] + [lab for _, lab in COLUMNS], rows) + [""]
    bands = data["oustaloup_bands"]
    if any(len(rs) > 1 for per in bands.values() for rs in per.values()):
        lines += ["Oustaloup band [ω_b, ω_h] (rad/s), the paper does not give it:", ""]
        rows = []
        for key, per in bands.items():
            for surface, rs in per.items():
                for r in rs:
                    rows.append(
                        [methods[key]["label"], _name(surface), f"{r['omega_b']:g} … "
                         f"{r['omega_h']:g}"] + [_f(r[c]) for c, _ in COLUMNS] + [r["status"]]
                    )  # fmt: skip
        lines += _table(["filter", "surface", "band"] + [lab for _, lab in COLUMNS] + ["status"],
                        rows) + [""]  # fmt: skip

    lines += figure("operator", "Table III under each operator, beside the paper")

    # 2. Gamma_c
    g = data["gamma_c"]
    lines += [
        "## 2. Coulomb friction Γ_c (not in the paper)",
        "",
        f"Variant: the true plant's Γ_c (the preset's {meta['preset']['plant.gamma_c']:g} N·m "
        f"is SPEC's choice), φ = {meta['preset']['gains.phi']:g}. Cells: e_p [deg] / e_f [N] / "
        "RMSV [V].",
        "",
    ]
    rows = []
    for i, value in enumerate(g["values"]):
        cells = []
        for surface in surfaces:
            r = g["rows"][surface][i]
            cells.append(f"{_f(r['e_p_deg'], 3)} / {_f(r['e_f_N'], 3)} / {_f(r['rmsv_V'], 3)}")
        rows.append([f"{value:g}"] + cells)
    lines += _table(["Γ_c [N·m]"] + [_name(s) for s in surfaces], rows) + [""]
    lines += [
        "The Γ_c that gives the paper's e_p (Illinois false position, |e_p − paper| ≤ "
        f"{_tolerance(g)} deg; each value is a run at that Γ_c):",
        "",
    ]
    rows = []
    for surface in surfaces:
        m = g["best_match"][surface]
        r, p = m["metrics"], data["paper"][surface]
        rows.append(
            [_name(surface), _gamma_text(m), f"{_f(r['e_p_deg'])} ({_f(p['e_p_deg'])})",
             f"{_f(r['e_f_N'])} ({_f(p['e_f_N'])})", f"{_f(r['rmse'])} ({_f(p['rmse'])})",
             f"{_f(r['rmsv_V'])} ({_f(p['rmsv_V'])})", str(m["iterations"])]
        )  # fmt: skip
    lines += _table(
        ["surface", "Γ_c [N·m]", "e_p (paper)", "e_f (paper)", "RMSE (paper)", "RMSV (paper)",
         "iterations"], rows,
    ) + [""]  # fmt: skip

    lines += figure("gamma_c", "Table III against the Coulomb friction")

    # 3. phi
    ph = data["phi"]
    lines += [
        "## 3. Boundary layer φ of sat() (not in the paper)",
        "",
        f"Variant: φ of (35), Γ_c = {meta['preset']['plant.gamma_c']:g} N·m. Cells: e_p [deg] / "
        "e_f [N].",
        "",
    ]
    rows = []
    for i, value in enumerate(ph["values"]):
        cells = [
            f"{_f(ph['rows'][s][i]['e_p_deg'], 3)} / {_f(ph['rows'][s][i]['e_f_N'], 3)}"
            for s in surfaces
        ]
        rows.append([f"{value:g}"] + cells)
    lines += _table(["φ"] + [_name(s) for s in surfaces], rows) + [""]
    lines += [
        "Γ_c refitted to the paper's e_p at each φ (so every cell has the paper's e_p): "
        "Γ_c [N·m] → e_f [N], with the paper's e_f in the header.",
        "",
    ]
    rows = []
    for i, value in enumerate(ph["values"]):
        cells = []
        for s in surfaces:
            f = ph["matched_curve"][s][i]
            cells.append(
                f"{f['gamma_c']:.4f} → {_f(f['metrics']['e_f_N'], 3)}" if f["converged"] else "-"
            )
        rows.append([f"{value:g}"] + cells)
    lines += _table(
        ["φ"] + [f"{_name(s)} ({_f(data['paper'][s]['e_f_N'], 3)})" for s in surfaces], rows
    ) + [""]  # fmt: skip
    rows = []
    for s in surfaces:
        for f in ph["joint_match"][s]:
            r, p = f["metrics"], data["paper"][s]
            rows.append(
                [_name(s), f"{f['phi']:.4g}", _gamma_text(f), f"{_f(r['e_p_deg'])} "
                 f"({_f(p['e_p_deg'])})", f"{_f(r['e_f_N'])} ({_f(p['e_f_N'])})",
                 f"{_f(r['rmsv_V'])} ({_f(p['rmsv_V'])})"]
            )  # fmt: skip
        if not ph["joint_match"][s]:
            rows.append([_name(s), "none in the grid", "-", "-", "-", "-"])
    lines += [
        "A (Γ_c, φ) pair with both the paper's e_p and e_f (where e_f on the refitted "
        "curve crosses the paper's, φ interpolated in log φ, Γ_c refitted there):",
        "",
    ]
    lines += _table(["surface", "φ", "Γ_c [N·m]", "e_p (paper)", "e_f (paper)",
                     "RMSV (paper)"], rows) + [""]  # fmt: skip

    lines += figure("phi", "e_p and e_f against the boundary layer, and the (Gamma_c, phi) plane")

    # 4. degree numbers
    d = data["degree"]
    lines += [
        "## 4. Degree numbers in the motor equation (hypotheses about the paper's simulation)",
        "",
        f"Variants: the J and/or v of (4) multiplied by 180/π = {d['factor']:.4f} (what (4) "
        "gives when the angles are degree numbers and J, v keep their SI values), in the true "
        "plant, in the controller's nominal model, or both. Physically inconsistent; kept out of "
        "the presets. Outcome as in Figs. 8-12 (regulates: steady force within 2 % of F_d).",
        "",
    ]
    rows = []
    for v in d["variants"].values():
        cells = []
        for s in surfaces:
            r = v["rows"][s]
            cells.append(f"{_volts(r['rmsv_V'])} V, {r['outcome']}")
        rows.append([v["label"]] + cells)
    lines += _table(["reading"] + [_name(s) for s in surfaces], rows) + [""]
    trace = meta["trace_surface"]
    rows = []
    for v in d["variants"].values():
        r = v["rows"][trace]
        rows.append([v["label"], _f(r["e_p_deg"]), _f(r["e_f_N"]), _volts(r["rmsv_V"], 3),
                     _volts(r["u_max_V"]), _f(r["f_steady_N"], 2), r["note"]])  # fmt: skip
    lines += [f"{_name(trace)} in detail:", ""]
    lines += _table(["reading", "e_p", "e_f", "RMSV [V]", "max |u| [V]", "F_steady [N]",
                     "outcome"], rows) + [""]  # fmt: skip
    lines += ["What each reading is:", ""]
    lines += [f"- *{v['label']}*: {v['description']}." for v in d["variants"].values()]
    lines += [""]
    phases = list(d["ideal_tracking"]["rad_numbers"]["rmsv_sq_by_phase_V2"])
    rows = []
    sources = [
        ("ideal tracking of (51), rad numbers", d["ideal_tracking"]["rad_numbers"]),
        ("ideal tracking of (51), degree numbers", d["ideal_tracking"]["degree_numbers"]),
    ]
    for s in surfaces:
        sources += [
            (f"{_name(s)} closed loop (ours)", d["post_hoc"][s]["closed_loop_rad"]),
            (f"{_name(s)} closed loop, (4) re-read in degrees", d["post_hoc"][s][
                "closed_loop_deg_numbers"]),
        ]  # fmt: skip
    for label, src in sources:
        parts = src["rmsv_sq_by_phase_V2"]
        rows.append([label] + [_f(parts[p], 3) for p in phases] + [_f(src["rmsv_V"], 3)])
    lines += [
        "RMSV² by phase (V²; the phases add up to RMSV²). *Ideal tracking*: V of (4) along the "
        "desired trajectory (51), Γ_l = F_d l from the wall on, Γ_c sign θ̇_d. *Re-read in "
        "degrees*: our closed-loop u plus (180/π − 1)(J n² θ̈_l + v n² θ̇_l)/(K n) along our own "
        "θ_l(t) (post-processing of the SI run).",
        "",
    ]
    lines += _table(["voltage", *phases, "RMSV [V]"], rows) + [""]
    lines += figure("degree", "Degree-number readings of the motor equation")
    return "\n".join(lines) + "\n"


def _volts(value: float, digits: int = 2) -> str:
    """A voltage: fixed point below 1000 V, three significant digits above."""
    if value is None or not math.isfinite(value):
        return "-"
    return f"{value:.{digits}f}" if abs(value) < 1000 else f"{value:.2e}"


def _band_text(methods: Mapping) -> str:
    for m in methods.values():
        if "band_rad_s" in m:
            return f"{m['band_rad_s'][0]:g} … {m['band_rad_s'][1]:g}"
    return "-"


def _tolerance(g: Mapping) -> str:
    tols = {m["tolerance_deg"] for m in g["best_match"].values()}
    return ", ".join(f"{t:g}" for t in sorted(tols))


def _gamma_text(match: Mapping) -> str:
    if match["converged"]:
        return f"{match['gamma_c']:.5f}"
    if not match["bracketed"]:
        return f"not in [{match['bracket'][0]:g}, {match['bracket'][1]:g}]"
    return f"{match['gamma_c']:.5f} (not converged)"


# ---------------------------------------------------------------------------------------
# Output files and the command line
# ---------------------------------------------------------------------------------------
def json_ready(data: Mapping) -> dict:
    """The results without the figure-only time series."""
    return {k: v for k, v in data.items() if not k.startswith("_")}


def write_text(path: str | Path, text: str) -> Path:
    with atomic_output(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def write_outputs(
    data: Mapping,
    out_dir: str | Path = RESULTS_DIR,
    *,
    docs: str | Path | None = None,
    figures: bool = True,
) -> list[Path]:
    """fidelity.json, the figures and fidelity.md in ``out_dir``; the report again as
    ``docs`` (without the figure links: the figures are not committed)."""
    out_dir = Path(out_dir)
    written = [write_json(out_dir / "fidelity.json", json_ready(data))]
    pngs = write_figures(data, out_dir) if figures else []
    written += pngs
    names = [p.name for p in pngs]
    written.append(write_text(out_dir / "fidelity.md", format_markdown(data, figures=names)))
    if docs is not None:
        written.append(write_text(docs, format_markdown(data)))
    return written


def add_arguments(parser) -> None:
    """Options of ``flexjax fidelity``."""
    parser.add_argument(
        "--quick", action="store_true",
        help="reduced study (PD^mu only, Oustaloup N = 5, 3-point sweeps; about a minute)",
    )  # fmt: skip
    parser.add_argument(
        "--surfaces", nargs="+", default=None, metavar="SURFACE",
        help=f"sliding surfaces (default: all of {', '.join(SURFACES)}; --quick: pd_mu)",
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


def run_from_args(args) -> None:
    plan = QUICK if args.quick else FULL
    if args.surfaces:
        unknown = [s for s in args.surfaces if s not in SURFACES]
        if unknown:
            raise ValueError(f"--surfaces {unknown}: allowed: {list(SURFACES)}")
        plan = dataclasses.replace(plan, surfaces=tuple(args.surfaces))
    docs = args.docs
    if docs is None:
        docs = None if args.quick else DOCS_PATH
    elif docs.lower() == "none":
        docs = None
    print(f"fidelity study ({'quick' if plan.quick else 'full'}): "
          f"{', '.join(SURFACE_TEXT[s] for s in plan.surfaces)}", flush=True)  # fmt: skip
    data = run_fidelity(plan, log=lambda text: print(text, flush=True))
    print()
    print(data["conclusion"])
    for col, label in COLUMNS:
        print(f"\n{label}: {data['findings'][col]}")
    print()
    for path in write_outputs(data, args.out_dir, docs=docs, figures=not args.no_figures):
        print(f"wrote {path}")
    print(f"({data['meta']['runs']} runs in {data['meta']['elapsed_s']:.0f} s)")


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m experiments.fidelity``: the same as ``flexjax fidelity``."""
    from .cli import main as cli_main

    return cli_main(["fidelity", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
