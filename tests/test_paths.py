"""flexjax's path checks: what an output file, an output folder, a checkpoint and an input
file may be, each refusal naming the option and the path, and nothing created by a check."""

from __future__ import annotations

import re

import numpy as np
import pytest

import flexjax as fj


@pytest.fixture
def folder(tmp_path):
    """A temporary folder holding a folder ``d`` and a file ``f``."""
    (tmp_path / "d").mkdir()
    (tmp_path / "f").write_text("x")
    return tmp_path


def refused(check, path, why: str, what: str = "--json") -> None:
    with pytest.raises(ValueError, match=f"{re.escape(f'{what} {path}')}.*{why}.*allowed"):
        check(path, what=what)


def test_output_file(folder):
    assert fj.check_output_file(folder / "x.json", what="--json") == folder / "x.json"
    fj.check_output_file(str(folder / "f"), what="--json")  # an existing file is overwritten
    fj.check_output_file(folder / "new" / "deeper" / "x.json", what="--json")  # created later
    refused(fj.check_output_file, folder / "d", "is a folder")
    refused(fj.check_output_file, folder / "f" / "x.json", "f is not a folder")
    refused(fj.check_output_file, folder / "f" / "a" / "b.json", "f is not a folder")
    assert sorted(p.name for p in folder.iterdir()) == ["d", "f"]  # nothing created


def test_output_folder(folder):
    fj.check_output_dir(folder / "d", what="--out-dir")
    fj.check_output_dir(folder / "new" / "deeper", what="--out-dir")
    refused(fj.check_output_dir, folder / "f", "is a file", what="--out-dir")
    refused(fj.check_output_dir, folder / "f" / "sub", "f is not a folder", what="--out-dir")
    assert sorted(p.name for p in folder.iterdir()) == ["d", "f"]


def test_input_file_and_checkpoint(folder):
    fj.check_input_file(folder / "f", what="--params")
    refused(fj.check_input_file, folder / "nope.json", "no such file", what="--params")
    refused(fj.check_input_file, folder / "d", "not a regular file", what="--params")
    fj.check_checkpoint(folder / "ck.npz", what="--checkpoint")  # new: fine
    fj.check_checkpoint(folder / "f", what="--checkpoint")  # existing: readable and writable
    refused(fj.check_checkpoint, folder / "d", "is a folder", what="--checkpoint")


def test_load_npz(folder):
    np.savez(folder / "ok.npz", a=np.arange(3.0), b=np.asarray("text"))
    data = fj.load_npz(folder / "ok.npz", what="checkpoint", fix="start over")
    assert data["a"].tolist() == [0.0, 1.0, 2.0] and str(data["b"]) == "text"
    np.save(folder / "one.npy", np.zeros(2))
    (folder / "zip.npz").write_bytes(b"PK\003\004x")
    for name in ("f", "one.npy", "zip.npz", "missing.npz"):
        path = folder / name
        with pytest.raises(ValueError, match=f"checkpoint {re.escape(str(path))}: .*; start over"):
            fj.load_npz(path, what="checkpoint", fix="start over")
        with pytest.raises(ValueError) as info:
            fj.load_npz(path, what="checkpoint", fix="start over")
        assert "pickle" not in str(info.value)
