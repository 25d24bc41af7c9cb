"""The result of an identification: estimates, intervals, correlations, fits and warnings
in one immutable object (``Identification``) that a command only writes out."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .._batch.plant import simulate_plant
from .._batch.scenarios import Batch
from .._io.params_files import config_to_dict, params_to_dict
from .._loop.config import Config
from .._loop.simulate import simulate
from .._plant.params import Params
from .arm import draw
from .free import FreeParameter, values_of, with_values
from .measurement import CHANNELS, noise_guess, run_weights
from .models import Experiment, fitting_config
from .synthetic import with_horizon

Z95 = 1.959963984540054  # the 97.5 % quantile of the standard normal
CORRELATION_LIMIT = 0.95


class IdentifyInterrupted(KeyboardInterrupt):
    """Ctrl-C during :func:`flexjax.identify`; ``result`` holds the best point so far (its
    intervals are not computed)."""

    def __init__(self, result: Identification):
        super().__init__("identification interrupted")
        self.result = result


@dataclasses.dataclass(frozen=True)
class Estimate:
    """One fitted parameter: estimate, standard error (inf: not identifiable), 95 % interval
    (on z: log x for positive parameters, so the interval of x is asymmetric), start."""

    name: str
    estimate: float
    std_error: float
    ci95: tuple[float, float]
    start: float
    unit: str

    @property
    def identifiable(self) -> bool:
        return math.isfinite(self.std_error)


@dataclasses.dataclass(frozen=True)
class TraceFit:
    """How the model explains one trace, per channel: the fit in %, 100 (1 - |y - y_hat| /
    |y - mean y|) as nlgreyest reports it; the residual RMS (theta_l: each run of equal
    encoder readings counted once, as the fit weighs it); the noise level it was weighed by
    (for a validation trace: the level read off its data)."""

    name: str
    kind: str
    fit_percent: dict
    residual_rms: dict
    noise: dict


@dataclasses.dataclass(frozen=True)
class Identification:
    """What :func:`flexjax.identify` returns."""

    params: Params  # the start with the estimates in place
    config: Config
    free: tuple[FreeParameter, ...]
    z: np.ndarray  # fit coordinates of the estimate
    covariance: np.ndarray  # of z (n, n); inf rows / columns where not identifiable
    estimates: tuple[Estimate, ...]
    correlation: np.ndarray  # (n, n); NaN where not identifiable
    traces: tuple[TraceFit, ...]
    validation: tuple[TraceFit, ...]
    warnings: tuple[str, ...]
    cost: float
    stats: dict  # iterations, simulations, jacobians, wall_s, stages
    interrupted: bool = False
    models: tuple = ()  # the model's channels, friction mode and t of each trace, then each
    # validation trace, at the estimate (what the figures draw)

    def estimate(self, name: str) -> Estimate:
        for e in self.estimates:
            if e.name == name:
                return e
        raise ValueError(f"{name!r} was not fitted; allowed: {[e.name for e in self.estimates]}")

    def model(self, experiment: Experiment) -> dict:
        """The identified model's channels of ``experiment`` (and its friction mode, t)."""
        return simulate_trace(self.params, experiment, fitting_config(self.config))

    def to_dict(self) -> dict:
        """identify.json: parameters, correlation, warnings, traces, validation, statistics."""
        names = [e.name for e in self.estimates]
        return {
            "parameters": {
                e.name: {
                    "estimate": e.estimate,
                    "std_error": e.std_error,
                    "ci95": list(e.ci95),
                    "start": e.start,
                    "unit": e.unit,
                    "identifiable": e.identifiable,
                }
                for e in self.estimates
            },  # fmt: skip
            "correlation": {"names": names, "matrix": self.correlation.tolist()},
            "covariance_z": {
                "names": names,
                "scale": ["log" if p.log else f"linear/{p.scale:g}" for p in self.free],
                "z": self.z.tolist(),
                "matrix": self.covariance.tolist(),
            },
            "warnings": list(self.warnings),
            "traces": [dataclasses.asdict(t) for t in self.traces],
            "validation": [dataclasses.asdict(t) for t in self.validation],
            "cost": self.cost,
            "interrupted": self.interrupted,
            **self.stats,
        }

    def params_file(self) -> dict:
        """identified.json: a params file every command's --params reads."""
        return {"params": params_to_dict(self.params), "config": config_to_dict(self.config)}

    def sample(self, n: int, seed: int = 0) -> Batch:
        """``n`` scenarios drawn from the estimate and its covariance (Gaussian in z, so a
        positive parameter stays positive), the other parameters as identified: a batch
        for robust tuning (``flexjax tune --mode robust --identified``)."""
        return draw(self.params, self.free, self.z, self.covariance, n, seed)


def simulate_trace(params: Params, experiment: Experiment, config: Config | None = None) -> dict:
    """What the model ``params`` gives for an experiment's trace: its channels (theta_l,
    gamma_l and, closed loop, u), its friction mode and t, as NumPy arrays; a closed-loop
    trace runs the whole loop of ``config`` (default ``Config()``), an open-loop one replays
    its u into the plant."""
    config = Config() if config is None else config
    kind, trace = experiment
    cfg = with_horizon(config, trace.horizon)
    if kind == "closed":
        s = simulate(params, cfg).series
        out = dict(theta_l=s.theta_l, gamma_l=s.Gamma_l, u=s.u, friction=s.friction)
    else:
        s = simulate_plant(params, trace.u, cfg, theta_l0=float(trace.theta_l[0])).series
        out = dict(theta_l=s.theta_l, gamma_l=s.Gamma_l, friction=s.friction)
    return {k: np.asarray(v) for k, v in out.items()} | {"t": trace.t}


def fit_percent(y, y_hat) -> float:
    """100 (1 - |y - y_hat| / |y - mean y|)."""
    y, y_hat = np.asarray(y, float), np.asarray(y_hat, float)
    spread = np.linalg.norm(y - y.mean())
    return float(100.0 * (1.0 - np.linalg.norm(y - y_hat) / spread)) if spread > 0 else math.nan


def trace_fit(experiment: Experiment, model: dict, noise: dict) -> TraceFit:
    kind, trace = experiment
    percent, rms = {}, {}
    for channel in CHANNELS[kind]:
        y = getattr(trace, channel)
        w = run_weights(y) if channel == "theta_l" else np.ones_like(y)
        percent[channel] = fit_percent(y, model[channel])
        rms[channel] = float(np.sqrt((w * (y - model[channel]) ** 2).sum() / w.sum()))
    return TraceFit(trace.name, kind, percent, rms, noise)


def covariance_of(J: np.ndarray, n: int) -> np.ndarray:
    """(J^T J)^-1 on the identifiable subspace; inf for a parameter with a zero column or a
    share in a null direction (eigenvalue below 1e-12 of the largest)."""
    H = J.T @ J
    dead = np.abs(J).sum(0) == 0
    cov = np.full((n, n), np.inf)
    live = np.flatnonzero(~dead)
    if live.size == 0:
        return cov
    values, vectors = np.linalg.eigh(H[np.ix_(live, live)])
    keep = values > 1e-12 * values.max()
    sub = (vectors[:, keep] / values[keep]) @ vectors[:, keep].T
    null = np.abs(vectors[:, ~keep]).max(1) > 1e-6 if (~keep).any() else np.zeros(live.size, bool)
    for a, i in enumerate(live):
        for b, j in enumerate(live):
            if not (null[a] or null[b]):
                cov[i, j] = sub[a, b]
    return cov


def build_result(*, fit, params: Params, config: Config, final, validate, wall_s: float):
    """The :class:`Identification` of a finished (or, ``final`` None, interrupted) fit."""
    free, z = fit.free, fit.z
    n = len(free)
    values = values_of(free, z)
    identified = with_values(params, free, [float(v) for v in values])
    if final is not None:
        cov = covariance_of(final.J, n)
    else:
        cov = np.full((n, n), np.nan)
    se_z = np.sqrt(np.diag(cov))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(se_z, se_z)
    corr[~np.isfinite(corr)] = np.nan
    estimates = []
    for i, p in enumerate(free):
        s = se_z[i]
        if p.log:
            ci = (math.exp(z[i] - Z95 * s), math.exp(z[i] + Z95 * s)) if math.isfinite(s) else (
                0.0, math.inf)  # fmt: skip
            se = values[i] * s
        else:
            ci = (values[i] - Z95 * s * p.scale, values[i] + Z95 * s * p.scale)
            se = s * p.scale
        estimates.append(Estimate(p.name, float(values[i]), float(se), (float(ci[0]),
                                  float(ci[1])), p.start, p.unit))  # fmt: skip
    fits, checked, models = [], [], []
    for log in list(fit.logs) + list(validate):  # the fit's own programs, compiled already
        out, _, friction, _ = log.run(z, fit.base)
        model = dict(zip(log.channels, out)) | {"friction": friction, "t": log.trace.t}
        models.append(model)
        experiment = Experiment(log.kind, log.trace)
        if log in fit.logs:
            fits.append(
                trace_fit(experiment, model, dict(zip(log.channels, map(float, log.sigma))))
            )
        else:
            guess = {c: noise_guess(c, getattr(log.trace, c)) for c in log.channels}
            checked.append(trace_fit(experiment, model, guess))
    warnings = _warnings(estimates, corr, fit.logs, fits) if final is not None else [
        "interrupted: the estimate is the best point so far, without intervals"]  # fmt: skip
    if final is not None and final.reason == "iterations":
        warnings.append("the last descent stopped at its iteration limit, not at a minimum")
    stats = dict(
        iterations=fit.iterations, simulations=fit.simulations, jacobians=fit.jacobians,
        wall_s=wall_s, stages=fit.stages,
    )  # fmt: skip
    cost = float(final.cost) if final is not None else math.nan
    return Identification(identified, config, free, np.asarray(z, float), cov, tuple(estimates),
                          corr, tuple(fits), tuple(checked), tuple(warnings), cost, stats,
                          interrupted=final is None, models=tuple(models))  # fmt: skip


def _warnings(estimates, corr, logs, fits) -> list[str]:
    out = []
    for e in estimates:
        if not e.identifiable:
            out.append(
                f"{e.name} is not identifiable from these traces: they carry no information "
                "on it (unbounded interval); fix it at its start, or log a trace that "
                "excites it"
            )
        elif e.ci95[1] - e.ci95[0] > abs(e.estimate):
            out.append(
                f"{e.name}: its 95 % interval [{e.ci95[0]:.4g}, {e.ci95[1]:.4g}] is wider "
                f"than its value {e.estimate:.4g}: poorly identified"
            )
    names = [e.name for e in estimates]
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            if np.isfinite(corr[i, j]) and abs(corr[i, j]) > CORRELATION_LIMIT:
                out.append(
                    f"{names[i]} and {names[j]} are correlated at {corr[i, j]:+.3f}: these "
                    "traces hardly tell them apart"
                )
    for log, fitted in zip(logs, fits):
        for channel, guess in zip(log.channels, log.guess):
            ratio = fitted.residual_rms[channel] / guess
            if ratio > 10.0:
                out.append(
                    f"{log.trace.name}: the {channel} residual (RMS "
                    f"{fitted.residual_rms[channel]:.3g}) is {ratio:.0f}x its noise level "
                    f"read off the data ({guess:.3g}): the model does not explain this trace"
                    + (
                        " (do the params hold the controller that logged it?)"
                        if log.kind == "closed"
                        else ""
                    )  # fmt: skip
                )
    return out
