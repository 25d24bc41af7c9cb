"""The compiled scalar peer of the benchmarks (Numba) against the NumPy reference loop."""

import numpy as np
import pytest

import flexjax as fj

nl = pytest.importorskip("experiments.bench.numba_loop")
pytest.importorskip("numba")

from experiments.reference import metrics_reference, simulate_reference  # noqa: E402

N_STEPS, WINDOWS = 4000, (3.0, 3.5, 3.8)  # 4 s: contact at ~3 s, force rising


@pytest.mark.parametrize("surface", fj.SURFACES)
def test_peer_equals_reference(surface):
    params = fj.params_to_dict(fj.preset("paper"))
    # the peer integrates the plant as the paper does (eq. (5) in every RK4 stage)
    series = simulate_reference(params, surface, n_steps=N_STEPS, integration="paper")
    want = metrics_reference(
        series, params["impedance"]["F_d"], t_c=3.0, t_p=3.5, t_f=4.0, t_steady=3.8
    )
    got = nl.simulate_metrics(nl.pack(params), surface, n_steps=N_STEPS, windows=WINDOWS)[0]
    for name, value in zip(nl.METRICS, got):
        # the same operations in the same order: agreement to rounding (measured ~1e-15)
        assert value == pytest.approx(want[name], rel=1e-12, abs=1e-14), name


def test_parallel_rows_equal_serial_rows():
    base = fj.params_to_dict(fj.preset("paper"))
    rows = []
    for k_e in (30.0, 100.0, 1000.0):
        base["environment"]["k_e"] = k_e
        rows.append(nl.pack(base))
    kwargs = dict(n_steps=N_STEPS, windows=WINDOWS)
    parallel = nl.simulate_metrics(np.stack(rows), "pd", parallel=True, **kwargs)
    serial = nl.simulate_metrics(np.stack(rows), "pd", parallel=False, **kwargs)
    np.testing.assert_array_equal(parallel, serial)
    assert len(set(parallel[:, 5])) == 3  # three environments, three steady forces


@pytest.mark.parametrize("surface", ["pd", "pi_lambda_d_mu"])
def test_specialised_peer_is_the_plain_one_where_g_and_alpha_are_zero(surface):
    # the paper's setting has g = alpha = 0: cos(0) = 1 and the gravity terms vanish, so
    # leaving them out and multiplying by per-run reciprocals changes rounding only
    vector = nl.pack(fj.params_to_dict(fj.preset("paper")))
    kwargs = dict(n_steps=N_STEPS, windows=WINDOWS)
    plain = nl.simulate_metrics(vector, surface, **kwargs)[0]
    special = nl.simulate_metrics(vector, surface, specialised=True, **kwargs)[0]
    np.testing.assert_allclose(special, plain, rtol=1e-11, atol=1e-13)


def test_specialised_peer_refuses_rows_with_gravity():
    params = fj.params_to_dict(fj.preset("paper"))
    params["plant"]["g"] = 9.8
    with pytest.raises(ValueError, match=r"plant\.g = 9\.8.*allowed: 0"):
        nl.simulate_metrics(nl.pack(params), "pd", n_steps=10, specialised=True)
