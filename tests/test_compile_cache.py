"""The command line's compilation cache: an entry that cannot be read is replaced, not re-read
(and warned about) on every later run."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PROGRAM = """
import sys, warnings, jax, jax.numpy as jnp
import flexjax as fj
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
fj.use_compilation_cache(sys.argv[1])
with warnings.catch_warnings(record=True) as seen:
    warnings.simplefilter("always")
    jax.jit(lambda x: jnp.sin(x) * 3.0 + 1.0)(jnp.ones(7)).block_until_ready()
print(sum("Error reading persistent" in str(w.message) for w in seen))
"""


def _unreadable_entries_warned(folder: Path) -> int:
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_COMPILATION_CACHE")}
    env["PYTHONPATH"] = str(ROOT)
    proc = subprocess.run([sys.executable, "-c", PROGRAM, str(folder)], capture_output=True,
                          text=True, timeout=120, env=env)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    return int(proc.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_a_truncated_entry_is_rewritten_once(tmp_path):
    folder = tmp_path / "xla"
    assert _unreadable_entries_warned(folder) == 0  # compiled and written
    entries = sorted(folder.glob("*-cache"))
    assert entries
    for entry in entries:  # a process killed while writing: truncated files
        entry.write_bytes(entry.read_bytes()[:20])
    assert _unreadable_entries_warned(folder) == len(entries)  # warned once, recompiled
    assert _unreadable_entries_warned(folder) == 0  # the entries were replaced
