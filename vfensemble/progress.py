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
