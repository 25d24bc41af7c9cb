"""Bad input gets a clear ValueError at construction, naming the field, value and range."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import flexjax as fj

# (constructor, kwargs, words the message must contain)
BAD_PARAMS = [
    ("negative mass", fj.Plant, dict(m=-0.01), ["Plant.m", "-0.01", "(0, inf)"]),
    ("zero mass", fj.Plant, dict(m=0.0), ["Plant.m", "0.0", "(0, inf)"]),
    ("zero length", fj.Plant, dict(l=0.0), ["Plant.l", "(0, inf)"]),
    ("negative length", fj.Plant, dict(l=-1.0), ["Plant.l", "-1.0"]),
    ("zero inertia", fj.Plant, dict(J=0.0), ["Plant.J", "(0, inf)"]),
    ("zero link stiffness", fj.Plant, dict(K1=0.0), ["Plant.K1"]),
    ("negative cubic stiffness", fj.Plant, dict(K3=-1.0), ["Plant.K3", "[0, inf)"]),
    ("zero gear ratio", fj.Plant, dict(n=0.0), ["Plant.n"]),
    ("zero motor constant", fj.Plant, dict(K=0.0), ["Plant.K"]),
    ("negative viscous friction", fj.Plant, dict(v=-1e-3), ["Plant.v", "[0, inf)"]),
    ("negative Coulomb friction", fj.Plant, dict(gamma_c=-0.01), ["Plant.gamma_c"]),
    ("negative link damping", fj.Plant, dict(xi=-0.1), ["Plant.xi"]),
    ("negative gravity", fj.Plant, dict(g=-9.8), ["Plant.g"]),
    ("zero saturation voltage", fj.Plant, dict(v_sat=0.0), ["Plant.v_sat"]),
    ("negative environment stiffness", fj.Environment, dict(k_e=-5.0), ["Environment.k_e"]),
    ("negative environment damping", fj.Environment, dict(v_e=-1.0), ["Environment.v_e"]),
    ("wall angle beyond pi", fj.Environment, dict(theta_c=4.0), ["Environment.theta_c"]),
    ("zero desired force", fj.Impedance, dict(F_d=0.0), ["Impedance.F_d"]),
    ("zero hypothetical stiffness", fj.Impedance, dict(k_e_star=0.0), ["Impedance.k_e_star"]),
    ("negative threshold", fj.Impedance, dict(threshold=-0.1), ["Impedance.threshold"]),
    ("mu above one", fj.Gains, dict(mu=1.5), ["Gains.mu", "1.5", "(0, 1]"]),
    ("mu zero", fj.Gains, dict(mu=0.0), ["Gains.mu", "(0, 1]"]),
    ("lambda negative", fj.Gains, dict(lam=-0.2), ["Gains.lam"]),
    ("zero S_d", fj.Gains, dict(S_d=0.0), ["Gains.S_d"]),
    ("negative S_p", fj.Gains, dict(S_p=-1.0), ["Gains.S_p"]),
    ("zero k_s", fj.Gains, dict(k_s=0.0), ["Gains.k_s"]),
    ("negative observer gain", fj.Gains, dict(L_free=-1.0), ["Gains.L_free"]),
    ("phi not positive", fj.Gains, dict(phi=0.0), ["Gains.phi", "(0, inf)"]),
    ("NaN value", fj.Plant, dict(m=float("nan")), ["Plant.m", "nan", "finite"]),
    ("infinite value", fj.Environment, dict(k_e=math.inf), ["Environment.k_e", "inf"]),
    ("string value", fj.Gains, dict(mu="0.9"), ["Gains.mu", "'0.9'", "not a number"]),
    ("bool value", fj.Gains, dict(S_p=True), ["Gains.S_p", "True"]),
    ("complex value", fj.Gains, dict(S_p=1 + 2j), ["Gains.S_p", "complex"]),
    ("2-D array", fj.Plant, dict(m=np.ones((2, 2))), ["Plant.m", "(2, 2)", "1-D"]),
    ("bad element of a batch", fj.Plant, dict(m=np.array([0.04, -0.01])), ["element 1"]),
    ("empty batch", fj.Plant, dict(m=np.array([])), ["Plant.m", "empty batch"]),
    ("empty list", fj.Gains, dict(mu=[]), ["Gains.mu", "empty batch"]),
    ("string in a list", fj.Plant, dict(m=[0.04, "a"]), ["Plant.m", "element 1 = 'a'"]),
    ("bool in a list", fj.Plant, dict(m=[True]), ["Plant.m", "element 0 = True"]),
    ("None in a list", fj.Plant, dict(m=[0.04, None]), ["Plant.m", "element 1 = None"]),
    ("nested list", fj.Plant, dict(m=[[0.04], [0.05]]), ["Plant.m", "element 0 = [0.04]"]),
    ("NaN in a list", fj.Plant, dict(m=[0.04, math.nan]), ["Plant.m", "nan", "element 1"]),
    ("bad element of a list", fj.Gains, dict(mu=[0.5, 1.5]), ["Gains.mu", "1.5", "element 1"]),
    ("array of strings", fj.Plant, dict(m=np.array(["a"])), ["Plant.m", "dtype <U1"]),
]


@pytest.mark.parametrize("label,cls,kwargs,words", BAD_PARAMS, ids=[b[0] for b in BAD_PARAMS])
def test_bad_parameter_is_named(label, cls, kwargs, words):
    with pytest.raises(ValueError) as info:
        cls(**kwargs)
    for word in words:
        assert word in str(info.value), (word, str(info.value))


BAD_CONFIGS = [
    ("step not dividing horizon", dict(dt=0.0007), ["Config.horizon", "Config.dt"]),
    ("zero step", dict(dt=0.0), ["Config.dt"]),
    ("negative horizon", dict(horizon=-1.0), ["Config.horizon"]),
    ("zero history", dict(history_length=0), ["Config.history_length", "[1, 10001]"]),
    ("negative history", dict(history_length=-5), ["Config.history_length"]),
    ("history longer than the run", dict(history_length=20000), ["20000", "[1, 10001]"]),
    ("float history", dict(history_length=100.0), ["Config.history_length"]),
    ("unknown surface", dict(surface="pdd"), ["Config.surface", "'pdd'", "pi_lambda_d_mu"]),
    ("unknown dtype", dict(dtype="float16"), ["Config.dtype", "float32"]),
    ("unknown method", dict(fractional="fft"), ["Config.fractional"]),
    ("observer not a bool", dict(observer=1), ["Config.observer"]),
    ("unknown switch value", dict(impedance_angle="motor"), ["Config.impedance_angle"]),
    ("window past horizon", dict(horizon=2.0), ["Config.t_c", "set t_c"]),
    ("negative smoothing width", dict(friction_width=-0.1), ["Config.friction_width"]),
    ("zero block", dict(block_size=0), ["Config.block_size"]),
    ("unknown integration", dict(integration="euler"), ["Config.integration", "'hybrid'"]),
    ("zero substeps", dict(substeps=0), ["Config.substeps", "[1, 4096]"]),
    ("float substeps", dict(substeps=2.0), ["Config.substeps"]),
]


@pytest.mark.parametrize("label,kwargs,words", BAD_CONFIGS, ids=[b[0] for b in BAD_CONFIGS])
def test_bad_config_is_named(label, kwargs, words):
    with pytest.raises(ValueError) as info:
        fj.Config(**kwargs)
    for word in words:
        assert word in str(info.value), (word, str(info.value))


def test_unknown_preset_and_config_field():
    with pytest.raises(ValueError, match=r"unknown preset 'papr'.*\['paper'\]"):
        fj.preset("papr")
    with pytest.raises(ValueError, match="no field"):
        fj.Config().replace(surfce="pd")
    with pytest.raises(ValueError, match=r"Gains has no field"):
        fj.Gains().replace(Sp=1.0)


def test_wrong_types_in_params_container():
    with pytest.raises(ValueError, match="Params.plant .* must be a flexjax.Plant"):
        fj.Params(plant=fj.Environment())
    with pytest.raises(ValueError, match="must be a flexjax.Params"):
        fj.simulate({"plant": {}}, fj.Config())


def test_lyapunov_conditions_on_request():
    fj.check_lyapunov(fj.Gains())  # Table II satisfies (46)
    with pytest.raises(ValueError, match=r"Gains.k_s = 0.5 .*\(46\).*k_s > 0.5"):
        fj.check_lyapunov(fj.Gains(k_s=0.5))
    with pytest.raises(ValueError, match=r"Gains.L_contact = 1.0 .*L_contact > 1"):
        fj.check_lyapunov(fj.Gains(L_contact=1.0))


def test_batch_errors():
    base = fj.preset("paper")
    with pytest.raises(ValueError, match=r"low <= high"):
        fj.sample(base, {"k_e": (1000.0, 10.0)}, n=4)
    with pytest.raises(ValueError, match=r"needs low > 0"):
        fj.sample(base, {"k_e": (0.0, 10.0, "log")}, n=4)
    with pytest.raises(ValueError, match=r"'gaussian'"):
        fj.sample(base, {"k_e": (1.0, 10.0, "gaussian")}, n=4)
    with pytest.raises(ValueError, match=r"n = 0"):
        fj.sample(base, {"k_e": (1.0, 10.0)}, n=0)
    with pytest.raises(ValueError, match=r"unknown parameter 'stiffness'"):
        fj.grid(base, {"stiffness": [1.0, 2.0]})
    with pytest.raises(ValueError, match=r"Plant has no field 'mass'"):
        fj.grid(base, {"plant.mass": [1.0, 2.0]})
    with pytest.raises(ValueError, match=r"Plant.m = -1.0"):
        fj.grid(base, {"plant.m": [0.04, -1.0]})
    with pytest.raises(ValueError, match=r"simulate_batch"):
        fj.simulate(base.replace(plant=base.plant.replace(m=np.array([0.04, 0.05]))))
    with pytest.raises(ValueError, match=r"chunk_size = 0"):
        fj.simulate_batch(fj.grid(base, {"k_e": [10.0, 20.0]}), chunk_size=0)


def test_json_config_errors(tmp_path):
    path = tmp_path / "run.json"
    path.write_text(json.dumps({"params": {"plant": {"mass": 0.05}}}))
    with pytest.raises(ValueError, match=r"unknown field\(s\) \['mass'\]"):
        fj.load_json(str(path))
    path.write_text(json.dumps({"config": {"surface": "pd", "dt": "1e-3"}}))
    with pytest.raises(ValueError, match=r"Config.dt = '1e-3' has type str"):
        fj.load_json(str(path))
    path.write_text(json.dumps({"settings": {}}))
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['settings'\]"):
        fj.load_json(str(path))
    path.write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        fj.load_json(str(path))
    path.write_text(json.dumps({"params": {"gains": {"mu": 0.95}}, "config": {"surface": "pd"}}))
    params, config = fj.load_json(str(path))
    assert float(params.gains.mu) == 0.95 and config.surface == "pd"
    # round trip
    again = fj.params_from_dict(fj.params_to_dict(params))
    assert fj.params_to_dict(again) == fj.params_to_dict(params)
    assert fj.config_from_dict(fj.config_to_dict(config)) == config


def test_float64_without_x64_is_a_clear_error():
    code = (
        "import flexjax as fj\n"
        "try:\n"
        "    fj.simulate(fj.preset('paper'), fj.Config())\n"
        "except ValueError as e:\n"
        "    print('ERR', e)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert "ERR Config.dtype = 'float64' needs 64-bit JAX" in out.stdout, out.stderr[-2000:]


# Property: any physically valid parameter set is accepted and simulates to finite metrics
# with an explicit status (a diverging draw is frozen and flagged, never NaN).
valid = st.fixed_dictionaries(
    {
        "m": st.floats(0.02, 0.08),
        "v": st.floats(0.0, 3e-3),
        "gamma_c": st.floats(0.0, 0.05),
        "k_e": st.floats(1.0, 3000.0),
        "v_e": st.floats(0.0, 20.0),
        "k_e_star": st.floats(0.3, 200.0),
        "mu": st.floats(0.05, 1.0),
        "k_st": st.floats(0.0, 5.0),
        "S_p": st.floats(0.0, 50.0),
    }
)
SHORT = fj.Config(surface="pd_mu", horizon=4.0, t_c=3.0, t_p=3.5, t_steady=3.8, history_length=500)


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(valid)
def test_valid_parameters_give_finite_metrics_or_a_status(values):
    params = fj._batch.scenarios.set_values(fj.preset("paper"), values)
    metrics = fj.simulate(params, SHORT, series=False).metrics
    assert int(metrics.status) in (fj.OK, fj.SATURATED, fj.DIVERGED)
    for name in ("e_p_deg", "e_f_N", "rmse", "rmsv_V", "f_steady_N", "u_max_V"):
        assert np.isfinite(float(getattr(metrics, name))), name
    t_contact = float(metrics.t_contact_s)
    assert np.isnan(t_contact) or 0.0 <= t_contact <= SHORT.horizon
