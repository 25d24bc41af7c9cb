"""Strict settings for every test: 64-bit floats and no implicit rank promotion."""

import os
import sys
import tempfile

import jax

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")

sys.path.insert(0, os.path.dirname(__file__))

# Gradient prices measured by the tests go to a cache of their own, not the user's.
os.environ.setdefault("FLEXJAX_CACHE_DIR", tempfile.mkdtemp(prefix="flexjax-cache-"))
