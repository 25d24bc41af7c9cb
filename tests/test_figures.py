"""The robustness figures (Figs. 8-12) and the Monte Carlo report: each writes a PNG and a
JSON of exactly the documented shape, statuses are names, diverged scenarios are counted
and kept out of the statistics.

Kept short: the cheap PD surface, a 4 s horizon (contact at 3 s) and four scenarios for
Figs. 8-11 (every sweep batches the same leaves, so those four share one compiled loop);
the Monte Carlo run uses the full 10 s, where k_e* < 1 diverges.
"""

from __future__ import annotations

import csv
import json
import math

import pytest

from experiments import cli, robustness, sweep
from experiments.paper import fig9, fig10, fig11, fig12, figures

PNG = b"\x89PNG\r\n\x1a\n"
STATUSES = {"ok", "saturated", "diverged"}
FAST = dict(surface="pd", horizon=4.0)
METRIC_FLOATS = ("e_p_deg", "e_f_N", "rmse", "rmsv_V", "f_steady_N", "u_max_V")


def check_png(path) -> None:
    data = path.read_bytes()
    assert data[:8] == PNG, path
    assert len(data) > 20_000, path


def check_claims(claims) -> None:
    assert claims, "no claims"
    for c in claims:
        assert set(c) == {"claim", "holds", "measured"}
        assert type(c["claim"]) is str and type(c["measured"]) is str
        assert type(c["holds"]) is bool


def check_rows(rows, swept, extra=()) -> None:
    """``swept``: the leading columns, {name: type} (float unless given)."""
    swept = swept if isinstance(swept, dict) else dict.fromkeys(swept, float)
    for row in rows:
        assert set(row) == {*swept, *sweep.ROW_KEYS, *extra}, set(row)
        for key, kind in swept.items():
            assert type(row[key]) is kind, key
        for key in extra:
            assert type(row[key]) is float, key
        for key in METRIC_FLOATS:
            assert type(row[key]) is float, key
        assert row["t_contact_s"] is None or type(row["t_contact_s"]) is float
        assert row["status"] in STATUSES
        assert row["outcome"] in sweep.OUTCOMES
        assert type(row["note"]) is str


def check_figure(out, json_path, swept, n, extra=()) -> dict:
    check_png(out)
    assert out.with_suffix(".npz").exists()
    data = json.loads(json_path.read_text())
    assert len(data["scenarios"]) == n
    check_rows(data["scenarios"], swept, extra)
    check_claims(data["claims"])
    assert not list(out.parent.glob(".*.tmp"))  # atomic writes leave no temporary file
    return data


def test_fig8_command_writes_png_json_and_verdicts(tmp_path, capsys):
    out = tmp_path / "figs" / "fig8.png"
    argv = ["fig8", "--out", str(out), "--surface", "pd", "--horizon", "4"]
    assert cli.main([*argv, "--values", "10", "30", "100", "1000"]) == 0
    data = check_figure(out, out.with_suffix(".json"), ["k_e"], 4)
    assert [r["k_e"] for r in data["scenarios"]] == [10.0, 30.0, 100.0, 1000.0]
    assert data["scenarios"][0]["outcome"] != "regulates"  # k_e = 10 settles low
    printed = capsys.readouterr().out
    verdicts = [line for line in printed.splitlines() if line.startswith("Fig. 8: paper claim")]
    assert len(verdicts) == len(data["claims"])
    assert all(": holds (" in v or ": does not hold (" in v for v in verdicts)


def test_fig9_json(tmp_path):
    out, path = tmp_path / "fig9.png", tmp_path / "elsewhere" / "fig9.json"
    figures.run_sweep_figure(fig9.SPEC, [0.1, 1.0, 3.0, 10.0], out=out, json_path=path, **FAST)
    check_figure(out, path, ["v_e"], 4)


def test_fig10_json_required_keys(tmp_path):
    out = tmp_path / "fig10.png"
    data = figures.run_sweep_figure(fig10.SPEC, [0.5, 3.0, 10.0, 30.0], out=out, **FAST)
    saved = check_figure(out, out.with_suffix(".json"), ["k_e_star"], 4)
    assert saved["scenarios"] == json.loads(json.dumps(data["scenarios"]))
    for row in saved["scenarios"]:
        assert {"k_e_star", "f_steady_N", "u_max_V", "status"} <= set(row)


def test_fig11_json_and_free_deviation(tmp_path):
    out = tmp_path / "fig11.png"
    # m and v at -25 % and nominal: 4 scenarios (the full figure has 9, same code)
    fig11.run_fig11((-1.0, 0.0), out=out, **FAST)
    data = check_figure(out, out.with_suffix(".json"), ["m", "v"], 4, ["free_deviation_deg"])
    peak = data["max_free_deviation_deg"]
    assert type(peak) is float and peak >= 0.0
    assert peak == max(r["free_deviation_deg"] for r in data["scenarios"])
    nominal = [r for r in data["scenarios"] if r["free_deviation_deg"] == 0.0]
    assert len(nominal) == 1  # the reference run itself
    for row in data["scenarios"]:
        assert {"m", "v", "e_p_deg", "e_f_N", "rmsv_V", "f_steady_N", "status"} <= set(row)


def test_fig11_needs_the_nominal_run(tmp_path):
    with pytest.raises(ValueError, match="include 0"):
        fig11.run_fig11((-1.0, 1.0), out=tmp_path / "x.png", **FAST)


def test_fig12_observer_against_conventional_smc(tmp_path):
    out = tmp_path / "fig12.png"
    fig12.run_fig12(out=out, **FAST)
    data = check_figure(out, out.with_suffix(".json"), {"controller": str, "observer": bool}, 2)
    rows = data["scenarios"]
    assert [r["observer"] for r in rows] == [True, False]
    # without the observer the arm does not reach the wall (SPEC, "What to expect")
    assert rows[1]["outcome"] == "no contact" and rows[1]["t_contact_s"] is None


def test_robustness_counts_diverged_and_keeps_them_out(tmp_path, capsys):
    out = tmp_path / "mc" / "robustness.json"
    ranges = {**robustness.default_ranges(), "impedance.k_e_star": (0.5, 10.0, "log")}
    data = robustness.run_robustness(
        6, seed=1, surface="pd", ranges=ranges, chunk_size=3, out=out, progress=False
    )
    summary = json.loads(out.read_text())["summary"]
    assert summary == json.loads(json.dumps(data["summary"]))
    assert 0 < summary["n_diverged"] < summary["n"] == 6
    assert summary["fraction_diverged"] == summary["n_diverged"] / 6
    for key, _ in robustness.STATS:
        for name in ("mean", "p95", "worst"):
            value = summary[key][name]
            assert type(value) is float and math.isfinite(value), (key, name, value)
    rows = data["scenarios"]
    diverged = [r for r in rows if r["status"] == "diverged"]
    assert len(diverged) == summary["n_diverged"]
    assert all(r["force_error_N"] is None and r["regulates"] is False for r in diverged)
    kept = [r["force_error_N"] for r in rows if r["status"] != "diverged"]
    assert summary["force_error_N"]["worst"] == pytest.approx(max(kept))
    with open(out.with_suffix(".csv"), newline="") as fh:
        assert len(list(csv.DictReader(fh))) == 6
    check_png(out.with_name("robustness_hist.png"))
    check_png(out.with_name("robustness_scatter.png"))
    assert not list(out.parent.glob(".*.ckpt.npz"))  # the auto checkpoint is cleaned up
    text = robustness.format_summary(data)
    assert "nan" not in text.lower()
    assert f"diverged: {summary['fraction_diverged']:.1%}" in text


def test_commands_registered():
    for name in ("fig8", "fig9", "fig10", "fig11", "fig12", "robustness"):
        assert name in cli.COMMANDS
    args = cli.build_parser().parse_args(["robustness", "--range", "impedance.k_e_star", "5", "20"])
    assert args.range == [["impedance.k_e_star", "5", "20"]] and args.n == 1000


def test_robustness_bad_range_exits_2(capsys):
    assert cli.main(["robustness", "--n", "2", "--range", "k_e_star", "1"]) == 2
    assert "PATH LOW HIGH" in capsys.readouterr().err
