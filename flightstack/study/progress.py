"""A progress line with rate and ETA on a terminal (`[12/60 runs, 3.1 runs/s, ETA 0:15]`), silent when piped."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import TextIO

#: The line is redrawn at most this often, s.
REDRAW_INTERVAL_S = 0.2


def clock_text(seconds: float) -> str:
    """H:MM:SS or M:SS for a duration in s."""
    total = max(0, int(round(seconds)))
    hours, rest = divmod(total, 3600)
    minutes, secs = divmod(rest, 60)
    return f"{hours}:{minutes:02d}:{secs:02d}" if hours else f"{minutes}:{secs:02d}"


def progress_text(done: int, total: int, elapsed_s: float) -> str:
    """The bar's text after `done` of `total` runs in elapsed_s wall seconds."""
    rate = done / elapsed_s if elapsed_s > 0 else 0.0
    eta = clock_text((total - done) / rate) if rate > 0 else "?"
    return f"[{done}/{total} runs, {rate:.1f} runs/s, ETA {eta}]"


class Progress:
    """Counts finished runs and redraws one line on `stream` when it is a terminal (never when piped)."""

    def __init__(self, total: int, stream: TextIO | None = None, clock: Callable[[], float] = time.monotonic,
                 enabled: bool | None = None) -> None:
        self.stream = stream or sys.stderr
        self.total = total
        self.done = 0
        self.clock = clock
        self.start = clock()
        self._drawn = -REDRAW_INTERVAL_S
        if enabled is None:
            enabled = self.stream.isatty() and sys.stdout.isatty()
        self.enabled = enabled

    def update(self, runs: int) -> None:
        """Count `runs` more finished runs and redraw when due."""
        self.done += runs
        now = self.clock()
        if self.enabled and (now - self._drawn >= REDRAW_INTERVAL_S or self.done >= self.total):
            self._drawn = now
            self.stream.write("\r" + progress_text(self.done, self.total, now - self.start))
            self.stream.flush()

    def close(self) -> None:
        """End the line (terminal only)."""
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()
