"""A gradient's price measured on this machine and cached; the chattering measure and its
penalty."""

import json

import jax.numpy as jnp
import numpy as np
import pytest

import flexjax as fj
import tuning as tu
from flexjax._loop import metrics as _metrics

SPACE = tu.Space.create()
BASE = fj.preset("paper")
SHORT = fj.Config(fractional="soe", horizon=0.3, t_c=0.1, t_p=0.2, t_steady=0.25)


def test_chatter_is_the_total_variation_of_u_per_second():
    """sum |u_k - u_(k-1)| / t_f over the samples added (the first sample adds nothing)."""
    u = [0.5, 1.5, -1.0, 2.0, 2.0]  # |1| + |-2.5| + |3| + 0 = 6.5
    sums = _metrics.init_sums(jnp.float64)
    for k, value in enumerate(u):
        sums = _metrics.accumulate(
            sums, active=True, k=jnp.int32(k), windows=(10, 0, 0), position_error_deg=0.0,
            force_error=0.0, u=jnp.float64(value), force=0.0, contact=0.0, v_sat=10.0,
        )  # fmt: skip
    # a padding sample (not active) adds nothing
    sums = _metrics.accumulate(
        sums, active=False, k=jnp.int32(5), windows=(10, 0, 0), position_error_deg=0.0,
        force_error=0.0, u=jnp.float64(-50.0), force=0.0, contact=0.0, v_sat=10.0,
    )  # fmt: skip
    m = _metrics.finalize(sums, 1e-3, 2.0, 1, False)
    assert float(m.chatter_V_per_s) == pytest.approx(6.5 / 2.0, rel=1e-15)


def test_chatter_of_a_run_equals_its_series_and_enters_the_objective():
    result = fj.simulate(BASE, SHORT)
    u = np.asarray(result.series.u)
    want = np.sum(np.abs(np.diff(u))) / SHORT.horizon
    assert float(result.metrics.chatter_V_per_s) == pytest.approx(want, rel=1e-12)
    z0 = SPACE.from_params(BASE)
    plain = tu.Objective(SPACE, SHORT, BASE)
    weighted = plain.replace(chatter_weight=0.01)
    J0, aux = plain.jitted.value(z0)
    J1, _ = weighted.jitted.value(z0)
    assert float(J1) == pytest.approx(float(J0) + 0.01 * want, rel=1e-12)
    assert float(aux["chatter_V_per_s"][0]) == pytest.approx(want, rel=1e-12)
    with pytest.raises(ValueError, match="chatter_weight = -1"):
        plain.replace(chatter_weight=-1.0)


def test_gradient_price_is_validated_and_overrides_the_model():
    objective = tu.Objective(SPACE, SHORT, BASE)
    assert objective.gradient_sims == tu.gradient_sims("forward", 1, 6)
    assert objective.replace(gradient_price=7).gradient_sims == 7
    for bad in (0, -3, 2.5, True):
        with pytest.raises(ValueError, match="gradient_price"):
            objective.replace(gradient_price=bad)


def test_priced_measures_once_per_machine_and_shape(tmp_path, monkeypatch):
    objective = tu.Objective(SPACE, SHORT, BASE)
    z0 = SPACE.from_params(BASE)
    calls = []

    def fake(obj, z, repeats=5, popsize=16):
        calls.append(obj.config.horizon)
        return {"simulation_s": 0.01, "gradient_s": 0.123, "sims": 13}

    monkeypatch.setattr("tuning._price.measure_price", fake)
    cache = tmp_path / "prices.json"
    first, record = tu.priced(objective, z0, cache=cache)
    assert first.gradient_sims == 13 and record["cached"] is False and calls == [0.3]
    again, record = tu.priced(objective, z0, cache=cache)
    assert again.gradient_sims == 13 and record["cached"] is True and len(calls) == 1
    # another shape of problem (its config) is measured again
    other = objective.replace(config=SHORT.replace(horizon=0.4))
    tu.priced(other, z0, cache=cache)
    assert calls == [0.3, 0.4] and len(json.loads(cache.read_text())) == 2
    # so is another population width (flexjax tune prices its searches' 48-wide calls)
    tu.priced(objective, z0, cache=cache, popsize=48)
    assert calls == [0.3, 0.4, 0.3] and len(json.loads(cache.read_text())) == 3
    assert tu.priced(objective, z0, cache=cache, popsize=48)[1]["cached"] is True
    # a damaged cache is measured again and rewritten, never trusted
    cache.write_text("{not json")
    _, record = tu.priced(objective, z0, cache=cache)
    assert record["cached"] is False and len(calls) == 4
    assert json.loads(cache.read_text())


def test_measured_price_is_the_ratio_of_the_timed_calls():
    objective = tu.Objective(SPACE, SHORT, BASE)
    z0 = SPACE.from_params(BASE)
    out = tu.measure_price(objective, z0, repeats=2)
    assert out["simulation_s"] > 0 and out["gradient_s"] > 0 and out["popsize"] == 16
    assert out["sims"] == max(int(np.ceil(out["gradient_s"] / out["simulation_s"])), 1)
    wide = tu.measure_price(objective, z0, repeats=1, popsize=np.int64(3))
    assert wide["popsize"] == 3 and wide["sims"] >= 1
    for bad in (0, True, 2.5):
        with pytest.raises(ValueError, match="popsize"):
            tu.measure_price(objective, z0, popsize=bad)
