"""Strict settings for every test: 64-bit floats and no implicit rank promotion."""

import os
import sys
import tempfile

# One compilation cache for the whole run, shared by the test workers and the subprocesses
# they start (the CLI tests, the notebooks): an executable compiled once is loaded after.
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", tempfile.mkdtemp(prefix="flexjax-xla-"))
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")

import jax  # noqa: E402

jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")

sys.path.insert(0, os.path.dirname(__file__))

# Gradient prices measured by the tests go to a cache of their own, not the user's.
os.environ.setdefault("FLEXJAX_CACHE_DIR", tempfile.mkdtemp(prefix="flexjax-cache-"))
