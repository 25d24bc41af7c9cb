"""Checkpoints: one NPZ file of named arrays plus a JSON record, written atomically, and the
fingerprint of the run that wrote it.

The file goes through ``flexjax.atomic_path`` (a temporary file beside the target, fsync'ed,
then moved onto it with ``os.replace``). A reader, a resumed run or a run killed at any
instant (Ctrl-C, SIGKILL) therefore sees either the previous complete checkpoint or the new
complete one, never a partial file. Arrays are stored bit for bit (float64), so a resumed run
continues with identical numbers.

A run stores :func:`run_fingerprint` (its objective, start and settings) in the record and
resumes only from a checkpoint with the same one; a corrupt file or another run's raises a
``ValueError`` naming the file and how to start over, never a silent reuse. Writing a
checkpoint removes the temporary files of that checkpoint a killed run left behind.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

import flexjax as fj

FORMAT = 1
RESTART = "to start over, run without resume (flexjax tune: --fresh) or delete the file"

# The objective's own settings (its fields besides space, config and params).
_OBJECTIVE_SETTINGS = (
    "weight", "aggregation", "tau", "alpha", "penalty", "rmsv_cap", "cap_weight", "mode",
)  # fmt: skip

_LATER = ("chatter_weight", "gradient_price")  # a gradient's price changes a run's budget


def save_checkpoint(path, arrays: dict, record: dict) -> Path:
    """Write ``arrays`` (name -> array) and ``record`` (JSON-able dict) to ``path`` atomically."""
    meta = json.dumps({"format": FORMAT, **record}, allow_nan=True)
    with fj.atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, __record__=np.asarray(meta), **{k: np.asarray(v) for k, v in arrays.items()})
    return Path(path)


def load_checkpoint(path) -> tuple[dict, dict]:
    """``(arrays, record)`` from a checkpoint written by :func:`save_checkpoint`.

    A file that is not one (corrupt, truncated, another format) raises ``ValueError``
    naming it.
    """
    arrays = fj.load_npz(path, what="checkpoint", fix=RESTART)
    try:
        record = json.loads(str(arrays.pop("__record__")))
    except (KeyError, ValueError):
        record = None
    if not isinstance(record, dict):
        raise ValueError(f"checkpoint {path}: no valid record, not a tuning checkpoint; {RESTART}")
    if record.get("format") != FORMAT:
        raise ValueError(
            f"checkpoint {path} has format {record.get('format')!r}; allowed: {FORMAT}; {RESTART}"
        )
    return arrays, record


def run_fingerprint(objective, z0, settings) -> str:
    """A hash of everything that determines a run: the objective (space, config, its own
    settings, the scenarios), the start ``z0`` and ``settings`` (a dataclass: ``Settings``
    of :func:`~tuning.optimize`, or the method of :func:`~tuning.search`, named by its
    class)."""
    o = objective
    fields = dataclasses.asdict(settings)
    if getattr(settings, "name", None) is not None:  # a search method: its name is a setting
        fields = {"method": settings.name, **fields}
    return fj.fingerprint(
        dict(
            settings=fields,
            space=o.space.describe(),
            config=o.config,
            objective={
                **{name: getattr(o, name) for name in _OBJECTIVE_SETTINGS},
                # settings added later enter only when set, so older checkpoints stay valid
                **{name: getattr(o, name) for name in _LATER if getattr(o, name)},
            },
            z0=np.asarray(z0, dtype=np.float64),
            params=o.params,
        )
    )


def charged(objective) -> dict:
    """What a run is charged, beside its fingerprint in a checkpoint's record: the gradient's
    price (None: the cost model's) and the chatter weight, so that a resume refused for
    them says which, and a resume whose price cache was lost can charge the checkpoint's."""
    price = objective.gradient_price
    return {
        "gradient_price": None if price is None else int(price),
        "chatter_weight": float(objective.chatter_weight),
    }


def charged_price(path) -> tuple[bool, int | None]:
    """``(found, price)``: the gradient price a checkpoint's run was charged (None: the cost
    model's), found False where the file is absent or records none."""
    if not Path(path).exists():
        return False, None
    _, record = load_checkpoint(path)
    held = record.get("charged")
    if not isinstance(held, dict) or "gradient_price" not in held:
        return False, None
    price = held["gradient_price"]
    return True, price if fj.is_integer(price) else None


def _describe(name: str, value) -> str:
    if name == "gradient_price":
        return "the cost model's price" if value is None else f"a price of {value} simulations"
    return f"chatter weight {value!r}"


def load_run(path, key: str, *, charged: dict | None = None, **expected) -> tuple[dict, dict]:
    """``(arrays, record)`` of the checkpoint at ``path`` if the run of fingerprint ``key``
    wrote it and its record holds the ``expected`` values (e.g. ``budget``); else
    ``ValueError`` naming the file and how to start over (and, with ``charged``, the charged
    setting that differs)."""
    arrays, record = load_checkpoint(path)
    held = record.get("charged")
    if record.get("fingerprint") != key and charged and isinstance(held, dict):
        differ = [k for k, v in charged.items() if k in held and held[k] != v]
        if differ:
            parts = ", ".join(
                f"{_describe(k, held[k])} (this run: {_describe(k, charged[k])})" for k in differ
            )
            raise ValueError(
                f"checkpoint {path} was made with {parts}; allowed: resume with the same "
                "--price and --chatter-weight (a measured price is cached per machine; where "
                "the cache was lost, the resume charges the checkpoint's), " + RESTART
            )
    if record.get("fingerprint") != key:
        raise ValueError(
            f"checkpoint {path} belongs to another run (fingerprint {record.get('fingerprint')}"
            f" != {key}); allowed: resume with the same objective, settings and start; " + RESTART
        )
    for name, value in expected.items():
        if record.get(name) != value:
            raise ValueError(
                f"checkpoint {path} belongs to another run ({name} {record.get(name)!r} != "
                f"{value!r}); {RESTART}"
            )
    return arrays, record


def check_checkpoint(path, objective, z0, settings, *, budget: int | None = None) -> None:
    """Before a resumed run starts: ``ValueError`` unless the checkpoint at ``path`` is
    missing or readable and made by the run of ``objective``, ``z0`` and ``settings`` (see
    :func:`run_fingerprint`) with ``budget`` (a search's; None: not checked)."""
    if Path(path).exists():
        fj.check_checkpoint(path, what="checkpoint")
        expected = {} if budget is None else {"budget": budget}
        key = run_fingerprint(objective, z0, settings)
        load_run(path, key, charged=charged(objective), **expected)


def restore(path, stored: dict, names) -> list:
    """``stored[name]`` for each of ``names`` (of a checkpoint's arrays or record); a
    missing one raises ``ValueError`` naming the checkpoint."""
    missing = [name for name in names if name not in stored]
    if missing:
        raise ValueError(f"checkpoint {path}: {missing} missing; {RESTART}")
    return [stored[name] for name in names]
