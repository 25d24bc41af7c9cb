"""Checkpoints: one NPZ file of named arrays plus a JSON record, written atomically.

The file is written to a temporary file in the same folder, flushed and fsync'ed, then moved
onto the target with ``os.replace`` (atomic on POSIX). A reader, a resumed run or a run killed
at any instant (Ctrl-C, SIGKILL) therefore sees either the previous complete checkpoint or the
new complete one, never a partial file. Arrays are stored bit for bit (float64), so a resumed
run continues with identical numbers.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path

import numpy as np

FORMAT = 1


def save_checkpoint(path, arrays: dict, record: dict) -> Path:
    """Write ``arrays`` (name -> array) and ``record`` (JSON-able dict) to ``path`` atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            meta = json.dumps({"format": FORMAT, **record}, allow_nan=True)
            np.savez(
                fh, __record__=np.asarray(meta), **{k: np.asarray(v) for k, v in arrays.items()}
            )
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    return path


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
