"""Helpers shared by the experiment scripts: x64, atomic output files, the paper's values,
the surfaces' names and colours, parameter overrides and one-run metrics as plain dicts."""

from __future__ import annotations

import contextlib
import json
import math
import os
import tempfile
from collections.abc import Iterator, Mapping
from pathlib import Path

import jax
import numpy as np

import flexjax as fj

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

# Names in plain text (terminal) and mathtext (figures), one colour and line style per
# surface (Okabe-Ito palette, distinguishable in colour-blind vision and in grey print).
SURFACE_TEXT = {"pd": "PD", "pid": "PID", "pd_mu": "PD^mu", "pi_lambda_d_mu": "PI^lambda D^mu"}
SURFACE_TEX = {
    "pd": "PD",
    "pid": "PID",
    "pd_mu": r"PD$^{\mu}$",
    "pi_lambda_d_mu": r"PI$^{\lambda}$D$^{\mu}$",
}
SURFACE_COLOR = {"pd": "#0072B2", "pid": "#E69F00", "pd_mu": "#009E73", "pi_lambda_d_mu": "#CC79A7"}
SURFACE_STYLE = {"pd": "-", "pid": "--", "pd_mu": "-.", "pi_lambda_d_mu": (0, (1.2, 1.2))}

# The metric fields written by the experiments (Metrics minus the saturated-sample count).
METRIC_KEYS = (
    "e_p_deg",
    "e_f_N",
    "rmse",
    "rmsv_V",
    "t_contact_s",
    "f_steady_N",
    "u_max_V",
    "status",
)

# One run (flexjax simulate): the same and the number of saturated samples.
RUN_METRIC_KEYS = (*METRIC_KEYS[:-1], "n_saturated", "status")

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


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success move it onto ``path``.

    A reader never sees a half-written file, and a failed run leaves the old file intact.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the usual permissions
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def _json_ready(value):
    """Plain JSON types; non-finite floats become null (JSON has no NaN)."""
    if isinstance(value, Mapping):
        return {str(k): _json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_ready(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        value = float(value)
        return value if math.isfinite(value) else None
    return value


def write_json(path: str | os.PathLike, data) -> Path:
    """Write ``data`` as indented JSON, atomically (temporary file + ``os.replace``)."""
    text = json.dumps(_json_ready(data), indent=2, allow_nan=False) + "\n"
    with atomic_output(path) as tmp:
        tmp.write_text(text)
    return Path(path)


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


def make_config(
    surface: str = "pd_mu",
    *,
    observer: bool = True,
    history_length: int | None = None,
    dtype: str = "float64",
    horizon: float | None = None,
) -> fj.Config:
    """A Config; with a horizon shorter than the paper's 10 s the metric windows
    (t_c = 3, t_p = 4.5, t_steady = 8 s) are clipped to it."""
    base = fj.Config()
    changes = dict(surface=surface, observer=observer, history_length=history_length, dtype=dtype)
    if horizon is not None:
        changes["horizon"] = horizon
        if isinstance(horizon, (int, float)) and math.isfinite(horizon) and horizon > 0:
            for name in ("t_c", "t_p", "t_steady"):
                changes[name] = min(getattr(base, name), float(horizon))
    return fj.Config(**changes)


def series_numpy(series: fj.Series) -> dict[str, np.ndarray]:
    """A Series as a dict of float64 NumPy arrays."""
    return {k: np.asarray(v, dtype=np.float64) for k, v in series._asdict().items()}


def run_single(
    overrides: Mapping[str, float] | None = None,
    *,
    surface: str = "pd_mu",
    observer: bool = True,
    history_length: int | None = None,
    dtype: str = "float64",
    horizon: float | None = None,
    series: bool = False,
    params: fj.Params | None = None,
) -> tuple[fj.Params, fj.Config, fj.Result]:
    """One simulation of ``params`` (default: the paper preset) with ``overrides`` applied.

    Returns the parameters and config actually used, and the flexjax Result.
    """
    if dtype == "float64":
        enable_x64()
    params = fj.preset("paper") if params is None else params
    params = apply_overrides(params, overrides or {})
    config = make_config(
        surface, observer=observer, history_length=history_length, dtype=dtype, horizon=horizon
    )
    return params, config, fj.simulate(params, config, series=series)


def run_record(config: fj.Config, overrides: Mapping[str, float]) -> dict:
    """What identifies a run in its JSON: static choices and the changed parameters."""
    return {
        "surface": config.surface,
        "observer": config.observer,
        "history_length": config.history_length,
        "dtype": config.dtype,
        "horizon_s": config.horizon,
        "parameters": dict(overrides),
    }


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
    """One line describing a run: surface, observer, history, dtype, horizon, overrides."""
    history = run.get("history_length")
    parts = [
        SURFACE_TEXT.get(run["surface"], run["surface"]),
        f"observer {'on' if run.get('observer', True) else 'off'}",
        f"GL history {'full' if history is None else history}",
        str(run.get("dtype", "float64")),
        f"t_f = {run.get('horizon_s', 10.0):g} s",
    ]
    overrides = run.get("parameters") or {}
    if overrides:
        parts.append(", ".join(f"{k} = {v:g}" for k, v in overrides.items()))
    else:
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
