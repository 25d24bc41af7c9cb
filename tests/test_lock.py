"""An output folder is held by one run at a time (flexjax.hold_folder; flexjax tune): the
kernel's flock, released with its process, so a lock file's text never decides (the
reliability pass's item 3: huge numbers, 0, PID 1, a reused PID, nested blocks, the two
races, the parents of a refused --out-dir)."""

import os
import subprocess
import sys
import textwrap
import threading

import pytest

import flexjax as fj
from experiments import cli
from flexjax._io import lock as lock_module

HOLDER = textwrap.dedent("""
    import sys, time
    import flexjax as fj
    with fj.hold_folder(sys.argv[1], what="--out-dir"):
        print("held", flush=True)
        time.sleep(60)
""")


@pytest.fixture
def holder():
    """Start a process that holds a folder (it prints "held" once it does)."""
    started = []

    def start(folder):
        p = subprocess.Popen([sys.executable, "-c", HOLDER, str(folder)], stdout=subprocess.PIPE,
                             text=True)  # fmt: skip
        assert p.stdout.readline().strip() == "held"
        started.append(p)
        return p

    yield start
    for p in started:
        p.kill()
        p.wait()


def test_a_live_holder_is_refused_and_its_lock_ends_with_it(tmp_path, holder):
    folder = tmp_path / "out"
    p = holder(folder)
    with pytest.raises(ValueError, match=rf"--out-dir {folder} is in use by another run "
                       rf"\(process {p.pid} since .*stop that process"):  # fmt: skip
        with fj.hold_folder(folder, what="--out-dir"):
            pass
    p.kill()
    p.wait()  # killed: the kernel released its lock; the file it left is taken over
    with fj.hold_folder(folder) as held:
        assert f"process {os.getpid()} " in (held / ".flexjax.lock").read_text()
    assert not (folder / ".flexjax.lock").exists()


@pytest.mark.parametrize("text", ["99999999999999999999", "2147483648", "0", "1", "-5", "",
                                  "abc", f"{os.getppid()}"])  # fmt: skip
def test_a_lock_file_no_process_holds_is_taken_over(tmp_path, text):
    """Whatever a left-over lock file says (a huge number, 0, PID 1, a live process that is
    not a run: the parent of this test), nobody holds its lock: the folder is entered."""
    folder = tmp_path / "out"
    folder.mkdir()
    (folder / ".flexjax.lock").write_text(text + "\n")
    with fj.hold_folder(folder):
        pass
    assert not (folder / ".flexjax.lock").exists()


def test_tune_on_a_held_folder_is_one_line(tmp_path, monkeypatch, capsys, holder):
    monkeypatch.chdir(tmp_path)
    holder(tmp_path / "t")
    assert cli.main(["tune", "--out-dir", "t", "--quiet", "--price", "model"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out-dir t is in use by another run" in err[0], err


def _refused_from_another_process(folder) -> bool:
    code = "import sys, flexjax as fj\ntry:\n    with fj.hold_folder(sys.argv[1]): pass\n" \
           "except ValueError:\n    sys.exit(3)\n"  # fmt: skip
    return subprocess.run([sys.executable, "-c", code, str(folder)]).returncode == 3


@pytest.mark.slow  # two subprocesses (2 s)
def test_nested_blocks_hold_the_folder_until_the_outermost_ends(tmp_path):
    folder = tmp_path / "out"
    with fj.hold_folder(folder):
        with fj.hold_folder(folder):
            pass
        assert (folder / ".flexjax.lock").exists()
        assert _refused_from_another_process(folder)  # still held after the inner block
    assert not _refused_from_another_process(folder)


@pytest.mark.slow  # two subprocesses (2 s)
def test_a_lock_file_replaced_between_open_and_lock_is_opened_again(tmp_path, monkeypatch):
    """Race 1 and 2 of the issue: run A opens the lock file, then (a delay injected) run B
    takes the folder, finishes and removes the file, and run C takes it anew. A must not
    lock the removed file and enter beside C: it sees the path is another file, opens it
    again and is refused while C holds it."""
    folder = tmp_path / "out"
    folder.mkdir()
    (folder / ".flexjax.lock").write_text("")
    entered, c_holds = threading.Event(), threading.Event()
    calls = {"n": 0}

    def delayed():
        calls["n"] += 1
        if calls["n"] == 1 and threading.current_thread().name == "A":
            entered.set()
            assert c_holds.wait(30)

    monkeypatch.setattr(lock_module, "_after_open", delayed)
    outcome = {}

    def run_a():
        try:
            with fj.hold_folder(folder):
                outcome["a"] = "entered"
        except ValueError:
            outcome["a"] = "refused"

    a = threading.Thread(target=run_a, name="A")
    a.start()
    assert entered.wait(30)
    # B: another process takes the folder and leaves (removing the file); then C holds it
    assert not _refused_from_another_process(folder)
    code = ("import sys, time, flexjax as fj\nwith fj.hold_folder(sys.argv[1]):\n"
            "    print('held', flush=True)\n    time.sleep(30)\n")  # fmt: skip
    c = subprocess.Popen([sys.executable, "-c", code, str(folder)], stdout=subprocess.PIPE,
                         text=True)  # fmt: skip
    try:
        assert c.stdout.readline().strip() == "held"
        c_holds.set()
        a.join(30)
        assert outcome["a"] == "refused"
    finally:
        c.kill()
        c.wait()


def test_a_refused_run_leaves_none_of_the_folders_it_made(tmp_path, monkeypatch):
    """--out-dir a/b/c refused (inside the block, or at the lock): c, and the a/ and a/b/
    made for it, are removed; a folder that was there stays."""
    with pytest.raises(RuntimeError):
        with fj.hold_folder(tmp_path / "a" / "b" / "c"):
            raise RuntimeError("refused")
    assert sorted(p.name for p in tmp_path.iterdir()) == []

    def held(lock, folder, what):
        raise ValueError("in use")

    monkeypatch.setattr(lock_module, "_acquire", held)
    (tmp_path / "kept").mkdir()
    with pytest.raises(ValueError, match="in use"):
        with fj.hold_folder(tmp_path / "kept" / "x" / "y"):
            pass
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kept"]
    assert list((tmp_path / "kept").iterdir()) == []
