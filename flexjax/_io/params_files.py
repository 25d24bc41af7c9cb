"""Parameters and configuration to and from plain dicts / JSON files, strictly checked."""

from __future__ import annotations

import dataclasses
import json

import numpy as np

from .._control.schedule import Schedule, tile_knots
from .._loop.config import Config, plain_scalar
from .._plant.params import Params, preset

_GROUPS = ("plant", "nominal", "environment", "impedance", "gains", "band")


def params_to_dict(params: Params) -> dict:
    """``{"plant": {"J": ..., ...}, "nominal": {...}, ...}`` with Python floats (or lists)."""

    def plain(x):
        arr = np.asarray(x)
        return float(arr) if arr.ndim == 0 else arr.astype(float).tolist()

    out = {
        g: {f: plain(getattr(getattr(params, g), f)) for f in type(getattr(params, g)).field_names}
        for g in _GROUPS
    }
    gains = params.gains
    if isinstance(gains, Schedule):
        times = None if gains.times is None else list(gains.times)
        out["gains"] = {"schedule": {"by": gains.by, "times": times}, **out["gains"]}
    return out


def _schedule_from_dict(fields: dict, base) -> Schedule:
    """``{"schedule": {"by": "time", "times": [...]}, "S_p": [knots], ...}``; gains not
    given come from ``base`` (constant at every knot, or the base schedule's knots)."""
    spec = fields["schedule"]
    if not isinstance(spec, dict) or set(spec) - {"by", "times"}:
        raise ValueError(
            f"params['gains']['schedule'] = {spec!r}; allowed: an object with 'by' "
            "('time' or 'contact') and 'times' (a list of knot times in s, for 'time')"
        )
    by, times = spec.get("by", "time"), spec.get("times")
    knots = {k: v for k, v in fields.items() if k != "schedule"}
    for name, value in knots.items():
        if not isinstance(value, list):
            raise ValueError(
                f"params['gains'][{name!r}] = {value!r}; allowed: a list of knot values (or a "
                "list of such lists, a batch) in a scheduled 'gains' group"
            )
    n = 2 if by == "contact" else len(times) if isinstance(times, list) else None
    if n is None:
        raise ValueError(f"params['gains']['schedule']['times'] = {times!r}; allowed: a list")
    for name in Schedule.field_names:
        if name not in knots:
            if isinstance(base, Schedule) and base.n_knots == n:
                knots[name] = getattr(base, name)
            else:
                knots[name] = tile_knots(getattr(base, name), n)
    return Schedule(by=by, times=times, **knots)


def params_from_dict(data: dict, base: Params | None = None) -> Params:
    """Params from a (partial) dict; missing values come from ``base`` (the paper preset).

    Unknown groups or fields and non-numeric values raise ``ValueError`` naming them.
    """
    base = preset("paper") if base is None else base
    if not isinstance(base, Params):
        raise TypeError(f"params_from_dict: base = {base!r}; allowed: a flexjax.Params (e.g. "
                        "flexjax.preset('paper')) or None")  # fmt: skip
    if not isinstance(data, dict):
        raise ValueError(f"params must be a JSON object (dict), got {type(data).__name__}")
    unknown = set(data) - set(_GROUPS)
    if unknown:
        raise ValueError(f"unknown parameter group(s) {sorted(unknown)}; allowed: {list(_GROUPS)}")
    changes = {}
    for group, fields in data.items():
        current = getattr(base, group)
        if not isinstance(fields, dict):
            raise ValueError(f"params[{group!r}] must be an object of fields, got {fields!r}")
        if group == "gains" and "schedule" in fields:
            unknown_knots = set(fields) - {"schedule", *Schedule.field_names}
            if unknown_knots:
                raise ValueError(
                    f"unknown field(s) {sorted(unknown_knots)} in params['gains']; allowed: "
                    f"{['schedule', *Schedule.field_names]}"
                )
            changes[group] = _schedule_from_dict(fields, current)
            continue
        bad = set(fields) - set(type(current).field_names)
        if bad:
            raise ValueError(
                f"unknown field(s) {sorted(bad)} in params[{group!r}]; "
                f"allowed: {list(type(current).field_names)}"
            )
        for name, value in fields.items():
            number = isinstance(value, (int, float, np.integer, np.floating, list))
            if isinstance(value, (bool, np.bool_)) or not number:
                raise ValueError(
                    f"params[{group!r}][{name!r}] = {value!r} has type {type(value).__name__}; "
                    "allowed: a number (or a list of numbers for a batch)"
                )
        # a list becomes a 1-D batch, element by element checked (flexjax.Plant etc.)
        changes[group] = current.replace(**fields)
    return base.replace(**changes)


def config_to_dict(config: Config) -> dict:
    """A Config as a plain dict (the inverse of :func:`config_from_dict`)."""
    return dataclasses.asdict(config)


def config_from_dict(data: dict) -> Config:
    """Config from a dict; unknown keys and wrong types raise ``ValueError`` naming them."""
    if not isinstance(data, dict):
        raise ValueError(f"config must be a JSON object (dict), got {type(data).__name__}")
    fields = {f.name: f for f in dataclasses.fields(Config)}
    unknown = set(data) - set(fields)
    if unknown:
        raise ValueError(f"unknown Config key(s) {sorted(unknown)}; allowed: {sorted(fields)}")
    defaults = Config()
    data = {key: plain_scalar(value) for key, value in data.items()}  # NumPy scalars as Python's
    for key, value in data.items():
        default = getattr(defaults, key)
        kind = type(default) if default is not None else int
        ok = isinstance(value, kind) and not (kind is not bool and isinstance(value, bool))
        if kind is float and isinstance(value, int) and not isinstance(value, bool):
            ok = True
        if key == "history_length" and value is None:
            ok = True
        if not ok:
            raise ValueError(
                f"Config.{key} = {value!r} has type {type(value).__name__}; "
                f"allowed: {kind.__name__}{' or null' if key == 'history_length' else ''}"
            )
    return Config(**data)


def load_json(path: str) -> tuple[Params, Config]:
    """Read ``{"params": {...}, "config": {...}}`` (both optional) from a JSON file.

    Every failure (unreadable file, not UTF-8, not JSON, a bad value) is a ``ValueError``
    whose message starts with ``path``.
    """
    try:
        with open(path, encoding="utf-8") as f:
            data = json.load(f)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON ({exc})") from exc
    except RecursionError:
        raise ValueError(
            f"{path}: nested too deeply to read; allowed: a params file ({{'params': ..., "
            "'config': ...}, a few levels deep)"
        ) from None
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not UTF-8 text ({exc}); allowed: a JSON file") from exc
    except OSError as exc:
        reason = exc.strerror or exc
        raise ValueError(f"{path}: cannot be read ({reason}); allowed: a JSON file") from exc
    if not isinstance(data, dict):
        raise ValueError(f"{path}: the top level must be an object with 'params' and/or 'config'")
    unknown = set(data) - {"params", "config"}
    if unknown:
        raise ValueError(f"{path}: unknown key(s) {sorted(unknown)}; allowed: ['config', 'params']")
    try:
        return params_from_dict(data.get("params", {})), config_from_dict(data.get("config", {}))
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from exc
    except RecursionError:
        raise ValueError(f"{path}: a value nested too deeply; allowed: numbers and lists "
                         "of numbers") from None  # fmt: skip
