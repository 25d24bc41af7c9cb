"""The ``cma`` package, imported without what CMAES does not use."""

from __future__ import annotations

import sys


def import_cma():
    """``import cma`` without ``scipy.stats``: cma imports it only for its surrogate models'
    Kendall tau (``cma.fitness_models``, with a NumPy fallback when it is missing), which
    CMAES never uses, and it costs 1.8 s of a 2 s import. ``scipy.stats`` stays importable
    for everything else (it is hidden only while cma loads, and only if not loaded yet)."""
    if "cma" in sys.modules:
        return sys.modules["cma"]
    hide = "scipy.stats" not in sys.modules
    if hide:
        sys.modules["scipy.stats"] = None  # ``from scipy.stats import ...``: ImportError
    try:
        import cma
    finally:
        if hide and sys.modules.get("scipy.stats", 0) is None:
            del sys.modules["scipy.stats"]
    return cma
