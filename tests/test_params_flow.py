"""Tuned gains flow on: ``flexjax tune`` writes params files, ``--params FILE`` runs them in
the other commands, and ``flexjax tune --surface all`` tunes every surface into Table III."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

import flexjax as fj
import tuning as tu
from experiments import cli
from experiments.tune import command as tune
from experiments.tune import setup as tune_setup

# A short scenario (0.5 s, windows clipped to it) with gains that differ from Table II's.
HORIZON = dict(horizon=0.5, t_c=0.5, t_p=0.5, t_steady=0.5)
COMMANDS = ("simulate", "table3", "fig7", "fig8", "fig9", "fig10", "fig11", "fig12", "robustness")


def changed_params() -> fj.Params:
    preset = fj.preset("paper")
    return preset.replace(gains=preset.gains.replace(S_p=7.5, k_st=1.2, mu=0.95, L_free=12.0))


@pytest.fixture
def params_path(tmp_path, monkeypatch):
    """A params file of :func:`changed_params` for the PD surface over 0.5 s, in a working
    folder of its own."""
    monkeypatch.chdir(tmp_path)
    config = fj.Config(surface="pd", **HORIZON)
    data = {"params": fj.params_to_dict(changed_params()), "config": fj.config_to_dict(config)}
    return fj.write_json_atomic(tmp_path / "gains.json", data)


def metrics(params: fj.Params, config: fj.Config) -> dict:
    m = fj.simulate(params, config, series=False).metrics
    return {key: float(getattr(m, key)) for key in ("e_p_deg", "e_f_N", "rmse", "rmsv_V")}


def run_json(argv: list[str], path) -> dict:
    assert cli.main([*argv, "--json", str(path)]) == 0
    return json.loads(path.read_text())


# Point 1: what tune writes is what flexjax.load_json reads.
def test_tune_params_file_round_trips_through_load_json(tmp_path):
    space = tu.Space.create()
    base = fj.preset("paper")
    z = space.from_params(base) + np.linspace(-0.7, 0.9, space.dim)
    tuned = tune_setup.tuned_params(space, z, base)
    config = fj.Config(surface="pd_mu")
    path = tune_setup.write_params(tmp_path / "params_tuned.json", tuned, config)
    assert set(json.loads(path.read_text())) == {"params", "config"}
    params, loaded_config = fj.load_json(str(path))
    assert loaded_config == config
    values = space.values_float(z)
    gains = params.gains
    for name in ("S_p", "S_d", "mu", "k_s", "k_st"):
        assert float(getattr(gains, name)) == values[name], name
    assert float(gains.L_free) == float(gains.L_contact) == values["L"]
    assert fj.params_to_dict(params) == fj.params_to_dict(tuned)  # every other group too


@pytest.mark.slow
def test_tune_writes_a_params_file_per_method(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    argv = ["tune", "--budget", "40", "--n-held-out", "1", "--popsize", "4", "--quiet"]
    assert cli.main([*argv, "--out-dir", "t"]) == 0
    out = capsys.readouterr().out
    results = json.loads((tmp_path / "t" / "tune.json").read_text())
    assert set(results["params_files"]) == {"tuned", "cmaes", "random"}
    # the search's J is penalised for chattering by default; every set says if it chatters
    assert results["run"]["chatter_weight"] == 1e-3
    limit = results["chattering"]["limit_V_per_s"]
    assert limit == 2 * results["paper"]["chatter_V_per_s"]
    for m in ("paper", "tuned", "cmaes", "random"):
        assert results["chattering"][m] == (results[m]["chatter_V_per_s"] > limit), m
    for method, path in results["params_files"].items():
        assert path in out
        params, config = fj.load_json(path)
        assert config == fj.Config(surface="pd_mu")  # the exact, full-memory config
        tuned = results[method]["params"]
        for name in ("S_p", "S_d", "mu", "k_s", "k_st"):
            assert float(getattr(params.gains, name)) == tuned[name], (method, name)
        assert float(params.gains.L_free) == float(params.gains.L_contact) == tuned["L"]
    # Simulating the file reproduces the reported metrics, bit for bit.
    data = run_json(["simulate", "--params", "t/params_cmaes.json"], tmp_path / "s.json")
    for key in ("e_p_deg", "e_f_N", "rmse", "rmsv_V"):
        assert data["metrics"][key] == results["cmaes"][key], key
    assert data["run"]["params_file"] == "t/params_cmaes.json"


# Point 2: --params in the other commands.
def test_params_changes_simulate_as_the_same_gains_in_python(params_path, tmp_path):
    config = fj.Config(surface="pd", **HORIZON)
    expected = metrics(changed_params(), config)
    data = run_json(["simulate", "--params", str(params_path)], tmp_path / "a.json")
    assert {k: data["metrics"][k] for k in expected} == expected
    assert data["run"]["surface"] == "pd"  # the file's surface, --surface not given
    assert data["run"]["params_file"] == str(params_path)
    preset = run_json(["simulate", "--surface", "pd", "--horizon", "0.5"], tmp_path / "b.json")
    assert preset["metrics"]["e_p_deg"] != expected["e_p_deg"]  # the gains made a difference
    assert "params_file" not in preset["run"]
    # Options given win over the file; parameter options apply on top of its values.
    argv = ["simulate", "--k-st", "2", "--params", str(params_path), "--surface", "pid"]
    data = run_json(argv, tmp_path / "c.json")
    gains = changed_params().gains.replace(k_st=2.0)
    pid = metrics(changed_params().replace(gains=gains), config.replace(surface="pid"))
    assert {k: data["metrics"][k] for k in pid} == pid
    assert data["run"]["surface"] == "pid" and data["run"]["parameters"] == {"k_st": 2.0}


def test_given_options_win_over_the_file_in_any_order(params_path):
    def parse(*argv):
        return cli.build_parser([argv[0]]).parse_args(argv)

    f = str(params_path)
    args = parse("simulate", "--params", f)
    run = (args.surface, args.dtype, args.history, args.no_observer)
    assert run == ("pd", "float64", None, False)
    for argv in (("--surface", "pid", "--params", f), ("--params", f, "--surface", "pid")):
        assert parse("simulate", *argv).surface == "pid"
    args = parse("fig8", "--history", "500", "--params", f, "--no-observer")
    assert (args.surface, args.history, args.no_observer) == ("pd", 500, True)
    args = parse("table3", "--params", f)  # several surfaces: the file's is not used
    assert args.surfaces == ["pd", "pid", "pd_mu", "pi_lambda_d_mu"]
    assert not hasattr(args, "surface")
    assert not hasattr(parse("fig12", "--params", f), "no_observer")  # on and off by design
    # Without --params nothing changes.
    args = parse("simulate")
    run = (args.surface, args.dtype, args.history, args.params_file)
    assert run == ("pd_mu", "float64", None, None)


def test_table3_and_fig7_run_the_file_on_every_surface(params_path, tmp_path):
    config = fj.Config(surface="pd", **HORIZON)
    argv = ["table3", "--params", str(params_path), "--surfaces", "pd", "pid"]
    rows = run_json(argv, tmp_path / "t.json")
    assert list(rows) == ["pd", "pid"]
    for surface, row in rows.items():
        expected = metrics(changed_params(), config.replace(surface=surface))
        assert {k: row[k] for k in expected} == expected, surface
        assert row["params_file"] == str(params_path)
    out = tmp_path / "f7.png"
    argv = ["fig7", "--params", str(params_path), "--surfaces", "pd", "--out", str(out)]
    assert cli.main(argv) == 0
    with np.load(out.with_suffix(".npz")) as data:
        assert str(data["params_file"]) == str(params_path)
        assert data["t"].shape == (501,)  # the file's horizon


def test_figures_and_robustness_record_the_file(params_path, tmp_path):
    path = str(params_path)
    assert cli.main(["fig10", "--params", path, "--values", "10", "--out", "f10.png"]) == 0
    data = json.loads((tmp_path / "f10.json").read_text())
    assert data["run"]["params_file"] == path and data["run"]["surface"] == "pd"
    assert data["run"]["horizon_s"] == 0.5
    expected = metrics(changed_params(), fj.Config(surface="pd", **HORIZON))
    assert data["scenarios"][0]["e_p_deg"] == pytest.approx(expected["e_p_deg"], rel=1e-12)
    argv = ["robustness", "--params", path, "--n", "4", "--out", "r.json", "--no-progress"]
    assert cli.main(argv) == 0
    run = json.loads((tmp_path / "r.json").read_text())["run"]
    assert run["params_file"] == path and run["surface"] == "pd" and run["horizon_s"] == 0.5


BAD_FILES = {
    "missing.json": None,
    "text.json": "not json\n",
    "list.json": "[1, 2]",
    "key.json": '{"gains": {"mu": 0.5}}',
    "field.json": '{"params": {"gains": {"mass": 1.0}}}',
    "range.json": '{"params": {"gains": {"mu": 1.5}}}',
    "config.json": '{"config": {"surface": 3}}',
}


@pytest.fixture
def no_simulation(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("simulated despite a bad params file")

    for name in ("simulate", "simulate_batch", "simulate_vmap"):
        monkeypatch.setattr(fj, name, refuse)


@pytest.mark.parametrize("name", BAD_FILES)
@pytest.mark.parametrize("command", COMMANDS)
def test_bad_params_file_is_one_line_and_exit_code_2(
    command, name, tmp_path, monkeypatch, no_simulation, capsys
):
    monkeypatch.chdir(tmp_path)
    if BAD_FILES[name] is not None:
        (tmp_path / name).write_text(BAD_FILES[name])
    capsys.readouterr()
    assert cli.main([command, "--params", name]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert err.startswith(f"flexjax {command}: error: argument --params: {name}: "), err
    assert sorted(p.name for p in tmp_path.iterdir()) == ([] if BAD_FILES[name] is None else [name])


def test_tune_checks_its_params_files_before_tuning(tmp_path, monkeypatch, capsys):
    def refuse(*args, **kwargs):
        raise AssertionError("tuned despite an unwritable params file")

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(tu, "optimize", refuse)
    for argv, name in (
        (["tune"], "params_random.json"),
        (["tune", "--surface", "all"], "params_pid.json"),
    ):
        (tmp_path / "d" / name).mkdir(parents=True)
        capsys.readouterr()
        assert cli.main([*argv, "--out-dir", "d"]) == 2
        err = capsys.readouterr().err.strip()
        assert f"--out-dir ({name}) d/{name}" in err and len(err.splitlines()) == 1, err
        (tmp_path / "d" / name).rmdir()


def test_tune_budget_default_per_run():
    parser = cli.build_parser(["tune"])
    assert tune.options_from_args(parser.parse_args(["tune"])).budget == 1024
    assert tune.options_from_args(parser.parse_args(["tune", "--surface", "all"])).budget == 512
    args = parser.parse_args(["tune", "--surface", "all", "--budget", "70"])
    assert tune.options_from_args(args).budget == 70


# Point 3: tune --surface all.
PAPER_E_P = {"pd": 0.2641, "pid": 0.2849, "pd_mu": 0.2673, "pi_lambda_d_mu": 0.2849}
PAPER_RMSV = {"pd": 2.0839, "pid": 2.0436, "pd_mu": 2.0799, "pi_lambda_d_mu": 2.0568}
NO_MU = {"pd", "pid"}


@pytest.mark.slow
def test_tune_every_surface_writes_table3_with_the_papers_numbers(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    argv = ["tune", "--surface", "all", "--budget", "40", "--popsize", "4"]
    assert cli.main([*argv, "--out-dir", "a", "--quiet"]) == 0
    out = capsys.readouterr().out
    data = json.loads((tmp_path / "a" / "table3_tuned.json").read_text())
    rows = data["rows"]
    assert [row["surface"] for row in rows] == list(PAPER_E_P)
    with open(tmp_path / "a" / "table3_tuned.csv", newline="") as fh:
        assert [row["surface"] for row in csv.DictReader(fh)] == list(PAPER_E_P)
    for row in rows:
        s = row["surface"]
        assert row["e_p_deg_paper"] == PAPER_E_P[s] and row["rmsv_V_paper"] == PAPER_RMSV[s]
        assert row["n_sims"] <= 40 and row["status_tuned"] == "ok"
        assert row["J_tuned"] <= row["J_table2"], s  # the search keeps the best point seen
        values = data["tuned"][s]["values"]
        assert ("mu" in values) == (s not in NO_MU), s
        assert ("S_i" in values) == (s in ("pid", "pi_lambda_d_mu")), s
        assert ("lam" in values) == (s == "pi_lambda_d_mu"), s
        params, config = fj.load_json(data["params_files"][s])
        assert config == fj.Config(surface=s)
        for name, value in values.items():
            field = "L_free" if name == "L" else name
            assert float(getattr(params.gains, field)) == value, (s, name)
        assert data["params_files"][s] in out
    assert "0.2641" in out and "PI^lambda D^mu" in out
    # Table II's column is flexjax table3's; the tuned column is the params file's.
    table = run_json(["table3", "--surfaces", "pd"], tmp_path / "t2.json")
    assert rows[0]["e_p_deg_table2"] == table["pd"]["e_p_deg"]
    argv = ["table3", "--surfaces", "pd", "--params", "a/params_pd.json"]
    table = run_json(argv, tmp_path / "tuned.json")
    assert rows[0]["e_p_deg_tuned"] == table["pd"]["e_p_deg"]
    assert rows[0]["rmsv_V_tuned"] == table["pd"]["rmsv_V"]
