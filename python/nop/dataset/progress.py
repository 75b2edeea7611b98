"""The progress line of a long dataset run (local or on Ray), on stderr."""

from __future__ import annotations

import sys
import time


class Progress:
    """A one-line progress bar on stderr, shown for runs longer than a second."""

    def __init__(self, label: str, enabled: bool) -> None:
        self.label, self.enabled, self.start, self.shown = label, enabled, time.perf_counter(), False
        # Redraw a terminal 4 times a second; a log file every 5 s.
        self.every = 0.25 if sys.stderr.isatty() else 5.0
        self.last = 0.0

    def __call__(self, done: int, total: int) -> None:
        now = time.perf_counter()
        elapsed = now - self.start
        if not self.enabled or (elapsed < 1.0 and done < total) or (done == total and not self.shown):
            return
        if done < total and now - self.last < self.every:
            return
        self.last = now
        rate = done / elapsed if elapsed > 0 else 0.0
        eta = (total - done) / rate if rate > 0 else float("inf")
        width = 30
        bar = "#" * int(width * done / max(total, 1))
        sys.stderr.write(f"\r{self.label} [{bar:<{width}}] {done}/{total} pairs, {rate:,.0f} pairs/s, ETA {eta:4.1f} s ")
        if done >= total:
            sys.stderr.write("\n")
        sys.stderr.flush()
        self.shown = True
