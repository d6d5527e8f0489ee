"""The Taichi kernel against the plain C yardstick, side by side in one run.

Builds ../shared/yardstick/vf_ens.c (gcc -O3 -march=native -fopenmp) into the user cache,
checks that both integrators agree (edges within 1e-12 cm on the first 8 members over the
first 50 ms), then times the kernel (its default form: members in SIMD lanes), its
one-member-per-iteration form, that form's shared-constants variant (every constant but m and
k read from member 0, as the C code shares them) and the C code interleaved, `--repeats` times
per size, and reports medians of the per-repeat ratios (`vfensemble.run.yardstick.compare`).

Usage: python benchmarks/yardstick.py [DIR] [--sizes 1000,10000] [--steps 28000]
       [--repeats 3] [--threads T] [--out benchmarks/results] [--name yardstick.json]
Writes one JSON object, as `vfensemble bench --yardstick DIR --json` prints.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from vfensemble.io import write_json_atomic
from vfensemble.kernels import init
from vfensemble.run.yardstick import N_STEPS, compare, format_compare


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dir", nargs="?", default="../shared/yardstick")
    ap.add_argument("--sizes", default="1000,10000")
    ap.add_argument("--steps", type=int, default=N_STEPS)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results"))
    ap.add_argument("--name", default="yardstick.json", help="result file name")
    a = ap.parse_args()
    init("cpu", a.threads)
    sizes = tuple(int(s) for s in a.sizes.split(","))
    res = compare(Path(a.dir), sizes, a.repeats, a.threads, a.steps)
    print(format_compare(res))
    a.out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(a.out / a.name, res)


if __name__ == "__main__":
    main()
