"""The sweep keeps freed memory in its heap: a shard's temporaries reuse pages instead of
faulting fresh ones in (vfensemble/sweep/heap.py)."""

import resource
import sys

import numpy as np
import pytest

from vfensemble.sweep.heap import keep_freed_memory


def faults_of_a_fresh_array(n_bytes: int) -> int:
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    a = np.ones(n_bytes // 8)  # every page touched
    after = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    del a
    return after - before


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_a_freed_block_is_reused_without_faults():
    if not keep_freed_memory():
        pytest.skip("not glibc")
    assert keep_freed_memory()  # once per process, then it says so again
    # Without it the second array below faulted in a third of its pages (glibc raises its
    # thresholds only as far as the blocks freed so far, and trims the heap top).
    size = 6 * 2**20  # one shard's kernel output, 256 members x 500 samples x 6 channels
    faults_of_a_fresh_array(size)  # the heap grows to hold it once
    pages = size // 4096
    assert faults_of_a_fresh_array(size) < pages // 10  # was ~ every page (1536)
