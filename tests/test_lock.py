"""An output folder is held by one run at a time (flexjax.hold_folder; flexjax tune)."""

import os
import subprocess
import sys

import pytest

import flexjax as fj
from experiments import cli


def test_a_live_holder_is_refused_and_a_stale_lock_taken_over(tmp_path):
    folder = tmp_path / "out"
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        folder.mkdir()
        (folder / ".flexjax.lock").write_text(f"{sleeper.pid}\n")
        with pytest.raises(ValueError, match=f"--out-dir {folder} is in use by another run "
                           f"\\(process {sleeper.pid}"):  # fmt: skip
            with fj.hold_folder(folder, what="--out-dir"):
                pass
    finally:
        sleeper.kill()
        sleeper.wait()
    # the holder is gone (killed): its lock is stale and taken over, then removed
    with fj.hold_folder(folder) as held:
        assert (held / ".flexjax.lock").read_text().strip() == str(os.getpid())
    assert not (folder / ".flexjax.lock").exists()


def test_a_folder_created_for_a_refused_run_is_not_left_behind(tmp_path):
    folder = tmp_path / "new"
    with pytest.raises(RuntimeError):
        with fj.hold_folder(folder):
            raise RuntimeError("refused")
    assert not folder.exists()


def test_tune_on_a_held_folder_is_one_line(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        (tmp_path / "t").mkdir()
        (tmp_path / "t" / ".flexjax.lock").write_text(f"{sleeper.pid}\n")
        assert cli.main(["tune", "--out-dir", "t", "--quiet", "--price", "model"]) == 2
    finally:
        sleeper.kill()
        sleeper.wait()
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out-dir t is in use by another run" in err[0], err
