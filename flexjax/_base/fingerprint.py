"""One fingerprint: a short hash of everything a saved result depends on.

Checkpoints store it and are reused only by a run whose fingerprint matches, so a result is
never silently taken from a run with other parameters, settings or code.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Mapping

import jax
import numpy as np


def _update(digest, part) -> None:
    if isinstance(part, (str, bytes)):
        digest.update(b"s" + (part.encode() if isinstance(part, str) else part))
    elif isinstance(part, Mapping):
        digest.update(b"{")
        for key in sorted(part, key=str):
            _update(digest, str(key))
            _update(digest, part[key])
        digest.update(b"}")
    elif isinstance(part, (list, tuple)) and not hasattr(part, "_fields"):
        digest.update(b"[")
        for item in part:
            _update(digest, item)
        digest.update(b"]")
    elif part is None or isinstance(part, (bool, int, float, np.generic)) and np.ndim(part) == 0:
        value = part.item() if isinstance(part, np.generic) else part
        digest.update(b"j" + json.dumps(value).encode())
    elif dataclasses.is_dataclass(part) and _is_static(part):
        # a static dataclass (Config): its fields, by name
        _update(digest, {f.name: getattr(part, f.name) for f in dataclasses.fields(part)})
    elif isinstance(part, (np.ndarray, jax.Array)):
        arr = np.asarray(part)
        digest.update(b"a" + repr((arr.dtype.str, arr.shape)).encode())
        digest.update(np.ascontiguousarray(arr).tobytes())
    else:
        _update_tree(digest, part)


def _is_static(obj) -> bool:
    """Not a pytree node: JAX sees it as one leaf, itself."""
    leaves = jax.tree_util.tree_leaves(obj)
    return len(leaves) == 1 and leaves[0] is obj


def _update_tree(digest, tree) -> None:
    if _is_static(tree):
        digest.update(b"r" + repr(tree).encode())  # not a pytree: its repr
        return
    leaves, treedef = jax.tree_util.tree_flatten_with_path(tree)
    digest.update(b"t" + str(treedef).encode())
    for path, leaf in leaves:
        digest.update(jax.tree_util.keystr(path).encode())
        _update(digest, leaf if isinstance(leaf, str) else np.asarray(leaf, dtype=np.float64))


def fingerprint(*parts, length: int = 16) -> str:
    """A hex digest of ``parts``: strings, numbers, arrays, dicts, lists, pytrees (Params)
    and static dataclasses (Config), hashed by value (arrays bit for bit)."""
    digest = hashlib.sha256()
    for part in parts:
        _update(digest, part)
    return digest.hexdigest()[:length]
