"""Cost of slicing kernel launches for Ctrl-C: sliced against one launch.

`run_chunk` launches the kernel in slices of about `SLICE_S` wall seconds so that Ctrl-C acts
within about that time. This times the same members with the default slicing and with a
single launch, interleaved, `--repeats` times, and reports the median ratio and the number
of launches.

Usage: python benchmarks/slicing.py [--members 1000] [--steps 5600] [--repeats 3]
       [--slice-s S] [--out benchmarks/results]
Writes slicing.json.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

import vfensemble.kernels as kernels
from vfensemble.io import write_json_atomic
from vfensemble.run.bench import bench_ensemble
from vfensemble.run.simulate import initial_state


def timed(ens, y0, steps: int, sliced: bool) -> tuple[float, int]:
    launches = []
    kernel = kernels.build(3, "moving", "global")

    def counting(*args):
        launches.append(1)
        return kernel(*args)

    saved = (kernels.SLICE_S, kernels.FIRST_SLICE_STEPS, kernels.build)
    kernels.build = lambda *a, **k: counting
    if not sliced:
        kernels.SLICE_S, kernels.FIRST_SLICE_STEPS = float("inf"), steps
    try:
        t0 = time.perf_counter()
        kernels.run_chunk(ens.values, 3, "moving", "global", y0, steps, 50, 0.01,
                          steps // 50 + 1)
        return time.perf_counter() - t0, len(launches)
    finally:
        kernels.SLICE_S, kernels.FIRST_SLICE_STEPS, kernels.build = saved


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--members", type=int, default=1000)
    ap.add_argument("--steps", type=int, default=5600)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--slice-s", type=float, default=None, help="SLICE_S to test")
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results"))
    a = ap.parse_args()
    kernels.init()
    if a.slice_s is not None:
        kernels.SLICE_S = a.slice_s
    ens = bench_ensemble(a.members)
    y0 = initial_state(ens)
    timed(ens, y0, 2, True)  # compile outside the timings
    rows = []
    for _ in range(a.repeats):
        s_sliced, launches = timed(ens, y0, a.steps, True)
        s_one, _ = timed(ens, y0, a.steps, False)
        rows.append({"sliced_s": s_sliced, "one_launch_s": s_one, "launches": launches})
    ratio = float(np.median([r["one_launch_s"] / r["sliced_s"] for r in rows]))
    res = {"members": a.members, "steps": a.steps, "slice_s": kernels.SLICE_S,
           "runs": rows, "sliced_speed_over_one_launch": ratio}
    print(f"{a.members} members x {a.steps} steps: sliced ({rows[0]['launches']} launches) "
          f"at {ratio:.3f} x the speed of one launch (median of {a.repeats})")
    write_json_atomic(a.out / "slicing.json", res)


if __name__ == "__main__":
    main()
