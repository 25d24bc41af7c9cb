"""The README's Python example runs as written, and its commands match CI."""

import pathlib
import re

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _blocks(lang):
    text = (ROOT / "README.md").read_text()
    return re.findall(rf"```{lang}\n(.*?)```", text, flags=re.S)


@pytest.mark.slow
def test_readme_python_example_runs():
    code = _blocks("python")[0]
    namespace = {}
    exec(compile(code, "README.md", "exec"), namespace)
    assert float(namespace["result"].metrics.t_contact_s) > 2.9


def test_readme_test_command_is_what_ci_runs():
    first = _blocks("bash")[0].splitlines()
    test_command = first[1].split("#")[0].strip()
    ci = (ROOT / ".ci" / "run").read_text()
    assert test_command in ci
