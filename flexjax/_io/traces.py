"""Measured traces of the arm: CSV or NPZ files with the columns ``t,u,theta_l,gamma_l``.

Row k holds the measurements at t_k (``theta_l``: the load angle from the motor encoder
after the gear, rad; ``gamma_l``: the coupling torque from the strain gauge, N m) and the
command ``u`` (V) applied over [t_k, t_k+1); ``t`` is uniform at the controller's sample
time and starts at 0. Reading is strict: every malformed file is one ``ValueError`` naming
the file, the row and the column, before any work.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
import os
import zipfile
from pathlib import Path

import numpy as np

from .._base.files import save_npz_atomic, write_text_atomic

COLUMNS = ("t", "u", "theta_l", "gamma_l")
MIN_ROWS = 100
# |t_k - k dt| allowed, as a fraction of dt (a CSV written with 6 significant digits passes)
T_TOLERANCE = 1e-4


@dataclasses.dataclass(frozen=True)
class Trace:
    """One logged experiment: the samples of its four columns (1-D float64 arrays).

    ``name`` says where it came from (its file, or what made it).
    """

    t: np.ndarray  # s, t_k = k dt
    u: np.ndarray  # command, V (clipped by the amplifier at +-v_sat)
    theta_l: np.ndarray  # load angle, rad
    gamma_l: np.ndarray  # coupling torque, N m
    name: str = "trace"

    def __post_init__(self):
        arrays = {c: np.asarray(getattr(self, c), dtype=float) for c in COLUMNS}
        n = len(arrays["t"])
        for column, values in arrays.items():
            if values.ndim != 1 or len(values) != n:
                raise ValueError(
                    f"{self.name}: column {column!r} has shape {values.shape}; allowed: one "
                    f"value per row ({n} rows, as column 't')"
                )
            object.__setattr__(self, column, values)
        check_samples(self.name, arrays, first_row=0)

    @property
    def n(self) -> int:
        """Number of samples (rows)."""
        return len(self.t)

    @property
    def dt(self) -> float:
        """The sample time T, s."""
        return float((self.t[-1] - self.t[0]) / (self.n - 1))

    @property
    def horizon(self) -> float:
        """t of the last sample, (n - 1) T, s."""
        return (self.n - 1) * self.dt


def check_samples(name: str, columns: dict[str, np.ndarray], *, first_row: int) -> None:
    """``ValueError`` naming ``name``, the row (counted from ``first_row``) and the column of
    the first bad value: NaN or inf, fewer than ``MIN_ROWS`` rows, t not starting at 0, not
    increasing or not uniform."""
    n = len(columns["t"])
    if n < MIN_ROWS:
        raise ValueError(
            f"{name}: {n} row(s) of data; allowed: at least {MIN_ROWS} samples (a trace of "
            "the arm at the controller's sample time)"
        )
    for column in COLUMNS:
        bad = np.flatnonzero(~np.isfinite(columns[column]))
        if bad.size:
            row = int(bad[0])
            raise ValueError(
                f"{name}: row {row + first_row}, column {column!r}: "
                f"{columns[column][row]!r}; allowed: a finite number"
            )
    t = columns["t"]
    steps = np.diff(t)
    if t[0] != 0.0:
        raise ValueError(
            f"{name}: row {first_row}, column 't': {t[0]!r}; allowed: 0 (t starts at 0)"
        )
    bad = np.flatnonzero(steps <= 0)
    if bad.size:
        row = int(bad[0]) + 1
        raise ValueError(
            f"{name}: row {row + first_row}, column 't': {t[row]!r} after {t[row - 1]!r}; "
            "allowed: increasing times"
        )
    dt = (t[-1] - t[0]) / (n - 1)
    off = np.abs(t - dt * np.arange(n))
    bad = np.flatnonzero(off > T_TOLERANCE * dt)
    if bad.size:
        row = int(bad[0])
        raise ValueError(
            f"{name}: row {row + first_row}, column 't': {t[row]!r}, where uniform samples "
            f"of T = {dt:.6g} s give {row * dt:.6g}; allowed: t_k = k T"
        )


def _float(text: str, name: str, row: int, column: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ValueError(
            f"{name}: row {row}, column {column!r}: {text!r} is not a number; allowed: a "
            "finite number"
        ) from None
    if not math.isfinite(value):
        raise ValueError(
            f"{name}: row {row}, column {column!r}: {text!r}; allowed: a finite number"
        )
    return value


def _read_csv(path: Path, name: str) -> dict[str, np.ndarray]:
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{name}: not UTF-8 text ({exc}); allowed: a CSV file") from None
    rows = list(csv.reader(io.StringIO(text)))
    if not rows:
        raise ValueError(f"{name}: empty; allowed: a header 't,u,theta_l,gamma_l' and rows")
    header = [h.strip() for h in rows[0]]
    missing = [c for c in COLUMNS if c not in header]
    extra = [h for h in header if h not in COLUMNS]
    if missing or extra or len(header) != len(COLUMNS):
        what = (
            f"missing column(s) {missing}" if missing
            else f"unknown column(s) {extra}" if extra
            else f"a repeated column in {header}"
        )  # fmt: skip
        raise ValueError(
            f"{name}: row 1 (header): {what}; allowed: exactly the columns {','.join(COLUMNS)}"
        )
    values = {c: [] for c in COLUMNS}
    for i, row in enumerate(rows[1:], start=2):
        if not row or all(not cell.strip() for cell in row):
            if i == len(rows):  # a trailing empty line
                continue
            raise ValueError(f"{name}: row {i}: empty; allowed: {len(COLUMNS)} values a row")
        if len(row) != len(COLUMNS):
            raise ValueError(
                f"{name}: row {i}: {len(row)} value(s); allowed: {len(COLUMNS)} "
                f"({','.join(header)})"
            )
        for column, cell in zip(header, row):
            values[column].append(_float(cell.strip(), name, i, column))
    return {c: np.asarray(v, dtype=float) for c, v in values.items()}


def _read_npz(path: Path, name: str) -> dict[str, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as data:
            keys = list(data.files)
            missing = [c for c in COLUMNS if c not in keys]
            extra = [k for k in keys if k not in COLUMNS]
            if missing or extra:
                what = f"missing array(s) {missing}" if missing else f"unknown array(s) {extra}"
                raise ValueError(
                    f"{name}: {what}; allowed: exactly the arrays {', '.join(COLUMNS)}"
                )
            arrays = {c: np.asarray(data[c]) for c in COLUMNS}
    except (zipfile.BadZipFile, EOFError, OSError) as exc:
        if isinstance(exc, FileNotFoundError):
            raise
        raise ValueError(f"{name}: not a readable NPZ file ({exc}); allowed: an .npz") from None
    n = None
    for column, arr in arrays.items():
        if arr.dtype.kind not in "fiu" or arr.ndim != 1:
            raise ValueError(
                f"{name}: column {column!r} has shape {arr.shape} and dtype {arr.dtype}; "
                "allowed: a 1-D array of numbers"
            )
        if n is not None and len(arr) != n:
            raise ValueError(
                f"{name}: column {column!r} has {len(arr)} rows, column 't' {n}; allowed: "
                "one value per row in every column"
            )
        n = len(arr) if n is None else n
    return {c: a.astype(float) for c, a in arrays.items()}


def read_trace(path: str | os.PathLike) -> Trace:
    """A :class:`Trace` from a CSV file (header ``t,u,theta_l,gamma_l``, in any order) or an
    NPZ file (arrays of those names). ``ValueError`` naming the file, row and column of the
    first problem; rows are counted from 1 (the header) in a CSV, from 0 in an NPZ."""
    path = Path(path)
    name = str(path)
    if not path.is_file():
        what = "is a folder" if path.is_dir() else "does not exist"
        raise ValueError(f"{name}: {what}; allowed: a CSV or NPZ trace file")
    try:
        with open(path, "rb") as f:
            magic = f.read(4)
    except OSError as exc:
        raise ValueError(f"{name}: cannot be read ({exc.strerror or exc})") from None
    npz = magic.startswith(b"PK")
    try:
        columns = _read_npz(path, name) if npz else _read_csv(path, name)
    except OSError as exc:
        raise ValueError(f"{name}: cannot be read ({exc.strerror or exc})") from None
    check_samples(name, columns, first_row=0 if npz else 2)
    return Trace(**columns, name=name)


def write_trace(path: str | os.PathLike, trace: Trace) -> Path:
    """Write ``trace`` atomically: CSV (every digit of float64) or, for a ``.npz`` path, NPZ."""
    path = Path(path)
    if path.suffix.lower() == ".npz":
        return save_npz_atomic(path, **{c: getattr(trace, c) for c in COLUMNS})
    data = np.stack([getattr(trace, c) for c in COLUMNS], axis=1)
    lines = [",".join(COLUMNS)] + [",".join(repr(float(x)) for x in row) for row in data]
    return write_text_atomic(path, "\n".join(lines) + "\n")
