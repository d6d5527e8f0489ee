"""A Ctrl-C that is not lost: CPython drops an exception raised inside a weakref callback
or a `__del__` ("Exception ignored in ..." on stderr), so a KeyboardInterrupt that lands
while the garbage collector runs one would let a long sweep run on. `interrupt_latch`
remembers every SIGINT, and its `check` raises the interrupt at the next safe point
(between shards) if it was swallowed."""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager


class Latch:
    """Whether a SIGINT arrived while the latch was set."""

    def __init__(self) -> None:
        self.requested = False

    def check(self) -> None:
        """Raise KeyboardInterrupt if a SIGINT arrived (swallowed or not)."""
        if self.requested:
            raise KeyboardInterrupt


@contextmanager
def interrupt_latch() -> Iterator[Latch]:
    """While active, a SIGINT raises KeyboardInterrupt as Python's own handler does and is
    remembered in the latch. Installed only in the main thread over Python's default
    handler: a caller's own SIGINT handler (or SIGINT ignored) is left as it is."""
    latch = Latch()
    if (threading.current_thread() is not threading.main_thread()
            or signal.getsignal(signal.SIGINT) is not signal.default_int_handler):
        yield latch
        return

    def handler(signum: int, frame: object) -> None:
        latch.requested = True
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield latch
    finally:
        signal.signal(signal.SIGINT, previous)
