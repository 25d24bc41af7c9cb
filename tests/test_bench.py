"""python -m experiments.bench (the suite) end to end at its smallest size (2 scenarios,
100 steps): every table is printed and the JSON has the shape the suite documents.

One throughput row on 2 XLA host devices (a child process with
--xla_force_host_platform_device_count=2, the path of the 'dev' column), the NumPy loop,
the primal and reverse-mode gradient of the robust cost (in the script's process:
--no-isolate; on the PD surface, whose loop compiles fastest: d/dmu is 0 there), the floors
and the targets. Compile time dominates (about 25 s of CPU; no timing is checked here), so
XLA's backend optimisation is turned off."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
ARGS = [
    "--quick",
    "--horizon", "0.1",
    "--sizes", "2",
    "--methods", "gl-full",
    "--devices", "2",
    "--gradient-size", "2",
    "--gradient-surface", "pd",
    "--gradient-methods", "gl-full",
    "--gradient-modes", "grad",
    "--no-isolate",
]  # fmt: skip


@pytest.mark.slow
def test_bench_smallest_configuration(tmp_path):
    out = tmp_path / "bench.json"
    env = dict(os.environ)
    env["XLA_FLAGS"] = f"{env.get('XLA_FLAGS', '')} --xla_backend_optimization_level=0".strip()
    proc = subprocess.run(
        [sys.executable, "-m", "experiments.bench", *ARGS, "--json", str(out)],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    for heading in ("device:", "load average", "1. Throughput", "2. NumPy", "3. Gradients"):
        assert heading in proc.stdout
    assert "4. Floors" in proc.stdout and "5. Targets" in proc.stdout

    data = json.loads(out.read_text())
    assert set(data) >= {
        "machine", "load_average_before", "load_average_after", "n_steps", "plan",
        "throughput", "reference", "gradient", "floors", "targets", "compiles",
    }  # fmt: skip
    assert data["n_steps"] == 100
    assert data["machine"]["devices"] and data["machine"]["cpu_count"] >= 1

    (row,) = data["throughput"]
    assert "error" not in row, row
    assert (row["surface"], row["method"], row["dtype"]) == ("pd_mu", "gl-full", "float64")
    assert (row["batch"], row["devices"], row["padded_batch"], row["history"]) == (2, 2, 2, "full")
    assert len(row["device_list"]) == 2
    for key in ("compile_s", "trace_s", "run_s", "sims_per_s", "steps_per_s", "peak_rss_MiB"):
        assert row[key] > 0, key
    assert row["steps_per_s"] == row["batch"] * 100 / row["run_s"]
    assert row["speedup"] > 0 and row["api_s"] > 0
    assert row["step"]["kernels"] > 0
    # the paper preset has g = 0 and alpha = 0: the 13 cos per sample are left out of the
    # step body (flexjax._plant.zeros); what else there is (the sqrt of c_d) depends on
    # constants only and XLA hoists it out of the loop
    assert row["step"]["transcendentals"] == 0

    (ref,) = data["reference"]
    assert (ref["surface"], ref["history"], ref["n_steps"]) == ("pd_mu", "full", 100)
    assert len(ref["samples"]) == 2 and ref["numpy_s"] == min(ref["samples"]) > 0  # before, after

    assert [g["mode"] for g in data["gradient"]] == ["primal", "grad"]
    primal, grad = data["gradient"]
    assert primal["batch"] == grad["batch"] == 2 and primal["x_primal"] == 1.0
    assert len(primal["value"]) == 1 and len(grad["value"]) == 6
    assert grad["finite"] and np.all(np.isfinite(grad["value"])) and grad["x_primal"] > 0
    assert grad["peak_rss_MiB"] > 0 and grad["remat"] is True and grad["executable_MiB"] > 0
    assert grad["value"][2] == 0.0  # PD has no mu

    floors = data["floors"]
    assert floors["copy_GBps"] > 0 and floors["micro"] is None  # --quick: no micro-benchmarks
    (gl,) = floors["gl"]
    # PD^mu: e and e', one order each; N_h = 101 samples; slab once per device (2), history
    # once per scenario (2), float64: (2 * 100 * 100 * 8 * 2 + 2 * 2 * 100 * 8) / 100 bytes
    assert gl["bytes_per_step"] == (2 * 100 * 100 * 8 * 2 + 2 * 2 * 100 * 8) / 100
    assert gl["floor_s"] > 0 and gl["fraction"] == gl["floor_s"] / row["run_s"]
    assert gl["gemm_s"] > 0

    by_name = {t["target"]: t for t in data["targets"]}
    assert set(t["met"] for t in data["targets"]) <= {True, False, None}
    assert by_name["PD^mu x 256, float64, full memory: run"]["met"] is None  # not measured
    assert by_name["gradient of J, gl-full: time / primal"]["met"] is None  # 2, not 64
    assert by_name["trace + compile, PD^mu"]["met"] in (True, False)
    # --quick counts PD's compiles: batches of 100, 256 and 1,000 share one executable
    (counts,) = data["compiles"]
    assert [r["size"] for r in counts["rows"]] == [100, 256, 1000]
    assert counts["rows"][0]["compiles"] >= 1
    assert by_name["compiles of simulate_batch, PD, batches 100, 256, 1000"]["met"] is True


def test_paper_twins_and_the_converged_plant_target():
    """--paper runs every throughput row also on the paper integration; the targets put
    each pair side by side (the converged plant's run time over the paper's, <= 2x)."""
    import argparse

    from experiments.bench.command import add_arguments
    from experiments.bench.plan import plan_from_args
    from experiments.bench.targets import targets

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    args = parser.parse_args(["--sizes", "16", "--methods", "soe", "--paper"])
    specs = plan_from_args(args).throughput_specs()
    hybrid = [s for s in specs if s[5] == "hybrid"]
    assert hybrid and sorted(s[:5] for s in hybrid) == sorted(
        s[:5] for s in specs if s[5] == "paper"
    )
    row = dict(surface="pd_mu", batch=16, dtype="float64", method="soe", devices=1)
    result = {
        "n_steps": 10_000,
        "throughput": [
            {**row, "integration": "hybrid", "run_s": 0.15},
            {**row, "integration": "paper", "run_s": 0.1},
        ],
        "gradient": [],
    }
    (pair,) = [t for t in targets(result) if t["target"].startswith("converged plant")]
    assert pair["value"] == 0.15 / 0.1 and pair["met"] is True
    result["throughput"][0]["run_s"] = 0.25
    (pair,) = [t for t in targets(result) if t["target"].startswith("converged plant")]
    assert pair["met"] is False
