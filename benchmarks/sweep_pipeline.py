"""The whole sweep against `vfensemble bench` on the same model and run length, in one run.

Three cases, each timed against the bench kernel (`vfensemble.run.bench.time_taichi`: the
nominal seven-mass set with ±10 % jitter on m and k, one launch per chunk of the 2 GB
budget, results dropped) for the same number of RK4 steps per member:

- `default`: the main job's sweep (`vfensemble/data/sweeps/default.toml`, 6500 members x
  24,950 steps, shards of 256, run here as `vfensemble sweep` runs it), `--repeats` times,
  bench and sweep interleaved, the median of the per-repeat ratios;
- `1e5`: 10^5 members of the same family (`benchmarks/specs/default_1e5.toml`), a plain
  sweep in this process; bench of 10^5 members before it, a shorter bench probe after it
  (the load drifts on a shared machine);
- `launch`: bench's members (4096, 100 ms) in kernel launches of 256, 1024 and 4096
  members, interleaved `--repeats` times: what one launch per shard costs;
- `paired`: the main job's sweep launch by launch against the bare kernel on the same
  launches (`python -m vfensemble.sweep.bench`: each launch's shards integrated bare, then
  run as the sweep runs them, alternating), the comparison least disturbed by a load that
  changes within seconds;
- `1e6`: 10^6 members (`benchmarks/specs/default_1e6.toml`) on a Dask LocalCluster of
  `--workers` processes, 1 thread each, each worker's memory limited (`--memory-limit`);
  bench probes before and after it, the peak RSS of this process and of every worker.

The sweep's speed is members x steps over its wall time, everything included (members
built, kernel, analysis, Parquet files, for Dask the cluster's start). Each case records
the load average before and after every timed part; the imports and the kernel's compile
are done before any clock runs. Writes `--out` (JSON) after every case.

Usage: python benchmarks/sweep_pipeline.py [--cases default,1e5,1e6] [--repeats 3]
       [--work DIR] [--out benchmarks/results/sweep_pipeline.json] [--workers 2]
       [--memory-limit 2GB] [--probe-members 20000]
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from vfensemble.io import write_json_atomic
from vfensemble.kernels import init
from vfensemble.run.bench import PeakRSS, time_taichi
from vfensemble.run.simulate import step_plan
from vfensemble.run.yardstick import machine
from vfensemble.sweep import load_spec, run_sweep
from vfensemble.sweep.run import run_shard
from vfensemble.sweep.shards import write_shard
from vfensemble.sweep.spec import SweepSpec

ROOT = Path(__file__).resolve().parent.parent
SPECS = {"default": ROOT / "vfensemble/data/sweeps/default.toml",
         "launch": ROOT / "vfensemble/data/sweeps/default.toml",
         "paired": ROOT / "vfensemble/data/sweeps/default.toml",
         "1e5": ROOT / "benchmarks/specs/default_1e5.toml",
         "1e6": ROOT / "benchmarks/specs/default_1e6.toml"}


def load() -> float:
    return round(os.getloadavg()[0], 2)


def steps(spec: SweepSpec) -> int:
    return step_plan(spec.duration_ms, spec.dt_ms, spec.fs_hz)[2]


def bench(spec: SweepSpec, members: int) -> dict[str, Any]:
    """`vfensemble bench`'s kernel timing of `members` members for the spec's run."""
    before = load()
    run, _ = time_taichi(members, spec.duration_ms, spec.dt_ms, 2000.0)
    return {"members": members, "seconds": run["seconds"],
            "member_steps_per_s": run["member_steps_per_s"],
            "peak_rss_mb": run["peak_rss_mb"], "load": [before, load()]}


def sweep(spec: SweepSpec, out: Path, **kw: Any) -> dict[str, Any]:
    """The whole sweep of `spec` into a new folder `out` (removed afterwards)."""
    shutil.rmtree(out, ignore_errors=True)
    before = load()
    with PeakRSS() as rss:
        t0 = time.perf_counter()
        summary = run_sweep(spec, out, progress=False, **kw)
        wall = time.perf_counter() - t0
    shutil.rmtree(out, ignore_errors=True)
    return {"members": spec.members, "seconds": wall,
            "member_steps_per_s": spec.members * steps(spec) / wall,
            "summary_wall_s": summary["wall_s"], "kernel_s": summary["kernel_s"],
            "analysis_s": summary["analysis_s"], "io_s": summary["io_s"],
            "peak_rss_mb": rss.peak_kb / 1024.0,
            "worker_peak_rss_mb": summary.get("worker_peak_rss_mb", {}),
            "load": [before, load()]}


def warm(spec: SweepSpec, work: Path) -> None:
    """Compile the kernel and import the analysis stack outside every clock."""
    time_taichi(1, 5.0, spec.dt_ms, 2000.0)
    res = run_shard(spec, 0)
    (work / "warm" / "shards").mkdir(parents=True, exist_ok=True)
    write_shard(work / "warm", 0, res.parquet)


def case_default(spec: SweepSpec, work: Path, repeats: int) -> dict[str, Any]:
    runs = []
    for r in range(repeats):
        b = bench(spec, spec.members)
        s = sweep(spec, work / f"default-{r}")
        runs.append({"bench": b, "sweep": s,
                     "ratio": s["member_steps_per_s"] / b["member_steps_per_s"]})
        print(f"default {r}: bench {b['member_steps_per_s'] / 1e6:.2f} M, sweep "
              f"{s['member_steps_per_s'] / 1e6:.2f} M member-steps/s, ratio "
              f"{runs[-1]['ratio']:.3f} (load {b['load']} {s['load']})", flush=True)
    ratios = [r["ratio"] for r in runs]
    return {"runs": runs, "ratio_median": statistics.median(ratios),
            "ratio_range": [min(ratios), max(ratios)]}


def case_launch(repeats: int, members: int = 4096, duration_ms: float = 100.0
                ) -> dict[str, Any]:
    from vfensemble.run.bench import bench_ensemble
    from vfensemble.run.simulate import iter_chunks

    ens = bench_ensemble(members)
    sizes = (256, 1024, 4096)
    secs: dict[int, list[float]] = {n: [] for n in sizes}
    loads = [load()]
    for _ in range(repeats):
        for n in sizes:
            t0 = time.perf_counter()
            for _ in iter_chunks(ens, duration_ms=duration_ms, fs_hz=2000.0, chunk_members=n,
                                 progress=False):
                pass
            secs[n].append(time.perf_counter() - t0)
        loads.append(load())
    med = {n: statistics.median(v) for n, v in secs.items()}
    print("launch: median s " + ", ".join(f"{n}: {v:.2f}" for n, v in med.items()), flush=True)
    return {"members": members, "duration_ms": duration_ms,
            "seconds": {str(n): v for n, v in secs.items()},
            "median_s": {str(n): v for n, v in med.items()},
            "relative_to_4096": {str(n): med[n] / med[4096] for n in sizes}, "load": loads}


def case_large(spec: SweepSpec, work: Path, probe: int, first: int,
               **kw: Any) -> dict[str, Any]:
    """Bench of `first` members, the sweep, a bench probe of `probe` members."""
    before = bench(spec, first)
    print(f"{spec.name}: bench {first} {before['member_steps_per_s'] / 1e6:.2f} M "
          f"(load {before['load']})", flush=True)
    s = sweep(spec, work / spec.name, **kw)
    print(f"{spec.name}: sweep {s['member_steps_per_s'] / 1e6:.2f} M in {s['seconds']:.0f} s "
          f"(load {s['load']})", flush=True)
    after = bench(spec, probe)
    ref = 0.5 * (before["member_steps_per_s"] + after["member_steps_per_s"])
    res = {"bench_before": before, "sweep": s, "bench_after": after,
           "ratio_to_bench_before": s["member_steps_per_s"] / before["member_steps_per_s"],
           "ratio_to_bench_mean": s["member_steps_per_s"] / ref}
    if kw.get("workers"):
        # The sweep against its own kernel: the workers' kernel seconds shared by them.
        res["ratio_to_own_kernel"] = (s["kernel_s"] / kw["workers"]) / s["seconds"]
    print(f"{spec.name}: ratio {res['ratio_to_bench_mean']:.3f} of bench "
          f"(after: {after['member_steps_per_s'] / 1e6:.2f} M, load {after['load']})",
          flush=True)
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default="default,1e5,1e6")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--work", type=Path, default=None, help="scratch folder for the sweeps")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/sweep_pipeline.json")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--memory-limit", default="2GB")
    ap.add_argument("--probe-members", type=int, default=20000)
    a = ap.parse_args()
    work = a.work or Path(tempfile.mkdtemp(prefix="vfensemble-pipeline-"))
    init("cpu")
    cases = a.cases.split(",")
    specs = {c: load_spec(SPECS[c]) for c in cases}
    warm(specs[cases[0]], work)
    res: dict[str, Any] = {"machine": machine(), "started_load": list(os.getloadavg()),
                           "cases": {}}
    for c in cases:
        spec = specs[c]
        info = {"spec": str(SPECS[c].relative_to(ROOT)), "members": spec.members,
                "steps_per_member": steps(spec), "shard_members": spec.shard_members}
        if c == "default":
            info |= case_default(spec, work, a.repeats)
        elif c == "launch":
            info = case_launch(a.repeats)
        elif c == "paired":
            from vfensemble.sweep.bench import compare

            before = load()
            info |= compare(spec, work / "paired")
            info["ratio"] = info["bare_kernel_s"] / info["sweep_s"]
            info["load"] = [before, load()]
            shutil.rmtree(work / "paired", ignore_errors=True)
            print(f"paired: sweep / bare kernel {info['ratio']:.3f} (load {info['load']})",
                  flush=True)
        elif c == "1e5":
            info |= case_large(spec, work, a.probe_members, spec.members)
        else:
            info |= {"workers": a.workers, "threads_per_worker": 1,
                     "memory_limit": a.memory_limit}
            info |= case_large(spec, work, a.probe_members, a.probe_members,
                               workers=a.workers, threads=1, memory_limit=a.memory_limit)
        res["cases"][c] = info
        a.out.parent.mkdir(parents=True, exist_ok=True)
        write_json_atomic(a.out, res)
    shutil.rmtree(work / "warm", ignore_errors=True)


if __name__ == "__main__":
    main()
