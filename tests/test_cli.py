"""The ``flexjax`` command line: Table III's JSON and the acceptance criteria of SPEC
(contact at about 3 s, F_d = 20 N regulated, no saturation), Fig. 7, simulate, bad values."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from experiments import cli, common

SURFACES = ["pd", "pid", "pd_mu", "pi_lambda_d_mu"]
KEYS = {"e_p_deg", "e_f_N", "rmse", "rmsv_V", "t_contact_s", "f_steady_N", "u_max_V", "status",
        "chatter_V_per_s"}  # fmt: skip
ROOT = Path(__file__).resolve().parents[1]


def check_table3(path: Path) -> None:
    """Exact JSON shape, and the acceptance criteria (SPEC, "What to expect") per row."""
    rows = json.loads(path.read_text())
    assert list(rows) == SURFACES
    for surface, row in rows.items():
        assert set(row) == KEYS | {"horizon_s", "dt_s", "paper_setting"}, surface
        assert (row["horizon_s"], row["dt_s"], row["paper_setting"]) == (10.0, 0.001, True)
        for key in KEYS - {"status"}:
            assert type(row[key]) is float, (surface, key)
        assert row["status"] == "ok", surface
        assert abs(row["t_contact_s"] - 3.0) <= 0.02, (surface, row["t_contact_s"])
        assert abs(row["f_steady_N"] - 20.0) <= 0.2, (surface, row["f_steady_N"])
        assert row["u_max_V"] < 10.0, (surface, row["u_max_V"])
        assert row["rmse"] == pytest.approx(row["e_p_deg"] + row["e_f_N"], rel=1e-12)


@pytest.fixture(scope="module")
def table3_run(tmp_path_factory):
    path = tmp_path_factory.mktemp("table3") / "table3.json"
    code = cli.main(["table3", "--json", str(path)])
    return code, path


def test_table3_json_in_process(table3_run, capsys):
    code, path = table3_run
    assert code == 0
    check_table3(path)


def test_table3_prints_paper_values(table3_run, capsys, tmp_path):
    # The module fixture has compiled the four surfaces: this rerun costs ~1 s.
    assert cli.main(["table3", "--surfaces", "pd", "pd_mu"]) == 0
    out = capsys.readouterr().out
    assert "0.2641" in out and "0.2673" in out  # the paper's e_p of PD and PD^mu
    assert "PD^mu" in out


@pytest.mark.slow
def test_table3_console_script(tmp_path):
    """The installed entry point (pyproject's [project.scripts]) in a fresh process."""
    script = Path(sys.executable).with_name("flexjax")
    script = str(script) if script.exists() else shutil.which("flexjax")
    assert script, "console script 'flexjax' not installed: run pip install -e ."
    path = tmp_path / "out" / "table3.json"
    # Beside this process's JAX, which may hold most of an accelerator's memory.
    env = {**os.environ, "XLA_PYTHON_CLIENT_PREALLOCATE": "false"}
    proc = subprocess.run(
        [script, "table3", "--json", str(path)],
        capture_output=True, text=True, timeout=300, cwd=tmp_path, env=env,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "PI^lambda D^mu" in proc.stdout
    check_table3(path)


def test_fig7_writes_png_and_npz(tmp_path):
    import numpy as np

    out = tmp_path / "figs" / "fig7.png"
    # Two surfaces keep the test short; the full figure is the same code with four.
    assert cli.main(["fig7", "--out", str(out), "--surfaces", "pd", "pid"]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert out.stat().st_size > 20_000
    with np.load(out.with_suffix(".npz")) as data:  # closed: no unraisable ResourceWarning
        assert list(data["surfaces"]) == ["pd", "pid"]
        assert data["t"].shape == data["pd__F_e_N"].shape == (10_001,)
    assert not list(tmp_path.glob("figs/.*.tmp"))  # atomic writes leave no temporary file


def test_simulate_json(table3_run, tmp_path, capsys):
    path = tmp_path / "sim.json"
    code = cli.main(
        ["simulate", "--surface", "pd", "--k-e", "150", "--L", "5", "--json", str(path)]
    )
    assert code == 0
    data = json.loads(path.read_text())
    assert data["run"]["surface"] == "pd"
    assert data["run"]["parameters"] == {"k_e": 150.0, "L": 5.0}
    assert set(data["metrics"]) == KEYS | {"n_saturated"}
    assert data["metrics"]["status"] == "ok"
    assert "steady force" in capsys.readouterr().out


def test_simulate_plot(tmp_path, capsys):
    # Same compiled loop as the PD run of the fig7 test above (series on).
    out = tmp_path / "run.png"
    assert cli.main(["simulate", "--surface", "pd", "--plot", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert out.stat().st_size > 20_000


def test_short_horizon_clips_metric_windows():
    config = common.make_config("pd", horizon=2.0)
    assert (config.horizon, config.t_c, config.t_p, config.t_steady) == (2.0, 2.0, 2.0, 2.0)
    assert common.make_config("pd", horizon=12.0).t_steady == 8.0


@pytest.mark.parametrize(
    "argv, field",
    [
        (["simulate", "--mu", "1.5"], "Gains.mu"),
        (["simulate", "--surface", "foo"], "Config.surface"),
        (["simulate", "--k-e", "-1"], "Environment.k_e"),
        (["simulate", "--history", "0"], "Config.history_length"),
        (["table3", "--dtype", "float16"], "Config.dtype"),
        (["fig7", "--surfaces", "pd", "bar"], "Config.surface"),
    ],
)
def test_bad_value_exits_2_naming_the_field(argv, field, capsys):
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert field in err and "allowed" in err, err
    assert "Traceback" not in err


def test_bad_usage_exits_2(capsys):
    assert cli.main(["simulate", "--mu", "abc"]) == 2
    assert "--mu" in capsys.readouterr().err
    assert cli.main([]) == 2
    assert cli.main(["nope"]) == 2


def test_subcommand_registry():
    """Every registered subcommand parses with defaults and has help."""
    parser = cli.build_parser()
    for name, command in cli.COMMANDS.items():
        assert command.help
        assert parser.parse_args([name]).command == name


def _fresh_python(code: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "XLA_PYTHON_CLIENT_PREALLOCATE": "false"}
    env.pop("MPLBACKEND", None)
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=ROOT, env=env
    )


def test_command_modules_import_neither_cli_nor_a_backend():
    """A notebook may import any command module: none imports the CLI or picks a backend."""
    paper = "table3 fig7 fig8 fig9 fig10 fig11 fig12 figures"
    modules = [f"experiments.paper.{name}" for name in paper.split()]
    modules += [f"experiments.{name}" for name in "simulate robustness plotting style".split()]
    proc = _fresh_python(
        "import importlib, sys, matplotlib\n"
        f"for name in {modules!r}:\n"
        "    module = importlib.import_module(name)\n"
        "    assert not hasattr(module, 'main'), name\n"
        "assert 'experiments.cli' not in sys.modules\n"
        "assert matplotlib.rcParams._get_backend_or_none() is None\n"
    )
    assert proc.returncode == 0, proc.stderr


def test_help_lists_every_command_and_imports_none():
    proc = _fresh_python(
        "import sys\n"
        "from experiments import cli\n"
        "assert cli.main(['--help']) == 0\n"
        "loaded = [c.module for c in cli.COMMANDS.values() if c.module in sys.modules]\n"
        "assert not loaded, loaded\n"
    )
    assert proc.returncode == 0, proc.stderr
    for name, command in cli.COMMANDS.items():
        assert f"    {name}" in proc.stdout and command.help in proc.stdout


def test_python_dash_m_experiments():
    proc = subprocess.run(
        [sys.executable, "-m", "experiments", "fig9", "--help"],
        capture_output=True, text=True, timeout=300, cwd=ROOT,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("usage: flexjax fig9")
    text = " ".join(proc.stdout.split())
    assert "--values X [X ...]" in text and "(default: 0.1 0.3 1 3 10)" in text
