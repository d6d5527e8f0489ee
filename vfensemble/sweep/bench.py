"""Measure a sweep against the bare kernel on the same members.

`python -m vfensemble.sweep.bench SPEC.toml OUT` runs every launch of SPEC (`launch_shards`
shards each, as a local sweep groups them) twice, alternating launch by launch so that a
noisy shared machine loads both passes alike: once bare (members built, one kernel launch,
results dropped) and once as the sweep does it (kernel, regimes, f0, asymmetry,
classifier, Parquet encoded in the analysis threads, atomic writes). Prints JSON: seconds
of each and the overhead.
"""

from __future__ import annotations

import json
import resource
import sys
import time
from pathlib import Path

from .lock import folder_lock
from .members import joined, shard_members
from .run import check_folder, launch_shards, prepare_folder, run_shards
from .shards import write_shard
from .spec import SweepSpec, load_spec


def bare_launch(spec: SweepSpec, indices: list[int]) -> float:
    """Seconds to build shards `indices` and integrate them in one launch, nothing else."""
    from ..run.simulate import iter_chunks

    t0 = time.perf_counter()
    ens = joined([shard_members(spec, i)[0] for i in indices])
    for _ in iter_chunks(ens, duration_ms=spec.duration_ms, dt_ms=spec.dt_ms,
                         fs_hz=spec.fs_hz, chunk_members=len(ens)):
        pass
    return time.perf_counter() - t0


def compare(spec: SweepSpec, out: str | Path) -> dict:
    from ..kernels import init

    init("cpu")
    group = launch_shards(spec)
    bare_launch(spec, [0])  # compile once, outside both clocks
    list(run_shards(spec, [0]))  # and import the analysis stack once
    out = Path(out)
    check_folder(spec, out, resume=False)
    out.mkdir(parents=True, exist_ok=True)
    bare = full = 0.0
    with folder_lock(out):
        pending = prepare_folder(spec, out, resume=False).pending
        for k in range(0, len(pending), group):
            indices = pending[k:k + group]
            bare += bare_launch(spec, indices)
            t0 = time.perf_counter()
            for res in run_shards(spec, indices):
                write_shard(out, res.index, res.parquet)
            full += time.perf_counter() - t0
    return {"members": spec.members, "shards": len(pending), "shard_members": spec.shard_members,
            "shards_per_launch": group, "bare_kernel_s": bare, "sweep_s": full,
            "overhead": full / bare - 1.0, "sweep_members_per_s": spec.members / full,
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0}


if __name__ == "__main__":
    print(json.dumps(compare(load_spec(sys.argv[1]), sys.argv[2]), indent=2))
