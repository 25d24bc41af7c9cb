"""The hybrid stick-slip plant (``Config.integration="hybrid"``, the default): its order of
convergence, its limit on the closed loop, its gradients, and the paper integration kept."""

import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import flexjax as fj
from flexjax._plant.hybrid import hybrid_step, initial_modes
from flexjax._plant.plant import PlantState, plant_constants, rk4_step

ROOT = Path(__file__).resolve().parents[1]
STUDY = json.loads((ROOT / "docs" / "data" / "paper_integration" / "tune_study.json").read_text())
NOMINAL = STUDY["problems"]["nominal_pd_mu"]["methods"]


def _gains(values):
    """Gains of the tuning study's JSON (one L for both phases) on the paper preset."""
    base = fj.preset("paper")
    if values is None:
        return base
    values = dict(values)
    L = values.pop("L")
    return base.replace(gains=base.gains.replace(**values, L_free=L, L_contact=L))


def _run_of(method, seed):
    return next(r for r in NOMINAL[method]["runs"] if r["seed"] == seed)["gains"]


# Gain sets whose regulated phase (t >= 5 s) rests, creeps and hunts on the converged plant
# (FINDINGS: measured with an independent hybrid loop): Table II creeps backward (stuck a few
# %), random search's seed 4 rests (stuck ~97 %), Adam's optimum hunts between stick and
# slip (stuck 76 %, 11 mode changes, V = 1.875 V).
GAIN_SETS = {
    "table2": None,
    "rests": _run_of("random", 4),
    "creeps": _run_of("gradient-cma-es", 1),
    "hunts": _run_of("adam", 0),
}
BATCH = jax.tree.map(lambda *xs: np.array(xs), *[_gains(g) for g in GAIN_SETS.values()])


def _open_loop(K, integration, T=4e-3, n=500):
    """The plant alone for 2 s under V = 0.5 sin(2 pi t) + 0.05 V, held over samples of T,
    with a wall at theta_c = 0.05 rad: it sticks, breaks away, reverses and enters the wall.
    Returns the states (n, 4) and friction modes (n,) after each sample."""
    p = fj.preset("paper")
    env = p.environment.replace(theta_c=0.05)
    c = plant_constants(p.plant)
    volts = jnp.asarray(0.5 * np.sin(2 * np.pi * np.arange(n) * T) + 0.05)
    x0 = PlantState(*(jnp.zeros(()) for _ in range(4)))

    def body(carry, V):
        x, m = carry
        if integration == "hybrid":
            x, m = hybrid_step(p.plant, env, x, m, V, T, substeps=K, constants=c)
        else:
            h = T / K
            x = jax.lax.fori_loop(
                0, K, lambda _, y: rk4_step(p.plant, env, y, V, h, 1e-6, constants=c), x
            )
        return (x, m), (jnp.stack(list(x)), m.slip, m.wall)

    _, (xs, slip, wall) = jax.jit(lambda v: jax.lax.scan(body, (x0, initial_modes(env, x0)), v))(
        volts
    )
    return np.asarray(xs), np.asarray(slip), np.asarray(wall)


def test_plant_converges_at_fourth_order():
    """Errors against a fine solution (K = 256) at steps T/K, K = 1 ... 8: the observed
    order log2(e_K / e_2K) of classical RK4 with the events located (4), while the paper
    integration ((5) inside every RK4 stage) does not converge on the same problem."""
    ref, slip, wall = _open_loop(256, "hybrid")
    assert np.count_nonzero(slip == 0) > 0 and {-1, 1} <= set(np.unique(slip))  # stick, both ways
    assert np.count_nonzero(np.diff(slip)) >= 4 and np.count_nonzero(np.diff(wall)) >= 2
    scale = np.max(np.abs(ref), axis=0)
    errors = [np.max(np.abs(_open_loop(K, "hybrid")[0] - ref) / scale) for K in (1, 2, 4, 8)]
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(orders > 3.8), (errors, orders)

    paper_ref = _open_loop(64, "paper")[0]
    paper = [np.max(np.abs(_open_loop(K, "paper")[0] - paper_ref) / scale) for K in (1, 2, 4)]
    assert min(paper) > 1e-4, paper  # stays off by more than the hybrid plant's K = 1 error x 10


def _metrics(config):
    result = fj.simulate_batch(BATCH, config, chunk_size=len(GAIN_SETS), series=True)
    m = result.metrics
    late = np.asarray(result.series.V)[:, 5000:]
    return {
        "J": np.asarray(m.rmse + m.rmsv_V),
        "rmse": np.asarray(m.rmse),
        "rmsv_V": np.asarray(m.rmsv_V),
        "f_steady_N": np.asarray(m.f_steady_N),
        "late_V": late.mean(axis=1),
    }, np.asarray(result.series.friction)[:, 5000:]


@pytest.mark.slow
def test_closed_loop_converges_for_gain_sets_that_rest_creep_and_hunt():
    """J, RMSE, RMSV, the steady force and the regulated-phase voltage at plant steps T/K,
    K = 1, 2, 4, 8 (controller at T): every K within 1e-7 of K = 8 (measured worst 7e-9, in
    the tuned sets' small RMSE; the default must be within 1e-4), the differences
    shrinking by >= 8 (order >= 3) wherever they stand above roundoff (1e-10 relative: the
    hunting set amplifies it to ~1e-11); and
    the regulated phase rests, creeps and hunts as measured independently (FINDINGS)."""
    tested = 0
    runs = {
        K: _metrics(fj.Config(surface="pd_mu", fractional="soe", substeps=K)) for K in (1, 2, 4, 8)
    }
    for name, values in runs[8][0].items():
        for K in (1, 2, 4):
            rel = np.abs(runs[K][0][name] - values) / np.abs(values)
            assert np.all(rel <= 1e-7), (name, K, rel)
        d12 = np.abs(runs[1][0][name] - runs[2][0][name])
        d24 = np.abs(runs[2][0][name] - runs[4][0][name])
        above = d12 > 1e-10 * np.abs(values)
        assert np.all(d12[above] >= 8 * d24[above]), (name, d12, d24)
        tested += int(np.count_nonzero(above))
    assert tested >= 6  # RMSE of every set, and more, stand above roundoff
    friction = runs[1][1]
    stuck = np.mean(friction == 0, axis=1)
    changes = np.count_nonzero(np.diff(friction, axis=1), axis=1)
    table2, rests, creeps, hunts = range(4)
    assert stuck[rests] > 0.9 and changes[rests] <= 2
    assert stuck[creeps] < 0.1 and stuck[table2] < 0.1
    assert 0.6 < stuck[hunts] < 0.9 and changes[hunts] >= 8
    assert abs(runs[1][0]["late_V"][hunts] - 1.875) < 0.01  # FINDINGS: V = 1.875 V


# J of the nominal problem measured with an independent hybrid NumPy loop (FINDINGS, 10 s,
# full-memory GL): both converge at fourth order, so they must agree far inside the 1e-4 that
# separates them from the paper integration; 1e-6 relative leaves room for the two ways of
# locating the events (Adam's hunting set is the most sensitive: 7e-7).
FINDINGS_J = {"table2": 1.843121348, "rests": 1.477526, "creeps": 1.480460096, "hunts": 1.527935345}


@pytest.mark.slow
def test_converged_J_equals_an_independent_hybrid_loop():
    result = fj.simulate_batch(BATCH, fj.Config(surface="pd_mu"), chunk_size=len(GAIN_SETS))
    J = np.asarray(result.metrics.rmse + result.metrics.rmsv_V)
    for i, (name, want) in enumerate(FINDINGS_J.items()):
        assert abs(J[i] - want) <= 1e-6 * want, (name, J[i], want)


def test_default_is_converged_and_within_reach_of_the_paper_integration():
    """The default Config is the hybrid plant; on Table II the two integrations differ by
    ~1e-5 (the motor barely rests there), so the reproduction of Table III stands."""
    assert fj.Config().integration == "hybrid" and fj.Config().substeps == 1
    p = fj.preset("paper")
    short = dict(horizon=6.0, t_steady=5.5)
    hybrid = fj.simulate(p, fj.Config(surface="pd_mu", **short), series=False).metrics
    paper = fj.simulate(
        p, fj.Config(surface="pd_mu", integration="paper", **short), series=False
    ).metrics
    assert abs(float(hybrid.rmse) - float(paper.rmse)) < 1e-3 * float(paper.rmse)
    assert float(hybrid.rmse) != float(paper.rmse)


@pytest.mark.parametrize("surface", fj.SURFACES)
def test_paper_integration_reproduces_the_earlier_runs(surface):
    """Config(integration="paper") is the integration Table III was first reproduced with:
    its metrics, and the sum, sum of squares and largest magnitude of every series, equal
    those of the code before the hybrid plant (tests/data/paper_integration.json: metrics
    written by that code; the series summaries written on JAX 0.10.2 where the series still
    hashed to that code's digest) to 1e-12 relative. Bit for bit holds within one JAX
    version only: XLA 0.12 rounds the same model differently in the last bits (2 ulp of
    e_p_deg)."""
    want = json.loads((ROOT / "tests" / "data" / "paper_integration.json").read_text())[surface]
    result = fj.simulate(fj.preset("paper"), fj.Config(surface=surface, integration="paper"))
    for name, value in want["metrics"].items():
        expected = float.fromhex(value)
        got = float(getattr(result.metrics, name))
        assert abs(got - expected) <= 1e-12 * abs(expected), (name, got, expected)
    for name, summary in want["series_summary"].items():
        values = np.asarray(getattr(result.series, name), dtype=np.float64)
        scale = float.fromhex(summary["max_abs"])
        got = {
            "sum": (values.sum(), scale * values.size),
            "sum_sq": ((values * values).sum(), scale * scale * values.size),
            "max_abs": (np.abs(values).max(), scale),
        }
        for key, (value, size) in got.items():
            expected = float.fromhex(summary[key])
            assert abs(value - expected) <= 1e-12 * max(size, 1e-300), (name, key, value)


def _cost(config):
    """J (rmse + rmsv_V) of the paper preset with the ``gains`` given and S_p, k_st and
    L_contact scaled by exp(x): the gains are an argument, not constants of the program,
    so the three gain sets below share its three programs (J, its gradient and Jacobian)."""
    base = fj.preset("paper")

    def J(x, gains):
        g = gains.replace(
            S_p=gains.S_p * jnp.exp(x[0]),
            k_st=gains.k_st * jnp.exp(x[1]),
            L_contact=gains.L_contact * jnp.exp(x[2]),
        )
        m = fj.simulate(base.replace(gains=g), config, series=False).metrics
        return m.rmse + m.rmsv_V

    return J


_GRADIENT_CONFIG = fj.Config(surface="pd_mu", fractional="soe")
_J = _cost(_GRADIENT_CONFIG)
_J_JIT, _GRAD_JIT, _JACFWD_JIT = jax.jit(_J), jax.jit(jax.grad(_J)), jax.jit(jax.jacfwd(_J))


@pytest.mark.slow
@pytest.mark.parametrize("name,rtol", [("table2", 1e-5), ("rests", 1e-5), ("hunts", 1e-3)])
def test_gradient_through_stick_slip_matches_central_differences(name, rtol):
    """The exact gradient (reverse and forward mode) carries the event times' sensitivity:
    along runs that stick and slip, it equals central differences (relative step 1e-5, the
    mode sequence unchanged). Measured agreement: 7-8 digits on Table II, 6 on the resting
    set, 4 on the hunting one (11 stick-slip changes, each a kink of J at a nearby step)."""
    gains = jax.tree.map(lambda v: np.asarray(v, np.float64), _gains(GAIN_SETS[name]).gains)
    x0 = jnp.zeros(3)
    reverse = np.asarray(_GRAD_JIT(x0, gains))
    forward = np.asarray(_JACFWD_JIT(x0, gains))
    eps = 1e-5
    central = np.array(
        [
            (_J_JIT(x0.at[i].add(eps), gains) - _J_JIT(x0.at[i].add(-eps), gains)) / (2 * eps)
            for i in range(3)
        ]
    )
    scale = np.max(np.abs(central))
    # the same derivative in two orders of summation (measured 1e-7 apart on the hunting set)
    np.testing.assert_allclose(reverse, forward, rtol=1e-6, atol=1e-9 * scale)
    np.testing.assert_allclose(reverse, central, rtol=rtol, atol=rtol * scale)
