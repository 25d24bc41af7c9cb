"""Compiled against eager execution of the same closed loop, and float32 against float64."""

import jax
import numpy as np
import pytest
from helpers import rel_err

import flexjax as fj
from flexjax._loop.simulate import _run

# Eager execution dispatches every primitive separately (~20 s of one-off primitive compiles,
# then ~70 ms per sample on this machine), so the eager run is kept to 21 samples. To make
# those samples exercise every branch: the PI^lambda D^mu surface (four GL orders, two
# histories), blocks of 8 (three blocks, three padded samples masked out), the wall at
# theta_c = -0.005 rad so that the tip starts 0.005 rad into the environment (F_e ~ 0.5 N >
# the 0.1 N test: contact mode and the impedance filter from the first sample) and little
# Coulomb friction in the true plant (the motor moves).
EAGER = fj.Config(
    surface="pi_lambda_d_mu",
    horizon=0.02,
    t_c=0.02,
    t_p=0.01,
    t_steady=0.01,
    block_size=8,
    remat=False,  # remat is an identity forward; eagerly it would trace and re-run each block
)
EAGER_PARAMS = fj.preset("paper")
EAGER_PARAMS = EAGER_PARAMS.replace(
    plant=EAGER_PARAMS.plant.replace(gamma_c=0.001),
    environment=EAGER_PARAMS.environment.replace(theta_c=-0.005),
)
# Same float64 operations, but XLA fuses and may contract multiply-adds: differences of a
# few ulps per operation, ~21 samples deep (measured <= 1.1e-15 scale-relative, on sigma and
# delta_hat). 1e-12 is the brief's target and 1000x the measurement.
EAGER_TOL = 1e-12


@pytest.mark.slow
def test_jit_equals_eager():
    jitted = fj.simulate(EAGER_PARAMS, EAGER, series=True)
    with jax.disable_jit():
        eager = _run(EAGER_PARAMS, EAGER, True)
    # the scenario does what it is meant to: contact from the start, the motor turns
    assert np.all(np.asarray(jitted.series.contact) == 1.0)
    assert np.max(np.abs(np.asarray(jitted.series.theta_l))) > 1e-6
    for name in fj.Series._fields:
        got = np.asarray(getattr(eager.series, name))
        want = np.asarray(getattr(jitted.series, name))
        assert got.shape == want.shape == (EAGER.n_samples,), name
        assert rel_err(got, want) <= EAGER_TOL, (name, rel_err(got, want))
    for name in fj.Metrics._fields:
        got, want = float(getattr(eager.metrics, name)), float(getattr(jitted.metrics, name))
        assert abs(got - want) <= EAGER_TOL * max(abs(want), 1e-300), (name, got, want)


EXACT = fj.Config(history_length=1000)  # shared with test_controller / test_gradients


def test_float32_agrees_with_float64_to_measured_tolerance():
    """Paper preset, exact model, 10 s: float32 against float64.

    Measured relative differences (1000-sample history; full memory alike): e_p 4e-6,
    u_max 1.3e-5, t_contact equal (to float32's representation of 3.001 s), RMSV 2.5e-3,
    f_steady 2.3e-3 (19.954 N vs 20.000 N) and e_f 1.4e-2. Free motion (e_p) is float32
    roundoff amplified ~50x; after contact the force settles within float32 resolution of
    the load angle (ulp(0.9 rad) ~ 6e-8 rad, while the slow creep that brings PD^mu to exactly
    20 N moves theta_l by ~1e-11 rad per step), and stick-slip branching amplifies the rest.
    Tolerances: ~5x the measured differences; t_contact to one sample."""
    m64 = fj.simulate(fj.preset("paper"), EXACT, series=False).metrics
    m32 = fj.simulate(fj.preset("paper"), EXACT.replace(dtype="float32"), series=False).metrics
    assert m32.e_p_deg.dtype == np.float32 and m64.e_p_deg.dtype == np.float64
    rtol = {"e_p_deg": 2e-5, "u_max_V": 1e-4, "rmsv_V": 1.2e-2, "f_steady_N": 1.2e-2, "e_f_N": 7e-2}
    for name, tol in rtol.items():
        a, b = float(getattr(m64, name)), float(getattr(m32, name))
        assert abs(a - b) <= tol * abs(a), (name, a, b)
    assert abs(float(m32.t_contact_s) - float(m64.t_contact_s)) <= EXACT.dt
    assert int(m32.status) == int(m64.status) == fj.OK


def test_concrete_calls_compile_without_checkpoints_and_agree_with_them():
    """A call on concrete parameters cannot be differentiated, so it compiles the primal
    program (Config.primal: no block checkpoints); under a trace the checkpoints stay. The
    two programs give the same metrics to rounding (1e-12 relative) on every surface."""
    config = fj.Config(horizon=2.0, t_c=1.0, t_p=1.5, t_steady=1.8)
    assert (
        config.remat
        and config.primal().remat is False
        and config.primal().primal() == (config.primal())
    )
    params = fj.preset("paper")
    for surface in fj.SURFACES:
        cfg = config.replace(surface=surface)
        concrete = fj.simulate(params, cfg, series=False).metrics
        traced = jax.jit(lambda p, c=cfg: fj.simulate(p, c, series=False).metrics)(params)
        for name, a, b in zip(fj.Metrics._fields, concrete, traced):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12, err_msg=name)
    cached = fj._loop.simulate._run_jit._cache_size()
    fj.simulate(params, config.replace(surface="pd"), series=False)
    key = dict(
        config=config.replace(surface="pd").primal(), series=False, zeros=fj.known_zeros(params)
    )
    assert fj._loop.simulate._run_jit._cache_size() == cached  # the primal program, reused
    fj._loop.simulate._run_jit(params, **key)  # and it is the primal one: no new compile
    assert fj._loop.simulate._run_jit._cache_size() == cached
