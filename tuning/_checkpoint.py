"""Checkpoints: one NPZ file of named arrays plus a JSON record, written atomically.

The file goes through ``flexjax.atomic_path`` (a temporary file beside the target, fsync'ed,
then moved onto it with ``os.replace``). A reader, a resumed run or a run killed at any
instant (Ctrl-C, SIGKILL) therefore sees either the previous complete checkpoint or the new
complete one, never a partial file. Arrays are stored bit for bit (float64), so a resumed run
continues with identical numbers.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

import flexjax as fj

FORMAT = 1


def save_checkpoint(path, arrays: dict, record: dict) -> Path:
    """Write ``arrays`` (name -> array) and ``record`` (JSON-able dict) to ``path`` atomically."""
    meta = json.dumps({"format": FORMAT, **record}, allow_nan=True)
    with fj.atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, __record__=np.asarray(meta), **{k: np.asarray(v) for k, v in arrays.items()})
    return Path(path)


def load_checkpoint(path) -> tuple[dict, dict]:
    """``(arrays, record)`` from a checkpoint written by :func:`save_checkpoint`."""
    with np.load(Path(path), allow_pickle=False) as data:
        record = json.loads(str(data["__record__"]))
        arrays = {k: data[k] for k in data.files if k != "__record__"}
    if record.get("format") != FORMAT:
        raise ValueError(
            f"checkpoint {path} has format {record.get('format')!r}; allowed: {FORMAT}"
        )
    return arrays, record
