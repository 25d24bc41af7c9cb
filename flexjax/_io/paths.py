"""Path checks: output files, output folders, checkpoints and input files, validated before
any computation starts, by the library and the command line alike.

Each check raises a ``ValueError`` naming ``what`` (an option such as ``--json``, or an
argument such as ``checkpoint``), the path, what is wrong and what is allowed. Nothing is
created or written by a check.

Missing folders: an output file's parent folder and an output folder may be missing; they
are created when the output is written (as ``flexjax.atomic_path`` does: a fresh clone has
no ``results/``), so the check only requires that the nearest existing ancestor is a
writable folder and that no ancestor is a file. ``--json no/such/dir/x.json`` therefore
works as before, creating ``no/such/dir``; a path whose folder cannot be created or written
(``--json f/x.json`` with ``f`` a file, a read-only folder) and a folder where a file is
wanted fail here, before the run, not after it.
"""

from __future__ import annotations

import os
import zipfile
from pathlib import Path

import numpy as np


def _existing_ancestor(path: Path, *, what: str) -> Path:
    """The nearest existing ancestor of ``path``; ``ValueError`` if it is not a writable
    folder."""
    parent = next(p for p in path.parents if os.path.lexists(p) or p == p.parent)
    if not parent.is_dir():
        raise ValueError(
            f"{what} {path}: {parent} is not a folder; allowed: a path whose folders are "
            "folders (or do not exist yet)"
        )
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ValueError(
            f"{what} {path}: folder {parent} is not writable; allowed: a path in a writable folder"
        )
    return parent


def check_output_file(path: str | os.PathLike, *, what: str) -> Path:
    """``path`` as a ``Path`` if a file can be written there; else ``ValueError``.

    Allowed: a new file, or an existing writable file, whose folder exists or can be created
    (missing folders are created when the file is written). Refused: a folder, a path below a
    file, a path in a folder that is not writable.
    """
    path = Path(path)
    if str(path) == "" or path.is_dir():
        raise ValueError(f"{what} {str(path) or repr('')}: is a folder; allowed: a file path")
    if os.path.lexists(path):
        if not path.is_file():
            raise ValueError(f"{what} {path}: is not a regular file; allowed: a file path")
        if not os.access(path, os.W_OK):
            raise ValueError(f"{what} {path}: is not writable; allowed: a writable file")
    _existing_ancestor(path, what=what)
    return path


def check_output_dir(path: str | os.PathLike, *, what: str) -> Path:
    """``path`` as a ``Path`` if files can be written into it; else ``ValueError``.

    Allowed: an existing writable folder, or a missing one whose nearest existing ancestor is
    a writable folder (it is created when the first output is written). Refused: a file, a
    path below a file, a folder that is not writable.
    """
    path = Path(path)
    if path.is_dir():
        if not os.access(path, os.W_OK | os.X_OK):
            raise ValueError(f"{what} {path}: folder is not writable; allowed: a writable folder")
        return path
    if os.path.lexists(path):
        raise ValueError(f"{what} {path}: is a file, not a folder; allowed: a folder path")
    _existing_ancestor(path, what=what)
    return path


def check_input_file(path: str | os.PathLike, *, what: str) -> Path:
    """``path`` as a ``Path`` if it is an existing readable file; else ``ValueError``."""
    path = Path(path)
    if not os.path.exists(path):
        raise ValueError(f"{what} {path}: no such file; allowed: an existing file")
    if not path.is_file():
        raise ValueError(f"{what} {path}: is not a regular file; allowed: a file")
    if not os.access(path, os.R_OK):
        raise ValueError(f"{what} {path}: is not readable; allowed: a readable file")
    return path


def check_checkpoint(path: str | os.PathLike, *, what: str) -> Path:
    """``path`` as a ``Path`` if it can serve as a checkpoint: an existing readable and
    writable file, or a new file that can be written (see :func:`check_output_file`)."""
    path = check_output_file(path, what=what)
    if path.exists():
        check_input_file(path, what=what)
    return path


def load_npz(path: str | os.PathLike, *, what: str, fix: str) -> dict[str, np.ndarray]:
    """Every array of the NPZ file ``path`` (no pickles), read at once (checkpoints).

    A file that is not a readable NPZ archive (truncated, foreign, another format) raises a
    ``ValueError`` naming ``what``, the path, the reason and ``fix`` (what to do, such as
    "pass --fresh to start over").
    """
    try:
        data = np.load(Path(path), allow_pickle=False)
        if not isinstance(data, np.lib.npyio.NpzFile):
            raise ValueError("a single .npy array, not an NPZ archive")
        with data:
            return {name: data[name] for name in data.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as exc:
        reason = " ".join(str(exc).split()) or type(exc).__name__
        if "pickle" in reason:  # NumPy's guess for bytes it does not recognise
            reason = "not an NPZ archive"
        raise ValueError(f"{what} {path}: not a readable NPZ file ({reason}); {fix}") from None
