"""Static configuration of a simulation: what is compiled, not what is differentiated."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .._control.surfaces import surface_names
from .._fractional.operators import get_operator, operator_names

ANGLE_CHOICES = ("load", "tip")
INTEGRATIONS = ("hybrid", "paper")
DTYPES = ("float64", "float32")


def plain_scalar(value):
    """A NumPy bool, integer or float scalar as the Python one (a Config stays hashable)."""
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return float(value)
    return value


def _fail(field: str, value, allowed: str) -> None:
    raise ValueError(f"Config.{field} = {value!r} is not allowed; allowed: {allowed}")


@dataclasses.dataclass(frozen=True)
class Config:
    """Static choices of a run (hashable; changing one recompiles).

    NumPy scalars are accepted where Python ones are (``np.int64(10)`` for an integer) and
    stored as the Python ones.

    Attributes:
        surface: sliding surface, "pd" (A.4), "pid" (A.1), "pd_mu" (A.7),
            "pi_lambda_d_mu" (27) or any name given to ``flexjax.register_surface``.
        observer: disturbance observer (38)-(40) on; off is the conventional SMC of 6.5.
        dt: the controller's sample time T in s (V is held over a sample).
        integration: how the plant is integrated over a sample: "hybrid" (the default:
            stick-slip friction and the wall as modes whose events are located inside each
            substep; converges at fourth order, docs/model.md) or "paper" (eq. (5) evaluated
            inside every RK4 stage, the paper's text read literally: its answer depends on
            the step where the motor comes to rest; Table III as first reproduced).
        substeps: plant substeps (RK4 steps) per sample, K >= 1; the controller still
            samples at ``dt``.
        horizon: t_f in s; must be a whole number of steps.
        history_length: GL history length N_h in samples; None is full memory
            (n_steps + 1 samples).
        fractional: fractional-operator method: "gl" (Grunwald-Letnikov over the history,
            the default), "soe" (the same full-memory GL sums, O(1) per step: an exact window
            of recent samples plus a sum of exponentials for the older weights, accurate to
            ~1e-10), "oustaloup" (the CRONE recursive filter the paper simulated, band
            ``Params.band``) or any name given to ``flexjax.register_operator``.
        oustaloup_order: N of the Oustaloup filter (2N + 1 poles and zeros).
        dtype: "float64" (needs jax_enable_x64) or "float32".
        impedance_angle: angle of the hypothetical contact angle (19): "load" (SPEC) or "tip".
        surface_angle: angle of the sliding surface: "load" (SPEC, (26)-(28)) or "tip" (A.1).
        stick_threshold: |n theta_l'| below which the motor is stopped for (5), rad/s
            (``integration="paper"`` only).
        t_c, t_p, t_steady: metric windows of section 5 (s) and the steady-force window.
        divergence_angle: |theta_l| or |theta_t| above this (rad) marks a scenario diverged.
        friction_width: 0 is the exact stick-slip friction (5); > 0 (rad/s, motor side)
            uses Gamma_c tanh(n theta_l' / width) (for gradient studies; keep it well above
            ~0.1 rad/s at T = 1 ms, or the friction becomes too stiff for RK4).
        contact_width: 0 is the exact wall switch of (10); > 0 (rad) a smooth gate.
        detection_width: 0 is the exact contact test F_e hat > threshold; > 0 (N) a logistic gate.
        smooth_sat: use tanh(sigma/phi) instead of sat() (35).
        block_size: samples per block of the scan: GL sums over samples older than the block
            are one matrix product per block; also the checkpointing unit of reverse mode.
        remat: checkpoint each block for reverse-mode differentiation (bounded memory).
            Only a call that can be differentiated compiles the checkpoints: ``simulate`` and
            ``simulate_vmap`` on concrete parameters and every ``simulate_batch`` compile
            without them (:meth:`primal`: the same values to rounding, ~1/3 less compile).
        remat_groups: with ``remat``, also checkpoint groups of ~sqrt(n_blocks) blocks:
            reverse mode then stores ~2 sqrt(n_blocks) block states instead of n_blocks (for
            full-memory GL on 64 scenarios: 341 MiB instead of 1.1 GB) and replays the loop
            body once more (measured 6.7x instead of 4.9x the primal).
    """

    surface: str = "pd_mu"
    observer: bool = True
    dt: float = 1e-3
    integration: str = "hybrid"
    substeps: int = 1
    horizon: float = 10.0
    history_length: int | None = None
    fractional: str = "gl"
    oustaloup_order: int = 5
    dtype: str = "float64"
    impedance_angle: str = "load"
    surface_angle: str = "load"
    stick_threshold: float = 1e-6
    t_c: float = 3.0
    t_p: float = 4.5
    t_steady: float = 8.0
    divergence_angle: float = 10.0
    friction_width: float = 0.0
    contact_width: float = 0.0
    detection_width: float = 0.0
    smooth_sat: bool = False
    block_size: int = 100
    remat: bool = True
    remat_groups: bool = True

    def __post_init__(self):
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, plain_scalar(getattr(self, f.name)))
        if self.surface not in surface_names():
            _fail("surface", self.surface, f"one of {list(surface_names())}")
        if self.fractional not in operator_names():
            _fail("fractional", self.fractional, f"one of {list(operator_names())}")
        if self.integration not in INTEGRATIONS:
            _fail("integration", self.integration, f"one of {list(INTEGRATIONS)}")
        sub = self.substeps
        if isinstance(sub, bool) or not isinstance(sub, int) or not 1 <= sub <= 4096:
            _fail("substeps", sub, "an integer in [1, 4096]")
        if not isinstance(self.observer, bool):
            _fail("observer", self.observer, "True or False")
        for name in ("impedance_angle", "surface_angle"):
            if getattr(self, name) not in ANGLE_CHOICES:
                _fail(name, getattr(self, name), f"one of {list(ANGLE_CHOICES)}")
        for name in ("smooth_sat", "remat", "remat_groups"):
            if not isinstance(getattr(self, name), bool):
                _fail(name, getattr(self, name), "True or False")
        order = self.oustaloup_order
        if isinstance(order, bool) or not isinstance(order, int) or not 1 <= order <= 20:
            _fail("oustaloup_order", order, "an integer in [1, 20]")
        bs = self.block_size
        if isinstance(bs, bool) or not isinstance(bs, int) or not 1 <= bs <= 10_000:
            _fail("block_size", bs, "an integer in [1, 10000]")
        if not isinstance(self.smooth_sat, bool):
            _fail("smooth_sat", self.smooth_sat, "True or False")
        for name in ("friction_width", "contact_width", "detection_width"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                _fail(name, value, "a finite number >= 0 (0: exact switch)")
            if not (math.isfinite(value) and value >= 0):
                _fail(name, value, "a finite number >= 0 (0: exact switch)")
        if self.dtype not in DTYPES:
            _fail("dtype", self.dtype, f"one of {list(DTYPES)}")
        for name in ("dt", "horizon", "stick_threshold", "divergence_angle"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                _fail(name, value, "a positive finite number")
            if not (math.isfinite(value) and value > 0):
                _fail(name, value, "a positive finite number")
        steps = self.horizon / self.dt
        if abs(steps - round(steps)) > 1e-9 * max(1.0, steps):
            raise ValueError(
                f"Config.horizon = {self.horizon!r} s is not a whole number of steps of "
                f"Config.dt = {self.dt!r} s; allowed: horizon / dt an integer"
            )
        if round(steps) < 1:
            _fail("horizon", self.horizon, f"at least one step of dt = {self.dt!r} s")
        n_samples = round(steps) + 1
        hist = self.history_length
        if hist is not None:
            if isinstance(hist, bool) or not isinstance(hist, int):
                _fail("history_length", hist, f"None or an integer in [1, {n_samples}]")
            if not 1 <= hist <= n_samples:
                _fail("history_length", hist, f"None or an integer in [1, {n_samples}] samples")
        full_memory_only = get_operator(self.fractional).full_memory_only
        if full_memory_only and hist is not None and hist < n_samples:
            _fail(
                "history_length",
                hist,
                f"None (full memory) with fractional={self.fractional!r}; short memory needs "
                "fractional='gl'",
            )
        for name in ("t_c", "t_p", "t_steady"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                _fail(name, value, f"a time in [0, {self.horizon}] s")
            if not (math.isfinite(value) and 0 <= value <= self.horizon):
                _fail(
                    name,
                    value,
                    f"a time in [0, {self.horizon}] s (the metric windows default to the "
                    "paper's t_c = 3, t_p = 4.5 and t_steady = 8 s: set t_c, t_p and t_steady "
                    "for a shorter horizon)",
                )

    @property
    def n_steps(self) -> int:
        """Number of plant steps; the run has ``n_steps + 1`` samples ``t_k = k dt``."""
        return round(self.horizon / self.dt)

    @property
    def n_samples(self) -> int:
        return self.n_steps + 1

    @property
    def n_history(self) -> int:
        """Effective GL history length in samples."""
        return self.n_samples if self.history_length is None else self.history_length

    def primal(self) -> Config:
        """This config as a call that is never reverse-differentiated compiles it: without
        the block checkpoints (they only bound reverse mode's memory; a checkpoint is an
        optimisation barrier that XLA compiles around: measured 3.1 -> 2.0 s for one 10 s
        PD^mu program, run time unchanged, results equal to rounding)."""
        return self if not self.remat else self.replace(remat=False)

    def replace(self, **changes) -> Config:
        """A copy with some fields changed (validated)."""
        unknown = set(changes) - {f.name for f in dataclasses.fields(self)}
        if unknown:
            raise ValueError(
                f"Config has no field(s) {sorted(unknown)}; allowed: "
                f"{[f.name for f in dataclasses.fields(self)]}"
            )
        return dataclasses.replace(self, **changes)
