"""``flexjax identify`` (the identification issue; the reliability pass, item 8): every bad
input is one line and exit 2 before any fit, Ctrl-C keeps the best point and exits 130, two
runs cannot share an --out-dir; (slow) a whole run writes what the issue names and its
identified.json is a params file the other commands read."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

import flexjax as fj
from experiments import cli


@pytest.fixture
def no_fit(monkeypatch):
    def fitted(*args, **kwargs):
        raise AssertionError("a fit started before the error")

    monkeypatch.setattr(fj, "identify", fitted)


def _write(path, n=300, dt=1e-3):
    t = np.arange(n) * dt
    fj.write_trace(path, fj.Trace(t=t, u=0.2 * np.sin(7 * t), theta_l=0 * t, gamma_l=0 * t))
    return path


def _run(argv, capsys):
    code = cli.main(["identify", *map(str, argv)])
    err = capsys.readouterr().err.strip().splitlines()
    return code, err


def _one_line(code, err, *needles):
    assert code == 2
    assert len(err) == 1 and "Traceback" not in err[0], err
    for needle in needles:
        assert needle in err[0], (needle, err[0])


def test_no_trace(tmp_path, no_fit, capsys):
    _one_line(*_run(["--out-dir", tmp_path / "o"], capsys), "no trace to fit")
    assert not (tmp_path / "o").exists()


def test_malformed_trace_names_file_row_and_column(tmp_path, no_fit, capsys):
    path = _write(tmp_path / "log.csv")
    lines = path.read_text().splitlines()
    cells = lines[41].split(",")
    cells[2] = "nan"
    lines[41] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")
    _one_line(*_run(["--open-loop", path, "--out-dir", tmp_path / "o"], capsys),
              str(path), "row 42", "theta_l")  # fmt: skip
    assert not (tmp_path / "o").exists()


def test_trace_of_another_sample_time(tmp_path, no_fit, capsys):
    path = _write(tmp_path / "slow.csv", dt=2e-3)
    _one_line(*_run(["--open-loop", path, "--out-dir", tmp_path / "o"], capsys),
              "slow.csv", "sample time 0.002", "Config.dt = 0.001")  # fmt: skip


def test_closed_loop_trace_shorter_than_the_history(tmp_path, no_fit, capsys):
    path = _write(tmp_path / "c.csv")
    params = tmp_path / "p.json"
    fj.write_json_atomic(
        params,
        {
            "params": fj.params_to_dict(fj.preset("paper")),
            "config": fj.config_to_dict(fj.Config(history_length=1000)),
        },
    )
    _one_line(*_run(["--closed-loop", path, "--params", params, "--out-dir", tmp_path / "o"],
                    capsys), "c.csv", "shorter than Config.history_length = 1000")  # fmt: skip


@pytest.mark.parametrize(
    "free, needle",
    [(["plant.Jx"], "Jx"), (["plant.J", "plant.J"], "twice"), (["gains.k_s"], "gains"),
     (["plant.name"], "plant.name")],
)  # fmt: skip
def test_bad_free(tmp_path, free, needle, no_fit, capsys):
    path = _write(tmp_path / "log.csv")
    _one_line(*_run(["--open-loop", path, "--free", *free, "--out-dir", tmp_path / "o"], capsys),
              needle)  # fmt: skip


@pytest.mark.parametrize(
    "argv, needle",
    [(["--noise", "gamma_l"], "CHANNEL=SIGMA"), (["--noise", "gamma_l=-1"], "gamma_l=-1"),
     (["--range", "environment.k_e=10"], "NAME=LOW:HIGH"), (["--scan-points", "1"], "1"),
     (["--noise", "torque=0.1"], "torque")],
)  # fmt: skip
def test_bad_options(tmp_path, argv, needle, no_fit, capsys):
    path = _write(tmp_path / "log.csv")
    _one_line(*_run(["--open-loop", path, *argv, "--out-dir", tmp_path / "o"], capsys), needle)


def test_a_held_out_dir_is_refused(tmp_path, no_fit, capsys):
    path = _write(tmp_path / "log.csv")
    out = tmp_path / "o"
    code = ("import sys, time, flexjax as fj\nwith fj.hold_folder(sys.argv[1]):\n"
            "    print('held', flush=True)\n    time.sleep(60)\n")  # fmt: skip
    with subprocess.Popen([sys.executable, "-c", code, str(out)], stdout=subprocess.PIPE,
                          text=True) as holder:  # fmt: skip
        try:
            assert holder.stdout.readline().strip() == "held"
            _one_line(*_run(["--open-loop", path, "--out-dir", out], capsys), "in use", str(out))
            assert sorted(p.name for p in out.iterdir()) == [".flexjax.lock"]
        finally:
            holder.kill()


@pytest.mark.slow
def test_ctrl_c_keeps_the_best_point_and_exits_130(tmp_path, monkeypatch, capsys):
    """Ctrl-C in the third LM iteration: identify.json records the point reached, marked
    interrupted, identified.json is a params file, the exit code is 130."""
    from flexjax._identify import fit as fit_module

    steps = {"n": 0}
    real = fit_module.levenberg_marquardt

    def interrupted(*args, on_step=None, **kwargs):
        def step(s):
            steps["n"] += 1
            if steps["n"] == 3:
                raise KeyboardInterrupt
            if on_step is not None:
                on_step(s)

        return real(*args, on_step=step, **kwargs)

    monkeypatch.setattr(fit_module, "levenberg_marquardt", interrupted)
    from experiments.identify.truth import reference_traces, true_arm

    _, opened, _ = reference_traces(true_arm(2), 2, horizon=1.0)
    path = tmp_path / "open.csv"
    fj.write_trace(path, opened.trace)
    out = tmp_path / "o"
    code = cli.main(["identify", "--open-loop", str(path), "--free", "plant.J", "plant.v",
                     "--out-dir", str(out)])  # fmt: skip
    assert code == 130
    record = json.loads((out / "identify.json").read_text())
    assert record["interrupted"] is True
    assert set(record["parameters"]) == {"plant.J", "plant.v"}
    params, _ = fj.load_json(out / "identified.json")
    assert float(params.plant.J) == pytest.approx(record["parameters"]["plant.J"]["estimate"])
    assert not (out / ".flexjax.lock").exists()


@pytest.mark.slow
def test_a_whole_run_writes_what_the_issue_names(tmp_path):
    out = tmp_path / "id"
    run = subprocess.run([sys.executable, "-m", "experiments", "identify", "--synthetic", "3",
                          "--out-dir", str(out)], capture_output=True, text=True)  # fmt: skip
    assert run.returncode == 0, run.stderr
    record = json.loads((out / "identify.json").read_text())
    for name, p in record["parameters"].items():
        assert set(p) >= {"estimate", "std_error", "ci95", "start"}, name
        assert p["ci95"][0] < p["estimate"] < p["ci95"][1]
        truth = record["truth"][name]
        assert abs(p["estimate"] - truth) <= 4 * p["std_error"], name
    assert len(record["correlation"]["matrix"]) == 8
    assert [t["kind"] for t in record["traces"]] == ["closed", "open"]
    assert record["validation"][0]["fit_percent"]["gamma_l"] >= 95.0
    for name in ("fit_1_closed.png", "fit_2_open.png", "fit_3_open_validation.png",
                 "estimates.png", "traces/closed_loop.csv"):  # fmt: skip
        assert (out / name).stat().st_size > 0, name
    params = str(out / "identified.json")
    sim = subprocess.run([sys.executable, "-m", "experiments", "simulate", "--params", params],
                         capture_output=True, text=True)  # fmt: skip
    assert sim.returncode == 0, sim.stderr
    arm = fj.load_identified(out)  # what flexjax tune --identified reads
    batch = arm.sample(4000, seed=1)
    for name, p in record["parameters"].items():
        draws = np.asarray(batch.values[name])
        assert abs(np.median(draws) / p["estimate"] - 1) < 5 * p["std_error"] / p["estimate"]
        assert np.std(np.log(draws)) == pytest.approx(p["std_error"] / p["estimate"], rel=0.1)


@pytest.mark.parametrize(
    "argv, needle",
    [(["--identified", "NOWHERE"], "--mode robust"),
     (["--mode", "robust", "--identified", "NOWHERE"], "identify.json: not found"),
     (["--mode", "robust", "--identified", "X", "--params", "Y"], "one of them")],
)  # fmt: skip
def test_tune_identified_errors(tmp_path, monkeypatch, argv, needle, capsys):
    monkeypatch.chdir(tmp_path)
    code = cli.main(["tune", *argv, "--out-dir", str(tmp_path / "t")])
    err = capsys.readouterr().err.strip().splitlines()
    _one_line(code, err, needle)
    assert not (tmp_path / "t").exists()


def test_load_identified_refuses_a_foreign_file(tmp_path):
    (tmp_path / "identify.json").write_text('{"covariance_z": {"names": ["plant.J"]}}')
    fj.write_json_atomic(tmp_path / "identified.json",
                         {"params": fj.params_to_dict(fj.preset("paper"))})  # fmt: skip
    with pytest.raises(ValueError, match=r"identify\.json: not an identify\.json"):
        fj.load_identified(tmp_path)
