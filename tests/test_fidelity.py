"""The fidelity study (``flexjax fidelity --quick``): the JSON's documented keys, the operator
rows (Oustaloup close to GL, SOE equal to GL full memory), the Gamma_c search and the
degree-number voltage estimates; the search and the crossings also on synthetic curves."""

from __future__ import annotations

import argparse
import json
import math

import matplotlib
import numpy as np
import pytest

import flexjax as fj
from experiments import fidelity
from experiments.common import METRIC_KEYS, PAPER_TABLE3
from experiments.fidelity.analysis import surface_name
from experiments.options import make_config

TOP_KEYS = {
    "meta", "paper", "integration", "table3", "oustaloup_bands", "grid", "gamma_c", "phi",
    "degree", "findings", "conclusion",
}  # fmt: skip
COLUMNS = ("e_p_deg", "e_f_N", "rmse", "rmsv_V")
# Observed in the quick study (PD^mu, N = 5, band 1e-3...1e3 rad/s): |d e_p| 2e-5 deg,
# |d e_f| 1.5e-4 N, |d RMSE| 1.3e-4, |d RMSV| 1e-5 V; in the full study (N = 3, 5, 7, both
# fractional surfaces) at most 5.5e-5 deg, 1.1e-3 N, 1.1e-3, 1.8e-3 V. Bounds with margin:
OUSTALOUP_BOUND = {"e_p_deg": 1e-3, "e_f_N": 0.01, "rmse": 0.01, "rmsv_V": 0.01}


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """One quick study through the command's options (PD^mu: GL full memory grid and
    searches, SOE, Oustaloup N = 5), its files in a temporary folder."""
    out = tmp_path_factory.mktemp("fidelity")
    docs = out / "docs" / "fidelity.md"
    parser = argparse.ArgumentParser()
    fidelity.add_arguments(parser)
    args = parser.parse_args(["--quick", "--out-dir", str(out), "--docs", str(docs)])
    matplotlib.use("Agg")  # what the command line sets before it runs a command
    assert fidelity.run(args) in (None, 0)
    return out, docs, json.loads((out / "fidelity.json").read_text())


@pytest.mark.slow
def test_json_has_the_documented_keys(study):
    out, docs, data = study
    assert set(data) == TOP_KEYS
    assert data["meta"]["quick"] is True
    assert data["meta"]["surfaces"] == ["pd_mu"]
    assert set(data["table3"]) == {"gl_full", "soe", "oustaloup_5"}
    for method in data["table3"].values():
        assert {"label", "config", "rows", "diff_vs_gl_full"} <= set(method)
        assert set(method["rows"]["pd_mu"]) == set(METRIC_KEYS)
    assert set(data["gamma_c"]) == {"values", "rows", "best_match"}
    assert set(data["phi"]) == {"values", "rows", "matched_curve", "joint_match"}
    assert set(data["degree"]) == {"factor", "variants", "ideal_tracking", "post_hoc"}
    assert set(data["findings"]) == set(COLUMNS)
    assert all(len(text) > 40 for text in data["findings"].values())
    assert data["conclusion"]
    assert len(data["gamma_c"]["rows"]["pd_mu"]) == len(fidelity.QUICK.gamma_c)
    assert len(data["phi"]["matched_curve"]["pd_mu"]) == len(fidelity.QUICK.phi)
    for name in fidelity.FIGURES:
        png = fidelity.figure_path(out, name)
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", png
    report = (out / "fidelity.md").read_text()
    assert "## Conclusion" in report and "flexjax fidelity --quick" in report
    assert f"{PAPER_TABLE3['pd_mu']['e_p_deg']:.4f}" in report
    assert "fidelity_gamma_c.png" in report
    committed = docs.read_text()
    assert "## Conclusion" in committed and "](fidelity_" not in committed  # no figure links


@pytest.mark.slow
def test_table3_under_both_integrations(study):
    """The study's runs are the default (hybrid) plant's: its GL row is the hybrid row of the
    integration table; the paper integration's row is beside it, and the report shows both."""
    out, _, data = study
    runs = data["integration"]["pd_mu"]
    assert set(runs) == {"hybrid", "paper"}
    gl = data["table3"]["gl_full"]["rows"]["pd_mu"]
    for key in COLUMNS:
        assert runs["hybrid"][key] == pytest.approx(gl[key], rel=1e-12)
    assert any(runs["paper"][key] != runs["hybrid"][key] for key in COLUMNS)
    report = (out / "fidelity.md").read_text()
    assert "## 0. The plant's integration" in report and "paper integration" in report


@pytest.mark.slow
def test_gl_full_row_is_table3(study):
    """The grid's preset cell is the Table III row of flexjax table3 (same model)."""
    row = study[2]["table3"]["gl_full"]["rows"]["pd_mu"]
    assert row["status"] == "ok"
    assert row["e_p_deg"] == pytest.approx(0.2491, abs=5e-4)
    assert row["f_steady_N"] == pytest.approx(20.0, abs=0.2)


@pytest.mark.slow
def test_oustaloup_differs_from_gl_by_a_small_measured_amount(study):
    rows = study[2]["table3"]
    gl, ou = rows["gl_full"]["rows"]["pd_mu"], rows["oustaloup_5"]["rows"]["pd_mu"]
    assert ou["status"] == "ok"
    for key, bound in OUSTALOUP_BOUND.items():
        assert abs(ou[key] - gl[key]) < bound, (key, ou[key], gl[key])
    assert abs(ou["rmse"] - gl["rmse"]) > 1e-8  # a different operator, not a copy
    assert rows["oustaloup_5"]["diff_vs_gl_full"]["rmse"]["max_abs"] == pytest.approx(
        abs(ou["rmse"] - gl["rmse"])
    )


@pytest.mark.slow
def test_soe_equals_gl_full_memory(study):
    rows = study[2]["table3"]
    gl, soe = rows["gl_full"]["rows"]["pd_mu"], rows["soe"]["rows"]["pd_mu"]
    for key in COLUMNS:
        assert soe[key] == pytest.approx(gl[key], rel=1e-6), key


@pytest.mark.slow
def test_best_match_gamma_c_reproduces_the_papers_e_p(study):
    data = study[2]
    match = data["gamma_c"]["best_match"]["pd_mu"]
    target = PAPER_TABLE3["pd_mu"]["e_p_deg"]
    tol = match["tolerance_deg"]
    assert tol == fidelity.QUICK.tolerance_deg == 5e-5
    assert match["converged"] and match["bracketed"]
    assert match["phi"] == data["meta"]["preset"]["gains.phi"]
    assert abs(match["metrics"]["e_p_deg"] - target) <= tol
    assert 0.015 < match["gamma_c"] < 0.02  # above SPEC's 0.015 N m: our e_p is low
    # rerun at that Gamma_c (the batch layout of the study: its compile is reused)
    params = fj.preset("paper")
    runner = fidelity.Runner(params, make_config("pd_mu"), fidelity.QUICK.chunk, series=True)
    rows, _ = runner([fidelity.scenario(params, gamma_c=match["gamma_c"])])
    assert abs(rows[0]["e_p_deg"] - target) <= tol
    assert rows[0]["e_f_N"] == pytest.approx(match["metrics"]["e_f_N"], rel=1e-9)


@pytest.mark.slow
def test_degree_number_estimates(study):
    """The ideal-tracking voltage of (4) along (51): 1.57 V in rad numbers, 2.15 V in degree
    numbers (the paper: 2.08 V); J, v in degree numbers in plant and model saturate."""
    degree = study[2]["degree"]
    assert degree["factor"] == pytest.approx(180 / math.pi)
    ideal = degree["ideal_tracking"]
    assert ideal["rad_numbers"]["rmsv_V"] == pytest.approx(1.574, abs=0.005)
    assert ideal["degree_numbers"]["rmsv_V"] == pytest.approx(2.149, abs=0.005)
    for src in (*ideal.values(), *degree["post_hoc"]["pd_mu"].values()):
        assert sum(src["rmsv_sq_by_phase_V2"].values()) == pytest.approx(src["rmsv_V"] ** 2)
    rad = degree["variants"]["rad"]["rows"]["pd_mu"]
    assert rad["outcome"] == "regulates"
    both = degree["variants"]["plant_nominal_Jv"]["rows"]["pd_mu"]
    assert both["status"] == "saturated" and both["rmsv_V"] > 10.0


# ---------------------------------------------------------------------------------------
# The pieces, on synthetic curves (no simulation)
# ---------------------------------------------------------------------------------------
class FakeRunner:
    """Stands in for fidelity.Runner: e_p = a convex function of Gamma_c, scaled by phi."""

    params = fj.preset("paper")

    def __init__(self):
        self.calls = 0

    def __call__(self, scenarios):
        self.calls += 1
        rows = []
        for s in scenarios:
            g, phi = s["plant.gamma_c"], s["gains.phi"]
            rows.append({"e_p_deg": (10.0 * g + 300.0 * g**2) * (1.0 + phi), "e_f_N": g})
        return rows, [None] * len(rows)


def test_match_gamma_c_on_a_known_curve():
    runner = FakeRunner()
    targets = [
        {"phi": 0.1, "e_p_deg": 0.2, "lo": 0.0, "hi": 0.04},
        {"phi": 1.0, "e_p_deg": 0.3, "lo": 0.0, "hi": 0.04},
        {"phi": 0.1, "e_p_deg": 5.0, "lo": 0.0, "hi": 0.04},  # out of reach
    ]
    found = fidelity.match_gamma_c(runner, targets, tolerance=1e-6, max_iterations=40)
    for f, t in zip(found[:2], targets[:2]):
        g = f["gamma_c"]
        assert f["converged"]
        assert abs((10 * g + 300 * g**2) * (1 + t["phi"]) - t["e_p_deg"]) <= 1e-6
        assert f["metrics"]["e_f_N"] == g  # the metrics are those of a run at that Gamma_c
    assert not found[2]["bracketed"] and not found[2]["converged"]
    assert runner.calls < 15  # all targets advance in one call per iteration


def test_grid_bracket_and_crossings():
    gammas = [0.0, 0.01, 0.02]
    rows = [{"e_p_deg": v} for v in (0.0, 0.1, 0.3)]
    cell = fidelity.grid_bracket(gammas, rows, 0.2)
    assert (cell["lo"], cell["hi"]) == (0.01, 0.02)
    assert cell["at_lo"] is rows[1]
    x = [0.01, 0.1, 1.0]
    assert fidelity.crossings(x, [3.0, 1.0, 3.0], 2.0) == pytest.approx(
        [10**-1.5, 10**-0.5]
    )  # linear in log x
    assert fidelity.crossings(x, [1.0, 1.0, 1.0], 2.0) == []


def test_rms_by_phase_adds_up():
    config = make_config("pd_mu")
    u = np.linspace(0.0, 3.0, config.n_samples)
    parts = fidelity.rms_by_phase(u, config)
    assert sum(parts["rmsv_sq_by_phase_V2"].values()) == pytest.approx(parts["rmsv_V"] ** 2)


def test_report_names_of_the_surfaces():
    """The report's labels come from the surfaces' mathtext labels."""
    names = [surface_name(s) for s in ("pd", "pid", "pd_mu", "pi_lambda_d_mu")]
    assert names == ["PD", "PID", "PD^μ", "PI^λD^μ"]
