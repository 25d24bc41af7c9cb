"""The JAX scan against the independent NumPy reference loop (experiments/reference/)."""

import numpy as np
import pytest
from helpers import HYBRID_TOL, params_to_dict, rel_err, with_gravity

import flexjax as fj
from experiments import reference
from experiments.reference import metrics_reference, simulate_reference

# Both implementations do the same float64 arithmetic in a different order; FINDINGS and a
# perturbation study (K * (1 + 1e-14) moves outputs by ~2e-12) put honest agreement near
# 1e-12, so 1e-9 leaves room only for summation order, not for a modelling difference.
TOL = 1e-9

SERIES = fj.Series._fields
METRICS = [
    "e_p_deg",
    "e_f_N",
    "rmse",
    "rmsv_V",
    "t_contact_s",
    "f_steady_N",
    "u_max_V",
    "n_saturated",
    "chatter_V_per_s",
]

CASES = [
    # surface, observer, gravity, history length (None: full memory)
    *[(s, True, 0.0, None) for s in fj.SURFACES],
    *[(s, False, 0.0, None) for s in fj.SURFACES],
    *[(s, True, 9.8, None) for s in fj.SURFACES],
    ("pd_mu", True, 0.0, 1000),
    ("pi_lambda_d_mu", True, 0.0, 1000),
    ("pi_lambda_d_mu", True, 9.8, 250),
    ("pi_lambda_d_mu", False, 0.0, 1000),
]


def test_reference_covers_every_series_and_built_in_surface():
    """experiments/reference/ keeps its own lists (it imports nothing of flexjax): they
    name the same series and the same built-in surfaces as flexjax."""
    assert tuple(reference.SERIES) == tuple(fj.Series._fields)
    assert tuple(reference.SURFACES) == tuple(fj.SURFACES)
    assert set(fj.SURFACES) <= set(fj.surface_names())


PAPER_CASES = [(s, True, 0.0, None) for s in fj.SURFACES] + [("pd_mu", False, 9.8, 1000)]


@pytest.mark.parametrize(
    "surface,observer,g,history,integration",
    [(*case, "hybrid") for case in CASES] + [(*case, "paper") for case in PAPER_CASES],
)
def test_scan_equals_numpy_reference(surface, observer, g, history, integration):
    params = with_gravity(fj.preset("paper"), g)
    config = fj.Config(
        surface=surface, observer=observer, history_length=history, integration=integration
    )
    result = fj.simulate(params, config)
    ref = simulate_reference(
        params_to_dict(params),
        surface,
        observer=observer,
        history_length=history,
        integration=integration,
    )
    tol = HYBRID_TOL if integration == "hybrid" else TOL
    for name in SERIES:
        got = np.asarray(getattr(result.series, name))
        assert got.shape == ref[name].shape, name
        if name == "contact":
            np.testing.assert_array_equal(got > 0.5, ref[name])
        elif name == "F_e_hat":
            # (17) is a difference of terms of size Gamma_l / l that cancel exactly in free
            # motion (nominal = true plant): its roundoff scales with them, not with F_e_hat
            # itself (which is ~1e-12 N without contact).
            scale = max(np.max(np.abs(ref[name])), np.max(np.abs(ref["Gamma_l"])) / 0.98)
            assert np.max(np.abs(got - ref[name])) <= tol * scale, name
        else:
            assert rel_err(got, ref[name]) <= tol, (name, rel_err(got, ref[name]))
    ref_metrics = metrics_reference(ref, F_d=20.0)
    for name in METRICS:
        got, want = float(getattr(result.metrics, name)), float(ref_metrics[name])
        if np.isnan(want):
            assert np.isnan(got), name
        else:
            assert abs(got - want) <= tol * max(abs(want), 1e-12), (name, got, want)


# The tip-angle surface runs away (below): an unstable run amplifies the two plants'
# discretisations apart (1.5e-7 before the runaway), so that switch is compared on the paper
# integration, where both do the same arithmetic.
@pytest.mark.parametrize(
    "switch,integration", [("impedance_angle", "hybrid"), ("surface_angle", "paper")]
)
def test_switches_equal_reference(switch, integration):
    params = fj.preset("paper")
    config = fj.Config(surface="pd_mu", integration=integration, **{switch: "tip"})
    result = fj.simulate(params, config)
    ref = simulate_reference(
        params_to_dict(params), "pd_mu", integration=integration, **{switch: "tip"}
    )
    tol = HYBRID_TOL if integration == "hybrid" else TOL
    # The tip-angle surface is linearly unstable with Table II gains (SPEC): the reference
    # runs away, while the scan freezes a scenario once |theta| passes divergence_angle.
    # The two agree up to that sample, and the scan reports the divergence.
    runaway = np.maximum(np.abs(ref["theta_l"]), np.abs(ref["theta_t"])) >= config.divergence_angle
    end = int(np.argmax(runaway)) if runaway.any() else len(runaway)
    if switch == "surface_angle":
        assert runaway.any() and int(result.metrics.status) == fj.DIVERGED
    else:
        assert not runaway.any() and int(result.metrics.status) == fj.OK
    for name in ("theta_l", "theta_t", "F_e", "u", "sigma"):
        got, want = np.asarray(getattr(result.series, name))[:end], ref[name][:end]
        assert rel_err(got, want) <= tol, name


@pytest.mark.parametrize(
    "block_size,history",
    [
        (1, None),
        (7, None),
        (100, 50),
        (333, 120),
        pytest.param(10_000, 2000, marks=pytest.mark.slow),
    ],
)
def test_block_layout_equals_reference(block_size, history):
    """The blocked GL layout is exact for any block size, including blocks longer than the
    history, a history shorter than a block, and a block that does not divide the run."""
    params = fj.preset("paper")
    windows = {"t_c": 1.0, "t_p": 1.5, "t_steady": 1.8}  # inside the 2 s horizon
    config = fj.Config(
        surface="pi_lambda_d_mu",
        horizon=2.0,
        history_length=history,
        block_size=block_size,
        **windows,
    )
    result = fj.simulate(params, config)
    ref = simulate_reference(
        params_to_dict(params), "pi_lambda_d_mu", n_steps=2000, history_length=history
    )
    for name in ("theta_l", "theta_t", "u", "sigma", "delta_hat"):
        assert rel_err(getattr(result.series, name), ref[name]) <= HYBRID_TOL, name
