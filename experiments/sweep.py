"""Shared machinery of the robustness figures (Figs. 8-12): run a grid of scenarios through
``flexjax.simulate_batch`` (series on), classify what each scenario does, build the JSON rows
and the claims, print the verdicts.

A scenario's *outcome* says what happened, not what the paper hoped for:

* ``diverged`` / ``saturated``: flexjax's status (the state ran away; |u| passed V_sat);
* ``no contact``: the tip never reached the wall (F_e = 0 throughout);
* ``regulates``: the steady force (mean F_e over t >= t_steady) is within ``band`` of F_d;
* ``still settling``: F_e still moves by more than ``band`` F_d between t_steady and t_f;
* ``second equilibrium``: settled on F = kappa (theta_l - theta_d), kappa = k_e* l, the
  other root of (F - F_d)(F - kappa (theta_l - theta_d)) = 0 (SPEC, "What to expect");
* ``off target``: settled elsewhere.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence

import jax
import numpy as np

import flexjax as fj

from .common import METRIC_KEYS, PARAMETERS, apply_overrides, config_record, metrics_dict, scenario
from .options import make_config

# Swept parameters (names of common.PARAMETERS): symbol (mathtext), plain name, unit.
SWEPT = {
    "k_e": (r"$k_e$", "k_e", "N/m"),
    "v_e": (r"$v_e$", "v_e", r"N$\cdot$s/m"),
    "k_e_star": (r"$k_e^*$", "k_e*", "N/m"),
    "m": (r"$m$", "m", "kg"),
    "v": (r"$v$", "v", r"kg$\cdot$m$^2$/s"),
    "gamma_c": (r"$\Gamma_c$", "Gamma_c", r"N$\cdot$m"),
}
PLAIN_UNITS = {"k_e": "N/m", "v_e": "N s/m", "k_e_star": "N/m", "m": "kg", "v": "kg m^2/s"}
PLAIN_UNITS["gamma_c"] = "N m"

# Every sweep batches all of SWEPT (the unswept ones at their preset value) and pads its batch
# to a multiple of QUANTUM scenarios (repeating the last; the copies are dropped), so figures
# that share a Config and a padded size share one compiled loop: Figs. 8, 9 and 10 (5, 5 and
# 7 scenarios) run under one compile in one process. The compile costs seconds, the extra
# batched leaves and the few padded scenarios almost nothing.
SHARED_AXES = tuple(SWEPT)
QUANTUM = 4

# Keys of one row of a figure's JSON: the swept parameters, then these.
ROW_KEYS = (*METRIC_KEYS, "outcome", "note")
OUTCOMES = (
    "regulates",
    "still settling",
    "second equilibrium",
    "off target",
    "no contact",
    "saturated",
    "diverged",
)
BAND = 0.02  # relative force band of "regulates" (fj.summarize's default)
EQUILIBRIUM_TOL = 0.01  # rad: |F/kappa - (theta_l - theta_d)| of the second equilibrium


@dataclasses.dataclass(frozen=True)
class Outcome:
    tag: str  # one of OUTCOMES
    note: str  # short human-readable description (legends, tables)
    end: int | None = None  # diverged: the last sample before the state froze


@dataclasses.dataclass
class Sweep:
    """A grid of scenarios run with one Config: values, metrics, series, outcomes."""

    params: fj.Params  # the base scenario (unbatched)
    config: fj.Config
    names: tuple[str, ...]  # swept parameter names (keys of SWEPT)
    values: dict[str, np.ndarray]  # name -> (size,)
    metrics: list[dict]  # per scenario: common.METRIC_KEYS, status as its name
    series: list[dict[str, np.ndarray]]  # per scenario: Series fields as float64 arrays
    outcomes: list[Outcome]

    @property
    def size(self) -> int:
        return len(self.metrics)

    def value(self, i: int) -> dict[str, float]:
        return {name: float(self.values[name][i]) for name in self.names}

    def rows(self) -> list[dict]:
        """One JSON row per scenario: swept values, metrics, outcome, note."""
        return [
            {
                **self.value(i),
                **self.metrics[i],
                "outcome": self.outcomes[i].tag,
                "note": self.outcomes[i].note,
            }
            for i in range(self.size)
        ]

    def record(self) -> dict:
        """What identifies the runs: static choices, F_d, the swept names."""
        return {
            **config_record(self.config),
            "F_d_N": float(self.params.impedance.F_d),
            "swept": list(self.names),
            "band": BAND,
        }


def preset_value(params: fj.Params, name: str) -> float:
    group, fields = PARAMETERS[name]
    return float(getattr(getattr(params, group), fields[0]))


def run_sweep(
    values: Mapping[str, Sequence[float]],
    *,
    params: fj.Params | None = None,
    surface: str = "pd_mu",
    dtype: str = "float64",
    **options,
) -> Sweep:
    """The product of ``values`` (names of :data:`SWEPT`, the first varies slowest), run in
    one ``flexjax.simulate_batch`` with series. Unswept parameters keep ``params``
    (default: the paper preset); the controller's nominal model is never changed.
    ``options`` are those of :func:`~experiments.options.make_config`."""
    params = scenario(params, dtype)
    unknown = [name for name in values if name not in SWEPT]
    if unknown:
        raise ValueError(f"cannot sweep {unknown}; allowed: {list(SWEPT)}")
    config = make_config(surface, dtype=dtype, **options)
    names = tuple(values)
    size, swept = 1, {}
    if names:  # an empty ``values`` is one run of ``params``
        grid = fj.grid(params, {PARAMETERS[n][0] + "." + n: list(v) for n, v in values.items()})
        size = grid.size
        swept = {n: grid.values[PARAMETERS[n][0] + "." + n] for n in names}
    table = {n: np.full(size, preset_value(params, n)) for n in SHARED_AXES}
    table.update({n: np.asarray(v, dtype=float) for n, v in swept.items()})
    padded = -(-size // QUANTUM) * QUANTUM
    index = np.minimum(np.arange(padded), size - 1)
    batched = apply_overrides(params, {n: v[index] for n, v in table.items()})
    result = fj.simulate_batch(batched, config, series=True, chunk_size=padded)
    metrics = [metrics_dict(jax.tree.map(lambda a, i=i: a[i], result.metrics)) for i in range(size)]
    fields = result.series._asdict()
    series = [
        {k: np.asarray(v[i], dtype=np.float64) for k, v in fields.items()} for i in range(size)
    ]
    k_e_star = table["k_e_star"]
    outcomes = [
        classify(metrics[i], series[i], params, config, float(k_e_star[i])) for i in range(size)
    ]
    return Sweep(params, config, names, {n: table[n] for n in names}, metrics, series, outcomes)


def frozen_from(series: Mapping[str, np.ndarray]) -> int | None:
    """First sample from which the plant state stays constant to the end (how flexjax
    freezes a diverged scenario), or None if it moves until t_f."""
    moving = (np.diff(series["theta_l"]) != 0) | (np.diff(series["theta_t"]) != 0)
    idx = np.flatnonzero(moving)
    last = int(idx[-1]) + 1 if idx.size else 0
    return None if last >= series["t"].size - 1 else last


def classify(
    metrics: Mapping, series: Mapping[str, np.ndarray], params, config, k_e_star: float
) -> Outcome:
    """The outcome of one scenario (see the module docstring)."""
    F_d = float(params.impedance.F_d)
    t = series["t"]
    if metrics["status"] == "diverged":
        end = frozen_from(series)
        when = f" at t = {t[end]:.2f} s" if end is not None else ""
        return Outcome("diverged", f"diverged{when}", end)
    if metrics["status"] == "saturated":
        return Outcome("saturated", f"saturated (max |u| = {metrics['u_max_V']:.0f} V)")
    F = series["F_e"]
    if not np.any(F > 0):
        return Outcome("no contact", "never reaches the wall (F_e = 0)")
    f = metrics["f_steady_N"]
    if abs(f - F_d) <= BAND * F_d:
        return Outcome("regulates", f"regulates at {f:.2f} N")
    k_s = min(round(config.t_steady / config.dt), t.size - 1)
    if abs(F[-1] - F[k_s]) > BAND * F_d:
        return Outcome("still settling", f"still changing: {F[-1]:.1f} N at t = {t[-1]:g} s")
    kappa = k_e_star * float(params.nominal.l)
    window = slice(k_s, None)
    gap = np.mean(series["theta_l"][window] - series["theta_d"][window])
    if abs(f / kappa - gap) <= EQUILIBRIUM_TOL:
        return Outcome("second equilibrium", f"settles at {f:.1f} N: second equilibrium")
    return Outcome("off target", f"settles at {f:.1f} N")


# ---------------------------------------------------------------------------------------
# Claims and verdicts
# ---------------------------------------------------------------------------------------
def claim(text: str, holds: bool, measured: str) -> dict:
    return {"claim": text, "holds": bool(holds), "measured": measured}


def verdict_lines(figure: str, claims: Sequence[Mapping]) -> list[str]:
    """``Fig. 8: paper claim "...": holds (measured ...)`` per claim."""
    return [
        f'{figure}: paper claim "{c["claim"]}": '
        f"{'holds' if c['holds'] else 'does not hold'} (measured {c['measured']})"
        for c in claims
    ]


def value_text(name: str, value: float) -> str:
    """``k_e* = 30 N/m`` (plain text)."""
    return f"{SWEPT[name][1]} = {value:g} {PLAIN_UNITS[name]}"


def value_label(name: str, value: float) -> str:
    """``$k_e^*$ = 30 N/m`` (mathtext)."""
    return f"{SWEPT[name][0]} = {value:g} {SWEPT[name][2]}"


def outcome_summary(sweep: Sweep, name: str, tags: Sequence[str] = ("regulates",)) -> str:
    """``k_e* = 5, 10 N/m regulate (19.99-20.00 N); k_e* = 20 N/m: still changing ...``."""
    parts = []
    good = [i for i, o in enumerate(sweep.outcomes) if o.tag in tags]
    if good:
        vals = ", ".join(f"{sweep.values[name][i]:g}" for i in good)
        forces = [sweep.metrics[i]["f_steady_N"] for i in good]
        low, high = f"{min(forces):.2f}", f"{max(forces):.2f}"
        parts.append(
            f"{SWEPT[name][1]} = {vals} {PLAIN_UNITS[name]}: F_steady "
            f"{low if low == high else low + '-' + high} N"
        )
    for i, o in enumerate(sweep.outcomes):
        if o.tag not in tags:
            parts.append(f"{value_text(name, sweep.values[name][i])}: {o.note}")
    return "; ".join(parts)


def regulation_claim(sweep: Sweep, name: str, text: str) -> dict:
    """The claim that every scenario regulates F_d (measured: what each one does)."""
    holds = all(o.tag == "regulates" for o in sweep.outcomes)
    return claim(text, holds, outcome_summary(sweep, name))


def saturation_claim(sweep: Sweep, text: str) -> dict:
    u_max = max(m["u_max_V"] for m in sweep.metrics)
    v_sat = float(sweep.params.plant.v_sat)
    n_bad = sum(m["status"] != "ok" for m in sweep.metrics)
    measured = f"max |u| = {u_max:.2f} V over {sweep.size} scenarios (V_sat = {v_sat:g} V)"
    if n_bad:
        measured += f"; {n_bad} saturated or diverged"
    return claim(text, u_max <= v_sat and n_bad == 0, measured)


# ---------------------------------------------------------------------------------------
# Output
# ---------------------------------------------------------------------------------------
TABLE = (
    ("e_p_deg", "e_p [deg]", "{:>9.4f}"),
    ("e_f_N", "e_f [N]", "{:>9.4f}"),
    ("rmsv_V", "RMSV [V]", "{:>9.4f}"),
    ("f_steady_N", "F_ss [N]", "{:>9.3f}"),
    ("u_max_V", "max|u|", "{:>9.3f}"),
)


def _cell(value, width: int) -> str:
    if isinstance(value, float):
        return f"{value:>{width}.6g}"
    return f"{value!s:>{width}}"


def format_rows(rows: Sequence[Mapping], names: Sequence[str]) -> str:
    """A fixed-width table of JSON rows; ``names`` are the leading (swept) columns."""
    width = {n: max(16, 2 + max(len(str(r[n])) for r in rows)) for n in names}
    head = "".join(
        f"{(SWEPT[n][1] + ' [' + PLAIN_UNITS[n] + ']') if n in SWEPT else n:>{width[n]}}"
        for n in names
    )
    head += "".join(f"{label:>10}" for _, label, _ in TABLE) + "  status     outcome"
    lines = [head, "-" * len(head)]
    for row in rows:
        line = "".join(_cell(row[n], width[n]) for n in names)
        for key, _, fmt in TABLE:
            value = row[key]
            line += " " + (fmt.format(value) if value is not None else f"{'-':>9}")
        lines.append(f"{line}  {row['status']:<10} {row['note']}")
    return "\n".join(lines)


def format_report(data: Mapping) -> str:
    """What a figure command prints: title, table, verdicts, files written."""
    lines = [plain(data["title"]), format_rows(data["scenarios"], data["run"]["swept"])]
    lines += [f"wrote {path}" for path in data.get("files", [])]
    lines += verdict_lines(data["figure"], data["claims"])
    return "\n".join(lines)


_TEX = (
    ("$", ""),
    (r"\cdot", " "),
    (r"\mathrm", ""),
    (r"\lambda", "lambda"),
    (r"\mu", "mu"),
    (r"\sigma", "sigma"),
    (r"\theta", "theta"),
    ("{", ""),
    ("}", ""),
)


def plain(text: str) -> str:
    """Mathtext of a figure title as plain text for the terminal."""
    for tex, text_ in _TEX:
        text = text.replace(tex, text_)
    return text
