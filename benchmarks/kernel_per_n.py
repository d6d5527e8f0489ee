"""Kernel speed per model size n against the SIMD C yardstick, in one run.

For each n (segments per layer) an ensemble of the nominal cover split into n segments
(`compile_time.chain`, m and k jittered by U[0.9, 1.1] per member) runs in each kernel form
that exists for it: SIMD lanes (the default for n <= LANES_MAX_N), one member per iteration
(unrolled, n <= UNROLL_MAX_N) and the looped kernel (n > UNROLL_MAX_N, the default there).
In the same repeats `vf_ens_simd.c` runs the yardstick's n = 3 members. The SIMD C has n = 3
only; its equivalent at n is its rate times S(3)/S(n), S = 4(2n + 1) state variables (the
work of one right-hand side grows with the number of masses), so "x SIMD-C equiv" reads as
the kernel/SIMD-C ratio would if the C code existed for that n.

Usage: python benchmarks/kernel_per_n.py [--ns 1,2,3,4,5,10,30] [--members 1000]
       [--steps 2000] [--repeats 3] [--threads 2] [--out benchmarks/results]
Writes kernel_per_n.json.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np
from compile_time import chain

import vfensemble.kernels as kernels
from vfensemble.io import write_json_atomic
from vfensemble.kernels import StateLayout, init
from vfensemble.model.ensemble import Ensemble
from vfensemble.run import yardstick as ys
from vfensemble.run.simulate import initial_state


def ensemble(n: int, members: int) -> Ensemble:
    base = chain(n)
    rng = np.random.default_rng(n)
    return Ensemble.from_arrays(n, base=base,
                                m=base.m[None] * rng.uniform(0.9, 1.1, (members, 2, 2, n)),
                                k=base.k[None] * rng.uniform(0.9, 1.1, (members, 2, 2, n)))


def forms(n: int) -> dict[str, dict]:
    if n > kernels.UNROLL_MAX_N:  # the default lanes, and one member per block
        return {"looped": {}, "looped_one": {"lanes": 1}}
    return {"lanes": {"lanes": kernels.body_cover.default_lanes(1)}, "one_member": {"lanes": 0}}


def run(ens: Ensemble, y0: np.ndarray, steps: int, **form) -> float:
    t0 = time.perf_counter()
    kernels.run_chunk(ens.values, ens.n, ens.body, ens.aero, y0, steps, 50, 0.01,
                      steps // 50 + 1, **form)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ns", default="1,2,3,4,5,10,30")
    ap.add_argument("--members", type=int, default=1000)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--yardstick", type=Path, default=Path("../shared/yardstick"))
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results"))
    a = ap.parse_args()
    init("cpu", a.threads)
    ns = [int(x) for x in a.ns.split(",")]
    nom = ys.check_folder(a.yardstick)
    simd = ys.build_library(a.yardstick, "simd")
    m, k = ys.members(a.members, nom)
    cases = {}
    for n in ns:
        ens = ensemble(n, a.members)
        y0 = initial_state(ens)
        for form in forms(n).values():  # compile outside the timings
            run(ens.subset(slice(0, 2)), y0[:2], 2, **form)
        cases[n] = (ens, y0)
    times: dict[str, list[float]] = {"simd": []}
    for _ in range(a.repeats):
        times["simd"].append(ys.run_c(simd, m, k, nom, a.steps, a.threads, "simd")[1])
        for n, (ens, y0) in cases.items():
            for name, form in forms(n).items():
                times.setdefault(f"{n}:{name}", []).append(run(ens, y0, a.steps, **form))
    rate = lambda t: a.members * a.steps / t  # noqa: E731  member-steps/s
    simd_s = np.array(times["simd"])
    rows = []
    for n in ns:
        scale = StateLayout(3).size / StateLayout(n).size
        row = {"n": n, "states": StateLayout(n).size}
        for name in forms(n):
            t = np.array(times[f"{n}:{name}"])
            row[f"{name}_member_steps_per_s"] = float(rate(np.median(t)))
            # per repeat: kernel rate / (SIMD C rate x S(3)/S(n)), then the median
            ratios = simd_s / t / scale
            row[f"{name}_over_simd_equiv"] = float(np.median(ratios))
            row[f"{name}_over_simd_equiv_range"] = [float(ratios.min()), float(ratios.max())]
        rows.append(row)
    res = {"machine": ys.machine(), "members": a.members, "steps": a.steps,
           "repeats": a.repeats, "threads": a.threads,
           "simd_member_steps_per_s": float(rate(np.median(simd_s))),
           "load_average": os.getloadavg()[0], "rows": rows}
    print(f"{res['machine']['cpu']}, LLVM target {res['machine']['llvm_target']}; SIMD C "
          f"(n = 3) {res['simd_member_steps_per_s'] / 1e6:.1f} M member-steps/s")
    print(f"{'n':>3} {'S':>4} {'form':>11} {'M/s':>7} {'x SIMD-C equiv':>15}")
    for row in rows:
        for name in forms(row["n"]):
            print(f"{row['n']:>3} {row['states']:>4} {name:>11} "
                  f"{row[f'{name}_member_steps_per_s'] / 1e6:>7.2f} "
                  f"{row[f'{name}_over_simd_equiv']:>15.2f}")
    a.out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(a.out / "kernel_per_n.json", res)


if __name__ == "__main__":
    main()
