"""Every public name of flexjax (and tuning) has a docstring; flexjax's cite equations."""

import importlib
import inspect

import pytest

import flexjax as fj


def _public(module):
    return [n for n in dir(module) if not n.startswith("_") and n not in ("annotations",)]


@pytest.mark.parametrize("package", ["flexjax", "tuning"])
def test_every_public_name_has_a_docstring(package):
    module = importlib.import_module(package)
    missing = []
    for name in _public(module):
        obj = getattr(module, name)
        if inspect.ismodule(obj) or not (inspect.isclass(obj) or callable(obj)):
            continue  # constants such as SURFACES or OK
        if not (inspect.getdoc(obj) or "").strip():
            missing.append(name)
    assert not missing, f"{package}: no docstring for {missing}"


def test_block_modules_cite_the_paper_equations():
    blocks = ("_control.trajectory", "_plant.plant", "_control.estimator", "_control.impedance")
    for name in (*blocks, "_control.sliding", "_loop.metrics", "_control.surfaces", "_loop.stages"):
        doc = importlib.import_module(f"flexjax.{name}").__doc__
        assert doc and "(" in doc and any(ch.isdigit() for ch in doc), name
    assert "(51)" in fj.desired_trajectory.__doc__
    assert "(5)" in fj._plant.plant.coulomb_torque.__doc__
