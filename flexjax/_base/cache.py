"""flexjax's cache folder, and the switch of its on-disk caches (compiled executables:
JAX's compilation cache, flexjax's stored programs)."""

from __future__ import annotations

import os
from pathlib import Path

# FLEXJAX_COMPILATION_CACHE: the values that turn the compilation cache on and off
CACHE_ON = ("1", "on", "true", "yes")
CACHE_OFF = ("0", "off", "false", "no")


def compilation_cache_wanted() -> bool:
    """``$FLEXJAX_COMPILATION_CACHE`` read (default on): ``ValueError`` naming the variable,
    its value and the accepted values for any other word (a typo must not leave it on)."""
    value = os.environ.get("FLEXJAX_COMPILATION_CACHE", "1")
    word = value.strip().lower()
    if word in CACHE_ON or word in CACHE_OFF:
        return word in CACHE_ON
    raise ValueError(
        f"FLEXJAX_COMPILATION_CACHE = {value!r}; allowed: {' / '.join(CACHE_ON)} (on, the "
        f"default) or {' / '.join(CACHE_OFF)} (off)"
    )


def cache_root() -> Path:
    """flexjax's cache folder: ``$FLEXJAX_CACHE_DIR``, else ``~/.cache/flexjax``."""
    return Path(os.environ.get("FLEXJAX_CACHE_DIR") or Path.home() / ".cache" / "flexjax")
