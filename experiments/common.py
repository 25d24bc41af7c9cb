"""Helpers shared by the experiment commands: x64, the paper's values, the surfaces' names,
parameter overrides, one run and its record and metrics as plain dicts, the cleanup after a
killed run."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import jax
import numpy as np

import flexjax as fj

from .options import make_config

RESULTS_DIR = Path("results")
"""Default output folder (relative to the working directory; git-ignored)."""

SURFACES = tuple(fj.SURFACES)

# Table III of the paper (section 6.1.1): e_p in deg, e_f in N, RMSE = e_p + e_f, RMSV in V.
PAPER_TABLE3: dict[str, dict[str, float]] = {
    "pd": {"e_p_deg": 0.2641, "e_f_N": 0.2388, "rmse": 0.5029, "rmsv_V": 2.0839},
    "pd_mu": {"e_p_deg": 0.2673, "e_f_N": 0.1968, "rmse": 0.4640, "rmsv_V": 2.0799},
    "pid": {"e_p_deg": 0.2849, "e_f_N": 0.5166, "rmse": 0.8014, "rmsv_V": 2.0436},
    "pi_lambda_d_mu": {"e_p_deg": 0.2849, "e_f_N": 0.3056, "rmse": 0.5905, "rmsv_V": 2.0568},
}


def surface_text(name: str) -> str:
    """A surface's name in plain text (terminal): its registered label, else ``name``."""
    try:
        return fj.get_surface(name).label
    except ValueError:
        return name


def surface_tex(name: str) -> str:
    """A surface's name in mathtext (figures): its registered ``tex``, else ``name``."""
    try:
        return fj.get_surface(name).tex
    except ValueError:
        return name


# The built-in surfaces' names in plain text and in mathtext.
SURFACE_TEXT = {name: surface_text(name) for name in SURFACES}
SURFACE_TEX = {name: surface_tex(name) for name in SURFACES}

# One run's metrics (flexjax simulate): every Metrics field, ``status`` as its name; the
# experiments' rows leave out the saturated-sample count.
RUN_METRIC_KEYS = tuple(fj.Metrics._fields)
METRIC_KEYS = tuple(key for key in RUN_METRIC_KEYS if key != "n_saturated")

# Command-line / override name -> (Params group, field names it sets). The plant entries
# change the TRUE plant only: the controller's nominal model keeps the preset (SPEC).
PARAMETERS: dict[str, tuple[str, tuple[str, ...]]] = {
    "k_e": ("environment", ("k_e",)),
    "v_e": ("environment", ("v_e",)),
    "m": ("plant", ("m",)),
    "v": ("plant", ("v",)),
    "gamma_c": ("plant", ("gamma_c",)),
    "F_d": ("impedance", ("F_d",)),
    "k_e_star": ("impedance", ("k_e_star",)),
    "S_p": ("gains", ("S_p",)),
    "S_i": ("gains", ("S_i",)),
    "S_d": ("gains", ("S_d",)),
    "mu": ("gains", ("mu",)),
    "lam": ("gains", ("lam",)),
    "k_s": ("gains", ("k_s",)),
    "k_st": ("gains", ("k_st",)),
    "L": ("gains", ("L_free", "L_contact")),
    "phi": ("gains", ("phi",)),
}


def enable_x64() -> None:
    """Turn on 64-bit JAX (needed by Config(dtype="float64"), the default)."""
    jax.config.update("jax_enable_x64", True)


def metrics_dict(metrics: fj.Metrics, keys=METRIC_KEYS) -> dict:
    """One run's metrics as Python floats, ``status`` as its name ("ok", ...)."""
    out = {}
    for key in keys:
        value = getattr(metrics, key)
        if key == "status":
            out[key] = fj.status_name(value)
        elif key == "n_saturated":
            out[key] = int(value)
        else:
            out[key] = float(value)
    return out


def apply_overrides(params: fj.Params, overrides: Mapping[str, float]) -> fj.Params:
    """``params`` with the named values of :data:`PARAMETERS` changed (validated by flexjax).

    ``None`` values are ignored; an unknown name raises ``ValueError``.
    """
    groups: dict[str, dict[str, float]] = {}
    for name, value in overrides.items():
        if value is None:
            continue
        if name not in PARAMETERS:
            raise ValueError(f"unknown parameter {name!r}; allowed: {sorted(PARAMETERS)}")
        group, fields = PARAMETERS[name]
        for field in fields:
            groups.setdefault(group, {})[field] = value
    changes = {g: getattr(params, g).replace(**values) for g, values in groups.items()}
    return params.replace(**changes) if changes else params


def series_numpy(series: fj.Series) -> dict[str, np.ndarray]:
    """A Series as a dict of float64 NumPy arrays."""
    return {k: np.asarray(v, dtype=np.float64) for k, v in series._asdict().items()}


def scenario(params: fj.Params | None, dtype: str) -> fj.Params:
    """``params`` (default: the paper preset); a float64 run turns on 64-bit JAX first."""
    if dtype == "float64":
        enable_x64()
    return fj.preset("paper") if params is None else params


def run_single(
    overrides: Mapping[str, float] | None = None,
    *,
    surface: str = "pd_mu",
    dtype: str = "float64",
    series: bool = False,
    params: fj.Params | None = None,
    **options,
) -> tuple[fj.Params, fj.Config, fj.Result]:
    """One simulation of ``params`` (default: the paper preset) with ``overrides`` applied;
    ``options`` are those of :func:`~experiments.options.make_config`.

    Returns the parameters and config actually used, and the flexjax Result.
    """
    params = apply_overrides(scenario(params, dtype), overrides or {})
    config = make_config(surface, dtype=dtype, **options)
    return params, config, fj.simulate(params, config, series=series)


def run_surfaces(
    surfaces: Sequence[str],
    params: fj.Params | None = None,
    *,
    dtype: str = "float64",
    series: bool = False,
    **options,
) -> dict[str, fj.Result]:
    """One simulation of ``params`` (default: the paper preset) per surface, in order;
    ``options`` are those of :func:`~experiments.options.make_config`."""
    params = scenario(params, dtype)
    return {
        surface: fj.simulate(params, make_config(surface, dtype=dtype, **options), series=series)
        for surface in surfaces
    }


def config_record(config: fj.Config) -> dict:
    """The static choices that identify a run in its JSON (the horizon as ``horizon_s``)."""
    fields = fj.config_to_dict(config)
    record = {key: fields[key] for key in ("surface", "observer", "history_length", "dtype")}
    return {**record, "horizon_s": fields["horizon"]}


def run_record(config: fj.Config, overrides: Mapping[str, float]) -> dict:
    """What identifies a run in its JSON: static choices and the changed parameters."""
    return {**config_record(config), "parameters": dict(overrides)}


METRIC_UNITS = {
    "e_p_deg": ("e_p", "deg"),
    "e_f_N": ("e_f", "N"),
    "rmse": ("RMSE", "deg + N"),
    "rmsv_V": ("RMSV", "V"),
    "t_contact_s": ("contact detected at", "s"),
    "f_steady_N": ("steady force", "N"),
    "u_max_V": ("max |u|", "V"),
    "n_saturated": ("saturated samples", ""),
    "status": ("status", ""),
}


def format_run(run: Mapping) -> str:
    """One line describing a run: surface, observer, history, dtype, horizon, params file,
    overrides."""
    history = run.get("history_length")
    parts = [
        surface_text(run["surface"]),
        f"observer {'on' if run.get('observer', True) else 'off'}",
        f"GL history {'full' if history is None else history}",
        str(run.get("dtype", "float64")),
        f"t_f = {run.get('horizon_s', 10.0):g} s",
    ]
    overrides = run.get("parameters") or {}
    if run.get("params_file"):
        parts.append(f"params {run['params_file']}")
    if overrides:
        parts.append(", ".join(f"{k} = {v:g}" for k, v in overrides.items()))
    elif not run.get("params_file"):
        parts.append("paper preset")
    return "; ".join(parts)


def format_metrics(metrics: Mapping) -> str:
    """The metrics of one run, one per line with units."""
    lines = []
    for key, value in metrics.items():
        label, unit = METRIC_UNITS.get(key, (key, ""))
        if isinstance(value, float):
            text = f"{value:.4f}" if math.isfinite(value) else "never"
            unit = unit if math.isfinite(value) else ""
        else:
            text = str(value)
        lines.append(f"  {label:<20} {text:>10} {unit}".rstrip())
    return "\n".join(lines)
