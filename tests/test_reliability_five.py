"""The fifth reliability pass: each kind is one line (exit 2, or a ValueError / TypeError
naming the input) before any work, or is fixed. (Item 3, the folder lock, is in
tests/test_lock.py; item 2, tune-study's resume, in tests/test_cli_errors_tune.py; item 8,
the identification command, in tests/test_identify_cli.py.)"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
import test_cli_errors
from test_cli_errors import error_line

import flexjax as fj
import tuning as tu
from experiments import cli

no_simulation, work = test_cli_errors.no_simulation, test_cli_errors.work
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SHORT = fj.Config(fractional="soe", horizon=0.1, t_c=0.05, t_p=0.08, t_steady=0.09)


# Item 1: the price cache that cannot be written, on the path flexjax tune runs
# (tu.priced at the searches' width, the real measurement), in each of its three kinds.
@pytest.mark.slow  # compiles the searches' 48-wide population and the gradient (13 s)
@pytest.mark.parametrize("kind", ["cache folder is a file", "prices file is a folder",
                                  "cache folder is not writable"])  # fmt: skip
def test_an_unusable_price_cache_measures_and_says_so(tmp_path, monkeypatch, kind):
    if kind == "cache folder is a file":
        (tmp_path / "c").write_text("")
    elif kind == "prices file is a folder":
        (tmp_path / "c" / "gradient_prices.json").mkdir(parents=True)
    else:
        if os.geteuid() == 0:
            pytest.skip("root writes into a read-only folder")
        (tmp_path / "c").mkdir()
        (tmp_path / "c").chmod(0o500)
    monkeypatch.setenv("FLEXJAX_CACHE_DIR", str(tmp_path / "c"))
    objective = tu.Objective(tu.Space.create(), SHORT, fj.preset("paper"))
    z0 = objective.space.from_params(fj.preset("paper"))
    priced, record = tu.priced(objective, z0, popsize=48, repeats=1)
    assert priced.gradient_sims >= 1 and record["cache"] is None
    assert "not cached" in record["cache_note"] and str(tmp_path / "c") in record["cache_note"]


# Item 4: tracebacks from inputs that should be one line.
def test_a_params_file_nested_too_deeply(work, no_simulation, capsys):
    deep = work / "deep.json"
    deep.write_text('{"params": ' + "[" * 100_000 + "]" * 100_000 + "}")
    with pytest.raises(ValueError, match="nested too deeply"):
        fj.load_json(deep)
    for command in ("simulate", "robustness"):
        err = error_line([command, "--params", "deep.json"], capsys)
        assert "deep.json: nested too deeply" in err, err


@pytest.mark.parametrize("value", ["inf", "-inf", "1e999", "nan", "abc", "-1"])
def test_available_memory_override_must_be_a_finite_count(work, monkeypatch, capsys, value):
    monkeypatch.setenv("FLEXJAX_AVAILABLE_MEMORY", value)
    err = error_line(["simulate"], capsys)
    assert f"FLEXJAX_AVAILABLE_MEMORY = {value!r}" in err and "finite" in err, err


def test_a_cache_folder_that_is_not_utf8_compiles_without_the_cache(tmp_path):
    env = {k: v for k, v in os.environb.items() if k != b"JAX_COMPILATION_CACHE_DIR"}
    env[b"FLEXJAX_CACHE_DIR"] = os.fsencode(tmp_path) + b"/bad\xff"
    code = "import flexjax as fj; print(fj.use_compilation_cache())"
    run = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, cwd=ROOT)
    assert run.returncode == 0, run.stderr
    assert run.stdout.decode().strip() == "None"
    err = run.stderr.decode(errors="replace").strip().splitlines()
    assert len(err) == 1 and "not UTF-8" in err[0] and "without the cache" in err[0], err


@pytest.fixture
def no_tune(monkeypatch):
    def tuned(*args, **kwargs):
        raise AssertionError("a tune started before the error")

    from experiments.tune import chatter_tradeoff, multistart

    monkeypatch.setattr(chatter_tradeoff, "run_tune", tuned)
    monkeypatch.setattr(multistart.tu, "priced_problem", tuned)


def _script(main, prog):
    try:
        return cli.run_script(main, prog)
    except SystemExit as exc:  # a usage error: argparse's one line
        return exc.code


@pytest.mark.parametrize(
    "argv, needle",
    [(["--weights", "-1"], "--weights"), (["--weights", "nan"], "--weights"),
     (["--budget", "0"], "--budget"), (["--weights", "0", "inf"], "--weights"),
     (["--json", "."], "--json")],
)  # fmt: skip
def test_chatter_tradeoff_refuses_before_its_first_tune(tmp_path, monkeypatch, no_tune, capsys,
                                                         argv, needle):  # fmt: skip
    from experiments.tune import chatter_tradeoff

    monkeypatch.chdir(tmp_path)
    argv = [*argv, "--figure", str(tmp_path / "f.png")]
    if "--json" not in argv:
        argv += ["--json", str(tmp_path / "c.json")]
    code = _script(lambda: chatter_tradeoff.main(argv), "chatter_tradeoff")
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and needle in err[0], err
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_multistart_refuses_a_folder_for_json_before_its_run(tmp_path, no_tune, capsys):
    from experiments.tune import multistart

    code = _script(lambda: multistart.main(["--json", str(tmp_path)]), "multistart")
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "--json" in err[0], err


# Item 5: public API misuse is a TypeError / ValueError at the call.
def test_api_misuse_is_a_type_error():
    batch = fj.sample(fj.preset("paper"), {"plant.m": (0.03, 0.05)}, 3, 1)
    for call, needle in [
        (lambda: fj.known_zeros(batch), "pass its .params"),
        (lambda: fj.known_zeros(None), "NoneType"),
        (lambda: fj.pin_zeros(fj.Config(), ("g",)), "Config"),
        (lambda: fj.params_from_dict({}, base="paper"), "base = 'paper'"),
        (lambda: tu.Objective(tu.Space.create(), SHORT, batch), "its .params"),
        (lambda: tu.Objective(None, SHORT, fj.preset("paper")), "tuning.Space"),
    ]:
        with pytest.raises(TypeError, match=needle):
            call()
    for weight in (10**400, 1e308, -1.0):
        with pytest.raises(ValueError, match="chatter_weight"):
            tu.Objective(tu.Space.create(), SHORT, fj.preset("paper"), chatter_weight=weight)


@pytest.mark.slow  # compiles a batch program of its own (5 s)
def test_a_program_placed_with_a_batch_over_other_leaves_is_refused():
    m = fj.sample(fj.preset("paper"), {"plant.m": (0.03, 0.05)}, 3, 1)
    k = fj.sample(fj.preset("paper"), {"environment.k_e": (10.0, 100.0)}, 3, 1)
    program = fj.compile_batch(m, SHORT, chunk_size=2)
    with pytest.raises(ValueError, match="batched over other leaves"):
        program.place(k.params)
    with pytest.raises(ValueError, match=r"start = 3; allowed: an integer in \[0, 3\)"):
        program.place(m.params, 3)
    out = program(program.place(m))  # a Batch is placed as its params
    assert np.all(np.isfinite(np.asarray(out.metrics.rmse)))


# Item 6: the tuning box is closed in both directions.
@pytest.mark.parametrize("name", ["k_s", "S_p", "mu", "L"])
def test_the_box_ends_that_z_reaches_are_accepted_back(name):
    space = tu.Space.create()
    i = space.names.index(name)
    bound = space.bounds[i]
    for z_end, end in ((-40.0, bound.low), (40.0, bound.high)):
        z = np.zeros(space.dim)
        z[i] = z_end
        value = space.values(z)[name]
        assert float(value) == pytest.approx(end, rel=1e-12)
        back = space.from_values({name: float(value)})
        assert float(space.values(back)[name]) == pytest.approx(end, rel=1e-12)
    with pytest.raises(ValueError, match=rf"allowed: a value in \[{bound.low:g}, {bound.high:g}\]"):
        space.from_values({name: bound.high * 2})


# Item 7: work no run can finish, and widths that cannot fit, are refused before they start.
@pytest.mark.parametrize(
    "argv, needle",
    [(["tune", "--budget", str(10**30)], "--budget"),
     (["tune-study", "--budget-scale", "1e30"], "--budget-scale"),
     (["tune-study", "--reference-factor", str(10**21)], "--reference-factor"),
     (["tune-study", "--seeds", "1001"], "--seeds 1001"),
     (["tune", "--chatter-weight", "1e308"], "--chatter-weight"),
     (["bench", "widths", "--widths", "100000000"], "--widths 100000000")],
)  # fmt: skip
def test_work_that_cannot_finish_is_refused(work, no_simulation, capsys, argv, needle):
    err = error_line(argv, capsys)
    assert needle in err and ("simulations" in err or "allowed" in err or "memory" in err), err
