"""The tuner's own inputs: one integer rule (a bool is never a count; NumPy integers are
integers) and one real-number rule, each refusal naming the field before any work."""

import json

import numpy as np
import pytest

import flexjax as fj
import tuning as tu

SPACE = tu.Space.create()
CONFIG = fj.Config(horizon=0.3, t_c=0.1, t_p=0.2, t_steady=0.25, fractional="soe")


def test_the_integer_and_real_rules():
    assert fj.is_integer(3) and fj.is_integer(np.int64(3))
    assert not fj.is_integer(True) and not fj.is_integer(np.bool_(True)) and not fj.is_integer(3.0)
    assert fj.is_real(0.1) and fj.is_real(np.float32(0.1)) and fj.is_real(2)
    assert not fj.is_real("0.1") and not fj.is_real(True) and not fj.is_real(None)


@pytest.mark.parametrize("field", ["chatter_weight", "weight", "tau", "penalty", "alpha"])
@pytest.mark.parametrize("value", ["0.1", True, None, float("nan")])
def test_objective_names_a_field_that_is_not_a_real_number(field, value):
    with pytest.raises(ValueError, match=f"Objective.{field} = .*allowed: a finite real number"):
        tu.Objective(SPACE, CONFIG, fj.preset("paper"), **{field: value})


def test_objective_takes_numpy_numbers_and_refuses_a_bool_price():
    objective = tu.Objective(
        SPACE,
        CONFIG,
        fj.preset("paper"),
        chatter_weight=np.float64(1e-3),
        gradient_price=np.int64(9),
    )
    assert objective.gradient_sims == 9
    for price in (True, 9.0, 0):
        with pytest.raises(ValueError, match="Objective.gradient_price"):
            tu.Objective(SPACE, CONFIG, fj.preset("paper"), gradient_price=price)


def test_guided_search_counts():
    search = tu.GuidedSearch(memory=np.int64(10), n_line=np.int64(8))  # NumPy integers: taken
    assert search.name == "quasi-newton"
    with pytest.raises(ValueError, match="GuidedSearch.n_line = True"):
        tu.GuidedSearch(n_line=True)
    with pytest.raises(ValueError, match="GuidedSearch.memory = False"):
        tu.GuidedSearch(memory=False)
    with pytest.raises(ValueError, match="quasi-Newton search without line points"):
        tu.GuidedSearch(n_line=0, memory=10)  # would run random search labelled quasi-newton
    assert tu.GuidedSearch(n_line=0).name == "guided"  # no memory: a plain guided search


def test_lockstep_refuses_what_is_not_a_search_and_a_shared_checkpoint(tmp_path):
    objective = tu.Objective(SPACE, CONFIG, fj.preset("paper"), gradient_price=5)
    z0 = SPACE.from_params(fj.preset("paper"))
    for method in (tu.Settings(), "cma-es"):
        with pytest.raises(ValueError, match="is not a search method"):
            tu.search_lockstep(objective, z0, 64, [method], progress=False)
    same = tmp_path / "run.npz"
    methods = [tu.RandomSearch(popsize=4), tu.RandomSearch(popsize=4, seed=1)]
    with pytest.raises(ValueError, match="is given to more than one run"):
        tu.search_lockstep(
            objective, z0, 64, methods, checkpoints=[same, str(same)], progress=False
        )
    assert not same.exists()


def test_a_cached_price_of_true_is_not_a_price(tmp_path):
    objective = tu.Objective(SPACE, CONFIG, fj.preset("paper"))
    cache = tmp_path / "prices.json"
    key = tu._price.price_key(objective)
    cache.write_text(json.dumps({key: {"sims": True, "simulation_s": 1.0, "gradient_s": 1.0}}))
    assert tu.cached_price(objective, cache=cache) is None
    cache.write_text(json.dumps({key: {"sims": 7, "simulation_s": 1.0, "gradient_s": 7.0}}))
    assert tu.cached_price(objective, cache=cache)["sims"] == 7


@pytest.mark.parametrize("kind", ["cache file is a folder", "cache folder is a file"])
def test_an_unwritable_price_cache_is_found_before_the_measurement(tmp_path, monkeypatch, kind):
    objective = tu.Objective(SPACE, CONFIG, fj.preset("paper"))
    z0 = SPACE.from_params(fj.preset("paper"))
    if kind == "cache file is a folder":
        cache = tmp_path / "prices.json"
        cache.mkdir()
    else:
        (tmp_path / "file").write_text("")
        cache = tmp_path / "file" / "prices.json"
    calls = []

    def fake(obj, z, repeats=5, popsize=16):
        calls.append(popsize)
        return {"simulation_s": 0.01, "gradient_s": 0.05, "sims": 5, "popsize": popsize}

    monkeypatch.setattr("tuning._price.measure_price", fake)
    priced, record = tu.priced(objective, z0, cache=cache)
    assert priced.gradient_sims == 5 and calls == [16]
    assert record["cache"] is None and "not cached" in record["cache_note"]
    assert str(tmp_path) in record["cache_note"]


@pytest.mark.parametrize("value", ["off", "FALSE", "0", "no"])
def test_the_compilation_cache_variable_turns_it_off(monkeypatch, value):
    monkeypatch.setenv("FLEXJAX_COMPILATION_CACHE", value)
    assert fj._batch.compile.compilation_cache_wanted() is False


@pytest.mark.parametrize("value", ["of", "2", "enabled"])
def test_another_word_for_the_compilation_cache_is_refused(monkeypatch, value):
    monkeypatch.setenv("FLEXJAX_COMPILATION_CACHE", value)
    with pytest.raises(ValueError, match=f"FLEXJAX_COMPILATION_CACHE = '{value}'; allowed: 1"):
        fj._batch.compile.compilation_cache_wanted()


def test_a_resume_refused_for_its_price_names_the_price(tmp_path):
    """A checkpoint records what its run was charged: resumed with another price, the
    refusal says which (it used to say only 'belongs to another run')."""
    objective = tu.Objective(SPACE, CONFIG, fj.preset("paper"), gradient_price=12)
    z0 = SPACE.from_params(fj.preset("paper"))
    path = tmp_path / "run.npz"
    method = tu.RandomSearch(popsize=4)
    tu.search(objective, z0, 8, method, checkpoint=path, progress=False)
    assert tu.charged_price(path) == (True, 12)
    tu.check_checkpoint(path, objective, z0, method, budget=8)  # the same run: accepted
    for other, text in ((14, "a price of 14 simulations"), (None, "the cost model's price")):
        with pytest.raises(ValueError, match=f"a price of 12 simulations \\(this run: {text}\\)"):
            tu.check_checkpoint(path, objective.replace(gradient_price=other), z0, method, budget=8)


def test_tune_resume_charges_its_checkpoints_price_or_refuses_before_measuring(tmp_path):
    from experiments.tune.command import CHECKPOINTS, _checkpoint_price

    assert _checkpoint_price(tmp_path) is None  # no checkpoint: measured as usual
    tuned, cmaes = (tmp_path / CHECKPOINTS[k] for k in ("tuned", "cmaes"))
    tu.save_checkpoint(tuned, {}, {"charged": {"gradient_price": 12, "chatter_weight": 0.0}})
    tu.save_checkpoint(cmaes, {}, {"charged": {"gradient_price": 12, "chatter_weight": 0.0}})
    assert _checkpoint_price(tmp_path) == 12  # the price cache was lost: the checkpoints'
    tu.save_checkpoint(cmaes, {}, {"charged": {"gradient_price": None, "chatter_weight": 0.0}})
    with pytest.raises(ValueError, match="charged the cost model's price \\(--price model\\)"):
        _checkpoint_price(tmp_path)
    tu.save_checkpoint(cmaes, {}, {"charged": {"gradient_price": 13, "chatter_weight": 0.0}})
    with pytest.raises(ValueError, match="were charged different prices"):
        _checkpoint_price(tmp_path)


def test_the_robustness_verdict_names_where_the_tuned_gains_are_worse():
    from experiments.tune.report import robustness_verdict

    paper = {"n": 64, "J": 3.2, "J_worst": 13.8, "n_diverged": 0, "fraction_regulating": 0.86}
    better = {**paper, "J": 2.9, "J_worst": 13.6}
    line = robustness_verdict({"held_out": {"paper": paper, "tuned": better}})
    assert line.endswith("as robust as Table II or more") and "mean J 2.9 vs 3.2" in line
    worse = {**better, "J_worst": 20.0, "n_diverged": 2}
    line = robustness_verdict({"held_out": {"paper": paper, "tuned": worse}})
    assert line.endswith("worse than Table II in worst J, diverged"), line
