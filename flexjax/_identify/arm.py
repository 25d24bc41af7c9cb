"""An identified arm read back from what ``flexjax identify`` wrote (identified.json and
identify.json in one folder): its params and config, and scenarios drawn from its estimate
and covariance, for robust tuning (``flexjax tune --mode robust --identified DIR``)."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np

from .._base.pytree import is_integer
from .._batch.scenarios import Batch, set_values
from .._io.params_files import load_json
from .._loop.config import Config
from .._plant.params import Params
from .free import FreeParameter, free_parameters, values_of, with_values


@dataclasses.dataclass(frozen=True)
class IdentifiedArm:
    """The estimate (``params``, ``config``) and the Gaussian of its fit coordinates z."""

    params: Params
    config: Config
    free: tuple[FreeParameter, ...]
    z: np.ndarray
    covariance: np.ndarray

    def sample(self, n: int, seed: int = 0) -> Batch:
        """``n`` scenarios drawn from N(z, covariance) (log scale for positive parameters),
        clipped to the validity ranges; the rest as identified."""
        return draw(self.params, self.free, self.z, self.covariance, n, seed)


def draw(params: Params, free, z, covariance, n: int, seed: int) -> Batch:
    if not is_integer(n) or n < 1:
        raise ValueError(f"n = {n!r} scenarios; allowed: an integer >= 1")
    if not is_integer(seed) or seed < 0:
        raise ValueError(f"seed = {seed!r}; allowed: an integer >= 0")
    cov = np.asarray(covariance, float)
    bad = [p.name for i, p in enumerate(free) if not math.isfinite(cov[i, i])]
    if bad or not np.all(np.isfinite(cov)):
        raise ValueError(
            f"{bad[0] if bad else 'the covariance'} is not identifiable (unbounded "
            "interval): no distribution to draw from; allowed: an identification whose "
            "every parameter is identifiable (leave the others out of free)"
        )
    rng = np.random.default_rng(int(seed))
    draws = rng.multivariate_normal(z, 0.5 * (cov + cov.T), size=int(n), method="eigh")
    table = {}
    for i, p in enumerate(free):
        values = np.exp(draws[:, i]) if p.log else draws[:, i] * p.scale
        table[p.name] = np.clip(values, p.low, p.high)
    return Batch(set_values(params, table), table)


def load_identified(path: str | Path) -> IdentifiedArm:
    """The arm of a ``flexjax identify`` folder (or its identify.json): ``ValueError`` naming
    the file and field of anything missing or malformed."""
    path = Path(path)
    folder = path if path.is_dir() else path.parent
    record_path, params_path = folder / "identify.json", folder / "identified.json"
    for p in (record_path, params_path):
        if not p.is_file():
            raise ValueError(f"{p}: not found; allowed: a folder that flexjax identify wrote")
    params, config = load_json(params_path)
    try:
        record = json.loads(record_path.read_text(encoding="utf-8"))
        cov = record["covariance_z"]
        names = list(cov["names"])
        z = np.asarray(cov["z"], float)
        matrix = np.asarray([[math.inf if v is None else v for v in row] for row in cov["matrix"]],
                            float)  # fmt: skip
        starts = [float(record["parameters"][name]["start"]) for name in names]
        interrupted = bool(record.get("interrupted", False))
    except (ValueError, KeyError, TypeError, RecursionError) as exc:
        raise ValueError(f"{record_path}: not an identify.json ({type(exc).__name__}: {exc}); "
                         "allowed: the file flexjax identify wrote") from None  # fmt: skip
    if interrupted:
        raise ValueError(f"{record_path}: an interrupted fit (no intervals); allowed: a "
                         "finished identification")  # fmt: skip
    n = len(names)
    if z.shape != (n,) or matrix.shape != (n, n):
        raise ValueError(f"{record_path}: covariance_z has {z.shape} z and {matrix.shape} "
                         f"matrix for {n} names; allowed: n and (n, n)")  # fmt: skip
    at_start = free_parameters(names, params)
    free = free_parameters(names, with_values(params, at_start, starts))  # the fit's scales
    if not np.allclose(values_of(free, z), [float(_get(params, p)) for p in free], rtol=1e-9):
        raise ValueError(f"{record_path} and {params_path} disagree on the estimate; allowed: "
                         "the two files of one flexjax identify run")  # fmt: skip
    return IdentifiedArm(params, config, free, z, matrix)


def _get(params: Params, p: FreeParameter):
    return getattr(getattr(params, p.group), p.field)
