"""A minimal progress line for long runs (sweeps, tuning), written to stderr."""

from __future__ import annotations

import sys
import time


class Progress:
    """``with Progress(total, "sweep") as bar: bar.update(n, note)`` prints one updating line.

    Disabled (silent) when ``enabled`` is False; on a non-terminal it prints a line per update.
    """

    def __init__(self, total: int, label: str = "", enabled: bool = True, stream=None):
        self.total, self.label, self.enabled = int(total), label, enabled
        self.stream = sys.stderr if stream is None else stream
        self.done = 0
        self.start = time.perf_counter()
        self._tty = hasattr(self.stream, "isatty") and self.stream.isatty()

    def update(self, n: int = 1, note: str = "") -> None:
        self.done += n
        if not self.enabled:
            return
        frac = self.done / max(self.total, 1)
        width = 24
        bar = "#" * round(frac * width) + "-" * (width - round(frac * width))
        elapsed = time.perf_counter() - self.start
        left = f"{elapsed / frac - elapsed:6.1f}s left" if frac > 0 else "   ...  left"
        line = (
            f"{self.label} [{bar}] {self.done}/{self.total} {elapsed:6.1f}s elapsed, {left} {note}"
        )
        if self._tty:
            self.stream.write("\r" + line)
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if self.enabled and self._tty:
            self.stream.write("\n")
            self.stream.flush()
        return False
