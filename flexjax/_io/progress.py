"""A minimal progress line for long runs (sweeps, tuning), written to stderr."""

from __future__ import annotations

import math
import sys
import time


class Progress:
    """``with Progress(total, "sweep") as bar: bar.update(n, note)`` prints one updating line.

    Disabled (silent) when ``enabled`` is False. On a non-terminal (a log file, a pipe) it
    prints a line only where the count crosses a tenth of the total, ``LOG_EVERY_S`` after
    the last line, or at the end: at most ~10 lines plus one per 10 s.
    """

    LOG_EVERY_S = 10.0

    def __init__(self, total: int, label: str = "", enabled: bool = True, stream=None):
        self.total, self.label, self.enabled = int(total), label, enabled
        self.stream = sys.stderr if stream is None else stream
        self.done = 0
        self.start = time.perf_counter()
        self._tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self._logged = (-1, -math.inf)  # (tenth, time) of the last line on a non-terminal

    def update(self, n: int = 1, note: str = "") -> None:
        self.done += n
        if not self.enabled:
            return
        frac = self.done / max(self.total, 1)
        now = time.perf_counter()
        tenth = math.floor(10 * min(frac, 1.0))
        if not self._tty:
            due = tenth > self._logged[0] or now - self._logged[1] >= self.LOG_EVERY_S
            if not (due or self.done >= self.total):
                return
            self._logged = (tenth, now)
        width = 24
        bar = "#" * round(frac * width) + "-" * (width - round(frac * width))
        elapsed = now - self.start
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
