"""Keep the memory a sweep frees in its process's heap (glibc), so that it is reused.

Why: a shard's analysis makes about a hundred numpy temporaries of 0.1-6 MB, and its
kernel launch a 6 MB output array. glibc serves an allocation above its mmap threshold
(128 kB at start, raised by itself only as far as the largest block freed so far) with
fresh pages from the kernel and unmaps them on free, so every page of every temporary
is faulted in anew, every time. On the shared 2-core AMD EPYC VM measured, a minor fault
costs about 5 us: `(x - x.mean(-1, keepdims=True)) * w` on a 3 MB array took 8.6 ms in
fresh memory (1487 faults) and 0.83 ms with freed memory kept, the arithmetic itself
0.8 ms. Raising the mmap threshold to `MMAP_THRESHOLD_B` and the trim threshold to
`TRIM_THRESHOLD_B` keeps the blocks in the heap; the process's resident memory then stays
at the peak of its working set (one shard's arrays: tens of MB) instead of breathing.

Process-wide and for good (glibc's settings); sweeps call it in the process that runs
shards (`run_shard`: here, or a Dask worker). Elsewhere (another libc, another OS) it
does nothing.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

M_TRIM_THRESHOLD = -1  # glibc's mallopt parameters (malloc.h)
M_MMAP_THRESHOLD = -3
MMAP_THRESHOLD_B = 64 * 2**20  # blocks below this come from the heap (a shard's arrays)
TRIM_THRESHOLD_B = 512 * 2**20  # free memory at the heap's top kept up to this

_done: list[bool] = []


def keep_freed_memory() -> bool:
    """Set glibc's mmap and trim thresholds once per process (module docstring); True
    when they are set (now or before), False where the C library is not glibc."""
    if _done:
        return _done[0]
    ok = False
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
            mallopt = libc.mallopt
        except (OSError, AttributeError):
            mallopt = None
        if mallopt is not None:
            mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
            ok = bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_B)) and bool(
                mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD_B))
    _done.append(ok)
    return ok
