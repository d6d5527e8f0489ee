"""First-compile time of the kernels against n, and their speeds.

For each n: the wall time of the first call (compile + a 10-step launch) of the unrolled
kernel (n <= UNROLL_MAX_N) in its two forms, SIMD lanes ("lanes", the default for
n <= LANES_MAX_N) and one member per loop iteration ("scalar"), and of the looped one, with
an empty Taichi cache (a fresh VFENSEMBLE_CACHE), then the speed of the three on the same
members, interleaved, at n = 1, 3 and 5. An n-segment chain is the nominal cover split into
n segments (as the n = 5 test case).

Usage: python benchmarks/compile_time.py [--lanes 3,5] [--scalar 3,5] [--looped 3,10,30]
       [--out benchmarks/results]
Writes compile_time.json.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np


def chain(n: int):
    """The nominal cover split into n segments (after Wong et al. 1991 for n = 5)."""
    from vfensemble.model.params import ParameterSet, nominal

    nom = nominal()

    def per_layer(a, count=n, scale=1.0):
        return np.broadcast_to(a[:, :, :1] * scale, (2, 2, count)).copy()

    s = 3.0 / n
    return ParameterSet(
        m=per_layer(nom.m, scale=s), k=per_layer(nom.k, scale=s),
        kappa_s=np.full((2, n), s * 0.00067), kappa=per_layer(nom.kappa, n + 1),
        c=per_layer(nom.c, scale=s),
        d=np.broadcast_to(np.linspace(0.0045, 0.032, n), (2, 2, n)).copy(),
        zeta_open=np.full((2, 2, n), 0.4), zeta_closed=np.full((2, 2, n), 0.8),
        m_body=nom.m_body, k_body=nom.k_body, zeta_body=nom.zeta_body,
        L=np.full(n, 1.2 / n), w=np.full(n, 0.15), Ps=0.008, name=f"chain{n}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lanes", default="3,5")
    ap.add_argument("--scalar", default="3,5")
    ap.add_argument("--looped", default="3,10,30")
    ap.add_argument("--members", type=int, default=400)
    ap.add_argument("--steps", type=int, default=2800)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results"))
    a = ap.parse_args()
    os.environ["VFENSEMBLE_CACHE"] = tempfile.mkdtemp(prefix="vf-compile-")
    import vfensemble.kernels as kernels
    from vfensemble.io import write_json_atomic
    from vfensemble.model.ensemble import Ensemble
    from vfensemble.run.simulate import initial_state

    kernels.init()
    limit = kernels.UNROLL_MAX_N

    forms = {"lanes": (10**6, kernels.LANES), "scalar": (10**6, 0), "looped": (-1, 0)}

    def run(ens, n: int, kind: str, steps: int) -> float:
        """Seconds of one run_chunk of `ens` in form `kind`."""
        kernels.UNROLL_MAX_N, lanes = forms[kind]
        try:
            t0 = time.perf_counter()
            kernels.run_chunk(ens.values, n, "moving", "global", initial_state(ens), steps,
                              50, 0.01, steps // 50 + 1, lanes=lanes)
            return time.perf_counter() - t0
        finally:
            kernels.UNROLL_MAX_N = limit

    res = {"unroll_max_n": limit, "lanes": kernels.LANES, "compile_s": []}
    for kind in forms:
        for n in (int(x) for x in getattr(a, kind).split(",") if x):
            s = run(Ensemble.from_sets([chain(n)]), n, kind, 10)
            res["compile_s"].append({"kernel": kind, "n": n, "seconds": s})
            print(f"{kind:>8} n={n:<3} first call {s:7.1f} s", flush=True)
    from vfensemble.model.params import preset
    from vfensemble.run.bench import bench_ensemble

    rng = np.random.default_rng(0)
    for n in (1, 3, 5):  # n = 3: the bench's members; n = 1 (the three-mass model) and 5 (a
        # chain): the set with its masses varied
        base = preset("three-mass") if n == 1 else chain(n)
        ens = bench_ensemble(a.members) if n == 3 else Ensemble.from_sets(
            [base.scaled(m=f) for f in rng.uniform(0.8, 1.2, a.members)])
        for kind in forms:  # compile outside the timings
            run(ens, n, kind, 2)
        rows = [{kind + "_s": run(ens, n, kind, a.steps) for kind in forms}
                for _ in range(a.repeats)]
        speed = {"members": a.members, "steps": a.steps, "runs": rows}
        for kind in ("lanes", "looped"):  # > 1: faster than the scalar form
            speed[f"{kind}_over_scalar"] = float(np.median([r["scalar_s"] / r[kind + "_s"]
                                                            for r in rows]))
            print(f"n = {n}: the {kind} kernel runs at {speed[kind + '_over_scalar']:.2f} x "
                  f"the scalar one's speed (median of {a.repeats})")
        res[f"speed_n{n}"] = speed
    res["load_average_end"] = os.getloadavg()[0]
    write_json_atomic(a.out / "compile_time.json", res)


if __name__ == "__main__":
    main()
