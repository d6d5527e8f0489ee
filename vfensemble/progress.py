"""Progress reporting on stderr, never stdout (stdout stays clean for piping)."""

from __future__ import annotations

import sys
import time


class Progress:
    """A minimal members/s progress line on stderr; silent when stderr is not a terminal
    unless `force` is set, and silent for runs shorter than `min_seconds`."""

    def __init__(self, total: int, label: str = "members", *, enabled: bool = True,
                 min_seconds: float = 1.0, force: bool = False) -> None:
        self.total = int(total)
        self.label = label
        self.done = 0
        self.t0 = time.perf_counter()
        self.enabled = enabled and (force or sys.stderr.isatty())
        self.min_seconds = min_seconds
        self._shown = False

    def update(self, n: int) -> None:
        self.done += int(n)
        if not self.enabled:
            return
        elapsed = time.perf_counter() - self.t0
        if elapsed < self.min_seconds and self.done < self.total:
            return
        rate = self.done / elapsed if elapsed > 0 else float("inf")
        frac = self.done / self.total if self.total else 1.0
        bar = "#" * int(30 * frac)
        sys.stderr.write(
            f"\r[{bar:<30}] {self.done}/{self.total} {self.label} {rate:,.0f} {self.label}/s"
        )
        sys.stderr.flush()
        self._shown = True

    def close(self) -> None:
        if self._shown:
            sys.stderr.write("\n")
            sys.stderr.flush()


LONG_RUN_S = 60.0  # a run expected to take longer than this says so when it starts


def format_duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.0f} min"
    if seconds < 2 * 86400:
        return f"{seconds / 3600:.1f} h"
    return f"{seconds / 86400:.1f} days"


def warn_long_run(seconds: float, what: str) -> None:
    """One line on stderr (terminal or not) for a run expected to exceed LONG_RUN_S."""
    if seconds > LONG_RUN_S:
        sys.stderr.write(f"warning: {what} will take about {format_duration(seconds)} at the "
                         f"speed just measured (Ctrl-C stops it)\n")
        sys.stderr.flush()
