"""Every notebook runs top to bottom (at reduced size: FLEXJAX_QUICK=1), and the numbers its
stored outputs show are what that fresh run gives."""

import copy
import math
import pathlib
import re

import nbformat
import pytest
from nbclient import NotebookClient

ROOT = pathlib.Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))

# Stored and fresh numbers agree to this relative tolerance. The outputs are printed numbers,
# rounded to at most 7 significant digits (the smallest step of a last printed digit is
# 6.8e-7 relative, at 1.464925 of ".6f" in 02), and a fresh run is deterministic float64: it
# reprints the same digits, so any changed digit fails. What the tolerance allows is the
# noise of a rerun on another CPU or XLA build (~1e-12 relative), which shows only in
# numbers printed to more digits than these notebooks print.
REL_TOL = 1e-7

# A number as printed: an optional sign, digits with an optional fraction, an optional exponent.
NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")
# Object reprs carry the object's address (<matplotlib.legend.Legend at 0x7f85dfcc5e50>),
# another at every run: the address is not compared.
ADDRESS = re.compile(r" at 0x[0-9a-fA-F]+")

# The stored outputs are those of a full-size run (FLEXJAX_QUICK unset: what a reader gets).
# Cells that read QUICK run at reduced size in the test. Those that only sweep fewer values
# print a subset of the stored lines: each fresh line must be one of the stored lines. Those
# below compute something else at reduced size: their text is compared line by line, their
# numbers are not; the tuning run's outputs are not compared at all, as what it prints follows
# the wall clock (a gradient is charged its measured wall clock, which decides the steps,
# the gains found and so their rows, the chattering mark and the robustness verdict). That
# is the notebooks' only wall-clock output, so no other line needs a timing exemption.
NUMBERS_NOT_COMPARED = {
    ("03_robustness", "n = 64 if not QUICK else 8"): "8 sampled scenarios instead of 64",
    ("04_tuning", "horizon=2.0"): "a 2 s horizon instead of the 10 s loop",
}
NOT_COMPARED = {
    ("04_tuning", "results = tune.run_tune(opts)"): "budget 40 instead of 1024, 4 held-out "
    "scenarios instead of 64, and a search that follows the measured wall clock",
    ("06_identification", "results = tune.run_tune(opts)"): "three tunes at budget 120 "
    "instead of 1024, each following the measured wall clock",
}


def _lines(cell) -> list[str]:
    """A code cell's text outputs: its stdout and the text/plain of its results, as lines."""
    text = ""
    for out in cell.get("outputs", []):
        if out.get("output_type") == "stream" and out.get("name") == "stdout":
            text += out["text"]
        elif out.get("output_type") == "execute_result" and "text/plain" in out.get("data", {}):
            text += out["data"]["text/plain"] + "\n"
    return [ADDRESS.sub(" at 0x", line) for line in text.splitlines() if line.strip()]


def _split(line: str) -> tuple[str, list[float]]:
    """A line as its text (numbers replaced by #, runs of spaces by one) and its numbers."""
    text = " ".join(NUMBER.sub("#", line).split())
    return text, [float(x) for x in NUMBER.findall(line)]


def _same(stored: str, fresh: str, numbers: bool = True) -> bool:
    (s_text, s_nums), (f_text, f_nums) = _split(stored), _split(fresh)
    if s_text != f_text or len(s_nums) != len(f_nums):
        return False
    return not numbers or all(
        math.isclose(s, f, rel_tol=REL_TOL, abs_tol=0.0) for s, f in zip(s_nums, f_nums)
    )


def output_mismatches(name: str, stored, fresh) -> list[str]:
    """Where the stored text outputs of notebook ``name`` are not those of its fresh run."""
    code = [(i, s, f) for i, (s, f) in enumerate(zip(stored.cells, fresh.cells))
            if s.cell_type == "code"]  # fmt: skip
    unused = {key for key in NUMBERS_NOT_COMPARED | NOT_COMPARED if key[0] == name}
    found = []
    for i, s, f in code:
        assert s.source == f.source, f"{name} cell {i}: the sources differ"
        old, new = _lines(s), _lines(f)
        skipped = [key for key in NOT_COMPARED if key[0] == name and key[1] in s.source]
        keys = [key for key in NUMBERS_NOT_COMPARED if key[0] == name and key[1] in s.source]
        unused -= set(keys) | set(skipped)
        where = f"{name} cell {i}"
        if skipped:
            continue
        if keys or "QUICK" not in s.source:  # line by line (numbers too, unless listed)
            if len(old) != len(new):
                found.append(f"{where}: {len(old)} stored lines, {len(new)} fresh:\n{old}\n{new}")
                continue
            found += [f"{where}:\n  stored: {a}\n  fresh:  {b}"
                      for a, b in zip(old, new) if not _same(a, b, numbers=not keys)]  # fmt: skip
        else:  # a sweep over fewer values: each fresh line is one of the stored lines
            found += [f"{where}: fresh line not among the stored ones:\n  fresh:  {b}\n  "
                      + "\n  ".join(["stored: " + a for a in old])
                      for b in new if not any(_same(a, b) for a in old)]  # fmt: skip
    assert not unused, f"cells exempted above not found in {name}: {unused}"
    return found


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs(path, monkeypatch):
    monkeypatch.setenv("FLEXJAX_QUICK", "1")
    monkeypatch.setenv("PYTHONWARNINGS", "ignore")
    stored = nbformat.read(path, as_version=4)
    book = copy.deepcopy(stored)
    client = NotebookClient(book, timeout=900, kernel_name="python3",
                            resources={"metadata": {"path": str(ROOT)}})  # fmt: skip
    client.execute()
    errors = [o for c in book.cells if c.cell_type == "code" for o in c.get("outputs", [])
              if o.get("output_type") == "error"]  # fmt: skip
    assert not errors, errors
    if path.stem == "01_quickstart":  # the quickstart shows a figure of the run it makes
        assert _images(book), "01_quickstart produced no figure"
    mismatches = output_mismatches(path.stem, stored, book)
    assert not mismatches, "stored outputs are not what a fresh run gives:\n" + "\n".join(
        mismatches
    )


def test_a_changed_stored_number_or_word_is_a_mismatch():
    """The comparison of the test above, on a stored notebook against itself altered."""
    stored = nbformat.read(ROOT / "notebooks" / "01_quickstart.ipynb", as_version=4)
    assert output_mismatches("01_quickstart", stored, stored) == []
    index = next(i for i, c in enumerate(stored.cells) if "fj.simulate(params, config)" in c.source)
    (out,) = [o for o in stored.cells[index].outputs if o.get("output_type") == "stream"]
    number = NUMBER.findall(out["text"].split("=")[1])[0]  # e_p, printed to 4 decimals
    for altered in (
        out["text"].replace(number, f"{float(number) + 1e-4:.4f}", 1),  # the last digit
        out["text"].replace("status: ok", "status: diverged"),
    ):
        fresh = copy.deepcopy(stored)
        fresh.cells[index].outputs[0]["text"] = altered
        assert output_mismatches("01_quickstart", stored, fresh), altered
    shown = copy.deepcopy(stored)  # an object's address is not compared
    result = {"output_type": "execute_result", "execution_count": 1, "metadata": {},
              "data": {"text/plain": "<matplotlib.legend.Legend at 0x7f85dfcc5e50>"}}  # fmt: skip
    shown.cells[index].outputs.append(nbformat.from_dict(result))
    moved = copy.deepcopy(shown)
    moved.cells[index].outputs[-1]["data"]["text/plain"] = "<matplotlib.legend.Legend at 0x7f1>"
    assert output_mismatches("01_quickstart", shown, moved) == []


def _images(book) -> list:
    return [o for c in book.cells if c.cell_type == "code" for o in c.get("outputs", [])
            if "image/png" in o.get("data", {})]  # fmt: skip


def test_notebooks_are_committed_with_outputs():
    for path in NOTEBOOKS:
        book = nbformat.read(path, as_version=4)
        code = [c for c in book.cells if c.cell_type == "code"]
        assert any(c.get("outputs") for c in code), f"{path.name} has no stored outputs"
    quickstart = nbformat.read(ROOT / "notebooks" / "01_quickstart.ipynb", as_version=4)
    assert len(_images(quickstart)) >= 2, "01_quickstart is committed without its figures"
