"""``identify``: the plant and the wall fitted to logged traces by output error.

The cost is sum over traces, channels and samples of w_k ((y_k - y_hat_k) / sigma)^2:
sigma the channel's noise level (given, or the residual RMS of a first fit), w_k = 1 except
on theta_l, where a run of n equal encoder readings counts as one measurement
(``measurement.run_weights``). It is minimised in stages, each by Levenberg-Marquardt on
the exact forward-mode Jacobian (``lm.py``):

1. *plant*: the parameters the open-loop traces inform (their Jacobian columns are not
   zero), on those traces alone, first by multiple shooting -- each trace cut into
   segments of 0.5 s, each segment started from its own state (the load angle read off the
   data, the load rate 0 where the data show the motor stuck and free elsewhere, the
   deflection and the tip rate free, all started from the data), no continuity imposed --
   then by single shooting from the result. Replayed open loop from rest, a free
   arm with wrong parameters drifts, and its lightly damped link rings out of phase within
   a few periods, so single shooting from far away converges to a wrong minimum (from 40-80 %
   away in 1-4 of 8 seeds, where multiple shooting first converges in 8 of 8 to 70 %:
   docs/identification.md); 0.5 s segments keep each residual within about a period of the
   tip, where the cost is nearly quadratic. The segment states are unknowns of this stage
   only: the final fit and its intervals are the single-shooting output error.
2. *search*: each parameter with a search range (by default the wall's k_e and v_e over the
   robustness ranges) is scanned over it on the closed-loop traces (``scan_points`` runs
   in batched calls), the others held; LM descends from the ``starts`` best local minima of
   the scan on the parameters searched so far and keeps the best. The closed loop's cost
   is wavy along v_e (local minima ~10-30 % apart, the true basin a few % wide) and has
   cliffs where the sampled contact detection switches one sample earlier or later: only a
   scan finer than the basin, then a descent, finds the true one.
3. *joint*: every free parameter on every trace.
4. *noise*: each channel's sigma set to its residual RMS (where it was not given; the
   command's floored at ``COMMAND_FLOOR``), then the joint fit again.

The covariance is (J^T J)^-1 at the estimate with the final sigmas (J over every trace);
a parameter whose column is zero, or that lies in a null direction, is not identifiable.
"""

from __future__ import annotations

import math
import sys
import time

import jax
import numpy as np

from .._base.pytree import is_real
from .._io.traces import Trace
from .._loop.config import Config
from .._loop.simulate import check_config
from .._plant.params import Params, preset
from .._plant.zeros import known_zeros
from .free import (
    DEFAULT_FREE,
    FreeParameter,
    bounds,
    check_ranges,
    free_parameters,
    start_z,
    values_of,
)
from .lm import Descent, Step, levenberg_marquardt
from .measurement import CHANNELS, COMMAND_FLOOR, noise_guess, run_weights
from .models import (
    SEGMENT,
    Experiment,
    Warm,
    closed_batch,
    closed_jacobian,
    diverged,
    fitting_config,
    open_jacobian,
    segments_jacobian,
)
from .result import Identification, IdentifyInterrupted, build_result
from .search import SCAN_WIDTH, search
from .synthetic import with_horizon

# The segments' weak prior on z (a factor e for a log parameter): what 0.5 s segments hardly
# inform (the link's damping xi decays over ~5 s) stays near its start; seen to leave for 0
# without it in 2 of 36 seeds (each then lost by the single shooting), none with it.
PRIOR = 1.0
CLOSED_START_LIMIT = 1e-3  # rad: a closed-loop trace starts at rest at 0, as the loop does


def experiments_of(traces, *, what: str = "traces") -> tuple[Experiment, ...]:
    """``traces`` as Experiments: each an ``Experiment`` or a (kind, Trace) pair."""
    if isinstance(traces, (Experiment, Trace)) or not hasattr(traces, "__iter__"):
        traces = [traces]
    out = []
    for i, item in enumerate(traces):
        if isinstance(item, Trace):
            raise ValueError(
                f"{what}[{i}] is a Trace without its kind; allowed: "
                "flexjax.Experiment('closed' or 'open', trace)"
            )
        if not (isinstance(item, tuple) and len(item) == 2 and isinstance(item[1], Trace)):
            raise ValueError(
                f"{what}[{i}] = {item!r}; allowed: flexjax.Experiment(kind, trace), kind "
                f"one of {list(CHANNELS)}"
            )
        kind, trace = item
        if kind not in CHANNELS:
            raise ValueError(
                f"{what}[{i}] ({trace.name}): kind {kind!r}; allowed: one of {list(CHANNELS)}"
            )
        out.append(Experiment(kind, trace))
    return tuple(out)


def check_experiment(experiment: Experiment, config: Config) -> None:
    """``ValueError`` naming the trace unless it fits ``config``: its sample time is
    ``Config.dt``; a closed-loop trace starts at rest at 0 and holds the GL history."""
    kind, trace = experiment
    if abs(trace.dt - config.dt) > 1e-6 * config.dt:
        raise ValueError(
            f"{trace.name}: sample time {trace.dt:.6g} s; allowed: the controller's "
            f"Config.dt = {config.dt:g} s (resample the log, or set dt in the params file's "
            "config)"
        )
    if kind == "closed":
        if abs(trace.theta_l[0]) > CLOSED_START_LIMIT:
            raise ValueError(
                f"{trace.name}: first sample (t = 0), column 'theta_l': "
                f"{float(trace.theta_l[0])!r} rad; allowed: "
                f"|theta_l(0)| <= {CLOSED_START_LIMIT:g} rad (the closed loop starts at rest "
                "at 0; for a log from anywhere else use --open-loop)"
            )
        if config.history_length is not None and config.history_length > trace.n:
            raise ValueError(
                f"{trace.name}: {trace.n} samples, shorter than Config.history_length = "
                f"{config.history_length}; allowed: a trace of at least the GL history"
            )


def _check_noise(noise) -> dict[str, float]:
    if noise is None:
        return {}
    channels = sorted({c for cs in CHANNELS.values() for c in cs})
    if not isinstance(noise, dict):
        raise ValueError(f"noise = {noise!r}; allowed: a dict channel -> level, of {channels}")
    out = {}
    for channel, level in noise.items():
        if channel not in channels:
            raise ValueError(f"noise[{channel!r}]: unknown channel; allowed: {channels}")
        if not is_real(level) or not (math.isfinite(level) and level > 0):
            raise ValueError(
                f"noise[{channel!r}] = {level!r}; allowed: a finite number > 0 (one standard "
                "deviation in the channel's unit)"
            )
        out[channel] = float(level)
    return out


class _Log:
    """One trace as the fit sees it: measured channels, weights, noise levels, program."""

    def __init__(self, experiment: Experiment, free, config: Config, zeros, noise: dict):
        self.kind, self.trace = experiment
        self.channels = CHANNELS[self.kind]
        self.Y = np.stack([getattr(self.trace, c) for c in self.channels])
        self.w = np.ones_like(self.Y)
        self.w[0] = run_weights(self.trace.theta_l)
        self.guess = np.array([noise_guess(c, getattr(self.trace, c)) for c in self.channels])
        self.given = np.array([c in noise for c in self.channels])
        self.sigma = np.array([noise.get(c, g) for c, g in zip(self.channels, self.guess)])
        self.config = with_horizon(config, self.trace.horizon).primal()
        self.free, self.zeros = free, zeros
        self.u = self.trace.u
        self.theta0 = float(self.trace.theta_l[0])

    def scale(self) -> np.ndarray:
        return np.sqrt(self.w) / self.sigma[:, None]

    def run(self, z, base):
        """(channels, Jacobian, friction mode, status) at z."""
        if self.kind == "closed":
            out = closed_jacobian(self.free, self.config, self.zeros)(z, base)
        else:
            out = open_jacobian(self.free, self.config, self.zeros)(z, base, self.u, self.theta0)
        return tuple(np.asarray(a) for a in out)

    def residual(self, out, jac):
        s = self.scale()
        r = ((self.Y - out) * s).ravel()
        J = (jac * s[:, :, None]).reshape(r.size, -1)
        return r, J

    def rms(self, out) -> np.ndarray:
        """Per channel: sqrt(sum w (y - y_hat)^2 / sum w)."""
        return np.sqrt((self.w * (self.Y - out) ** 2).sum(1) / self.w.sum(1))


class _Fit:
    def __init__(self, logs, free, base, progress):
        self.logs, self.free, self.base = logs, free, base
        self.n = len(free)
        self.lower, self.upper = bounds(free)
        self.simulations = self.jacobians = self.iterations = 0
        self.stages: list[dict] = []
        self.progress = progress
        self.start = time.perf_counter()
        self.z = start_z(free)
        self.stage = "start"

    # -- evaluation -------------------------------------------------------------------------
    def evaluate(self, z, logs):
        """Stacked weighted residuals and Jacobians of ``logs`` at z (inf if one diverged)."""
        rs, Js = [], []
        for log in logs:
            out, jac, _, status = log.run(z, self.base)
            self.simulations += 1
            self.jacobians += 1
            r, J = log.residual(out, jac)
            if diverged(status) or not np.all(np.isfinite(r)):
                r = np.full_like(r, np.inf)
                J = np.nan_to_num(J)
            rs.append(r)
            Js.append(J)
        return np.concatenate(rs), np.vstack(Js)

    def descend(self, z, logs, active, *, iterations=30, label="") -> Descent:
        def on_step(step: Step):
            self.z = step.z
            self.note(f"{label} iteration {step.iteration}, cost {step.cost:.6g}")

        result = levenberg_marquardt(
            lambda y: self.evaluate(y, logs), z, active=active, lower=self.lower,
            upper=self.upper, iterations=iterations, on_step=on_step,
        )  # fmt: skip
        self.iterations += result.iterations
        self.z = result.z
        return result

    def note(self, text: str) -> None:
        if self.progress:
            elapsed = time.perf_counter() - self.start
            sys.stderr.write(f"\ridentify [{self.stage}] {text} ({elapsed:.1f} s)\033[K")
            sys.stderr.flush()

    def record(self, name: str, cost: float, iterations: int, began: float) -> None:
        self.stages.append(dict(stage=name, cost=cost, iterations=iterations,
                                wall_s=time.perf_counter() - began,
                                simulations_so_far=self.simulations,
                                values=values_of(self.free, self.z).tolist()))  # fmt: skip

    # -- stage 1: the plant, on the open-loop traces ----------------------------------------
    def informed(self, logs) -> np.ndarray:
        """Which free parameters move the channels of ``logs`` at the current z."""
        if not logs:
            return np.zeros(self.n, bool)
        _, J = self.evaluate(self.z, logs)
        return np.abs(J).sum(0) > 0

    def warm(self, closed) -> Warm:
        """The closed loop's Jacobian and batch programs compiled in a thread (job
        "closed") while the first stage runs on the open-loop traces and compiles theirs:
        two compiles side by side on 2 cores (three were slower: 38 s against 28 s cold)."""
        jobs = {}
        if closed:
            Z = np.repeat(self.z[None], SCAN_WIDTH, 0)
            jobs["closed"] = [
                call for log in closed for call in (
                    (closed_jacobian(log.free, log.config, log.zeros), (self.z, self.base)),
                    (closed_batch(log.free, log.config, log.zeros), (Z, self.base)))
            ]  # fmt: skip
        return Warm(jobs)

    def plant(self, opened, multiple: bool = True) -> None:
        began = time.perf_counter()
        self.stage = "plant"
        active = np.flatnonzero(self.informed(opened))
        if active.size == 0:
            return
        if multiple:
            self.shooting(opened, active)
        result = self.descend(self.z, opened, active, label="single shooting")
        self.record("plant", result.cost, result.iterations, began)

    def shooting(self, opened, active) -> None:
        """Stage 1's multiple shooting: unknowns z[active] and each segment's state."""
        params = values_of(self.free, self.z)
        K1 = dict(zip((p.name for p in self.free), params)).get(
            "plant.K1", float(self.base.plant.K1)
        )
        segs = [_segments(log, K1) for log in opened]
        n_a = len(active)
        sizes = [3 * s["states"].shape[0] for s in segs]
        offsets = np.cumsum([n_a] + sizes)[:-1]

        def split(v):
            z = self.z.copy()
            z[active] = v[:n_a]
            return z, [v[o : o + k].reshape(-1, 3) for o, k in zip(offsets, sizes)]

        def evaluate(v):
            z, states = split(v)
            rs, blocks = [], []
            for log, seg, st, off in zip(opened, segs, states, offsets):
                program = segments_jacobian(log.free, log.config, log.zeros)
                out, jz, js, status = (np.asarray(a) for a in program(
                    z, st, self.base, seg["u"], seg["theta0"], seg["stuck"]))  # fmt: skip
                self.simulations += 1
                self.jacobians += 1
                s = seg["scale"]
                r = ((seg["Y"] - out) * s).ravel()
                n_seg, _, length = out.shape
                Jz = (jz[..., active] * s[..., None]).reshape(r.size, n_a)
                Js = np.zeros((r.size, len(v)))
                Js[:, :n_a] = Jz
                rows = (js * s[..., None]).reshape(n_seg, -1, 3)
                for k in range(n_seg):
                    block = slice(k * rows.shape[1], (k + 1) * rows.shape[1])
                    Js[block, off + 3 * k : off + 3 * k + 3] = rows[k]
                if np.any(diverged(status)) or not np.all(np.isfinite(r)):
                    r = np.full_like(r, np.inf)
                    Js = np.nan_to_num(Js)
                rs.append(r)
                blocks.append(Js)
            prior = np.zeros((n_a, len(v)))
            prior[:, :n_a] = np.eye(n_a) / PRIOR
            rs.append((v0[:n_a] - v[:n_a]) / PRIOR)
            blocks.append(prior)
            return np.concatenate(rs), np.vstack(blocks)

        v0 = np.concatenate([self.z[active]] + [s["states"].ravel() for s in segs])
        lower = np.concatenate([self.lower[active], np.full(sum(sizes), -np.inf)])
        upper = np.concatenate([self.upper[active], np.full(sum(sizes), np.inf)])

        def on_step(step: Step):
            self.note(f"multiple shooting iteration {step.iteration}, cost {step.cost:.6g}")

        max_step = np.r_[np.full(n_a, 0.5), np.full(sum(sizes), np.inf)]
        result = levenberg_marquardt(
            evaluate, v0, lower=lower, upper=upper, max_step=max_step, on_step=on_step
        )
        self.iterations += result.iterations
        self.z, _ = split(result.z)

    # -- stages 3 and 4 ---------------------------------------------------------------------
    def joint(self, logs, label: str, iterations: int = 30) -> Descent:
        began = time.perf_counter()
        self.stage = label
        result = self.descend(self.z, logs, np.arange(self.n), iterations=iterations, label=label)
        self.record(label, result.cost, result.iterations, began)
        return result

    def reweigh(self, logs) -> None:
        """Each channel's sigma := its residual RMS at z, where not given (floors: the
        command's ``COMMAND_FLOOR``, the others a tenth of the data's own noise level)."""
        for log in logs:
            out = log.run(self.z, self.base)[0]
            self.simulations += 1
            self.jacobians += 1
            rms = log.rms(out)
            floor = np.where(np.array(log.channels) == "u", COMMAND_FLOOR, 0.1 * log.guess)
            log.sigma = np.where(log.given, log.sigma, np.maximum(rms, floor))


def _slope(y: np.ndarray, half: int, dt: float) -> np.ndarray:
    """Least-squares slope of y over a window of +-half samples (edges held)."""
    k = np.arange(-half, half + 1)
    kernel = k / float(k @ k) / dt
    return np.convolve(np.pad(y, half, mode="edge"), kernel[::-1], mode="valid")


def _segments(log: _Log, K1: float) -> dict:
    """The multiple-shooting segments of an open-loop trace and their starting states."""
    trace = log.trace
    length = min(SEGMENT, trace.n - 1)
    n_seg = (trace.n - 1) // length
    starts = np.arange(n_seg) * length
    theta = trace.theta_l
    window = [theta[max(i - 2, 0) : i + 3] for i in starts]
    stuck = np.array([bool(np.all(w == w[0])) for w in window])
    rate = _slope(theta, 5, trace.dt)
    deflection = trace.gamma_l / K1
    tip_rate = _slope(theta - deflection, 10, trace.dt)
    states = np.stack([np.where(stuck, 0.0, rate[starts]), deflection[starts],
                       tip_rate[starts]], axis=1)  # fmt: skip
    scale = log.scale()
    return dict(
        u=np.stack([trace.u[i : i + length] for i in starts]),
        Y=np.stack([log.Y[:, i : i + length] for i in starts]),
        scale=np.stack([scale[:, i : i + length] for i in starts]),
        theta0=theta[starts],
        stuck=stuck,
        states=states,
    )


def _checked(traces, free, params, config, noise, ranges, validate, scan_points, starts):
    """identify's arguments, checked and completed (``ValueError`` naming the first bad one)."""
    params = preset("paper") if params is None else params
    config = Config() if config is None else config
    if not isinstance(params, Params):
        raise ValueError(f"params = {params!r} must be a flexjax.Params (see flexjax.preset)")
    check_config(config)
    fitted = experiments_of(traces)
    if not fitted:
        raise ValueError("traces = []; allowed: at least one flexjax.Experiment")
    checked = experiments_of(validate, what="validate")
    for experiment in fitted + checked:
        check_experiment(experiment, config)
    free = free_parameters(free, params)
    ranges = check_ranges(ranges, free)
    noise = _check_noise(noise)
    for name, value in (("scan_points", scan_points), ("starts", starts)):
        if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= 100_000:
            raise ValueError(f"{name} = {value!r}; allowed: an integer in [1, 100000]")
    return params, config, fitted, checked, free, ranges, noise


def check_identify(
    traces, *, free=DEFAULT_FREE, params: Params | None = None, config: Config | None = None,
    noise: dict | None = None, ranges: dict | None = None, validate=(), scan_points: int = 256,
    starts: int = 4,
) -> None:  # fmt: skip
    """``ValueError`` naming the first bad argument of :func:`identify` (the same arguments;
    ``identify`` runs these checks first): a command calls it before any work."""
    _checked(traces, free, params, config, noise, ranges, validate, scan_points, starts)


def identify(
    traces,
    *,
    free=DEFAULT_FREE,
    params: Params | None = None,
    config: Config | None = None,
    noise: dict | None = None,
    ranges: dict | None = None,
    validate=(),
    scan_points: int = 256,
    starts: int = 4,
    progress: bool = False,
    multiple_shooting: bool = True,
) -> Identification:
    """Fit the free parameters of the arm to logged traces (module doc).

    Args:
        traces: ``flexjax.Experiment(kind, trace)`` each: "closed" (logged under flexjax's
            controller with the gains and nominal model of ``params``) or "open" (its u
            replayed into the plant).
        free: names of the fitted parameters (``"plant.J"``, ``"environment.k_e"``,
            ``"nominal.m"``; default: J, v, gamma_c, m, K1, xi of the plant, k_e, v_e).
        params: the start (and everything not fitted); default the paper preset.
        config: the loop's static choices (the controller's surface, dt, ...); default
            ``flexjax.Config()``. Its horizon is each trace's.
        noise: channel -> noise level (one standard deviation: "theta_l" rad, "gamma_l"
            N m, "u" V); a channel not given gets its residual RMS after a first fit.
        ranges: name -> (low, high) search ranges, scanned before the descent (default:
            k_e in [10, 1000] N/m and v_e in [0.1, 10] N s/m, where free).
        validate: Experiments simulated with the estimate but not fitted.
        scan_points: runs of each parameter's fine scan (after a coarse grid of all of
            them); starts: descents from the best local minima of each.
        progress: a progress line on stderr.
        multiple_shooting: start the plant's stage by multiple shooting (False: single
            shooting alone, for the comparison of ``experiments.identify.shooting``).

    Returns:
        an :class:`Identification` (estimates, covariance, intervals, fits, warnings).
        Ctrl-C raises :class:`IdentifyInterrupted`, whose ``result`` holds the best point so far.

    Bad input raises ``ValueError`` naming it, before any work.
    """
    began = time.perf_counter()
    params, config, fitted, checked, free, ranges, noise = _checked(
        traces, free, params, config, noise, ranges, validate, scan_points, starts
    )
    fitted_names = {p.field for p in free if p.group in ("plant", "nominal")}
    zeros = tuple(z for z in known_zeros(params) if z not in fitted_names)
    base = jax.tree.map(np.asarray, params)

    logs = [_Log(e, free, fitting_config(config), zeros, noise) for e in fitted]
    opened = [log for log in logs if log.kind == "open"]
    closed = [log for log in logs if log.kind == "closed"]
    fit = _Fit(logs, free, base, progress)
    warm = fit.warm(closed if opened else [])
    try:
        fit.plant(opened, multiple=bool(multiple_shooting))
        warm.wait("closed")
        search(fit, closed, ranges, scan_points, starts)
        fit.joint(logs, "joint")
        fit.reweigh(logs)
        final = fit.joint(logs, "noise", iterations=15)
    except KeyboardInterrupt:
        warm.wait()
        if progress:
            sys.stderr.write("\n")
        partial = build_result(fit=fit, params=params, config=config, final=None,
                               validate=(), wall_s=time.perf_counter() - began)  # fmt: skip
        raise IdentifyInterrupted(partial) from None
    if progress:
        sys.stderr.write("\n")
    validation = [_Log(e, free, fitting_config(config), zeros, {}) for e in checked]
    return build_result(fit=fit, params=params, config=config, final=final, validate=validation,
                        wall_s=time.perf_counter() - began)  # fmt: skip


__all__ = ["FreeParameter", "check_identify", "identify"]
