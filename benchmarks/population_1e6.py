"""The population of the posterior's prior at 10^6 members on a Dask LocalCluster, mapped.

`benchmarks/specs/population_1e6.toml` is the shipped `population` spec (the estimator's
training sweep, docs/posterior.md) with 10^6 members instead of 10^5 (same seed and shard
size, so its first 200 shards are the training sweep's). It runs on a Dask LocalCluster of
`--workers` processes, one Taichi thread each, each worker's memory limited
(`--memory-limit`), into `--work` (resumable: run again with the same folder and it goes
on); then `vfensemble map` maps it on the plane the docs draw the 10^5 population on
(`--q-lr 1 2.4 --q-ap 1 3.6`). Records the wall times, the members per second, the
sustained fraction and class mix, and the peak RSS of this process and of every worker.

Usage: python benchmarks/population_1e6.py --work DIR [--workers 2] [--memory-limit 2GB]
       [--map-out DIR] [--out benchmarks/results/population_1e6.json]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from vfensemble.io import write_json_atomic
from vfensemble.run.bench import PeakRSS
from vfensemble.run.yardstick import machine
from vfensemble.sweep import load_spec, run_sweep

ROOT = Path(__file__).resolve().parent.parent
SPEC = ROOT / "benchmarks/specs/population_1e6.toml"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, required=True)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--memory-limit", default="2GB")
    ap.add_argument("--map-out", type=Path, default=None)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/population_1e6.json")
    a = ap.parse_args()
    spec = load_spec(SPEC)
    res: dict[str, Any] = {"machine": machine(), "spec": str(SPEC.relative_to(ROOT)),
                           "members": spec.members, "workers": a.workers,
                           "threads_per_worker": 1, "memory_limit": a.memory_limit,
                           "load_before": list(os.getloadavg())}
    with PeakRSS() as rss:
        t0 = time.perf_counter()
        summary = run_sweep(spec, a.work, resume=a.work.exists(), workers=a.workers,
                            threads=1, memory_limit=a.memory_limit, progress=False)
        wall = time.perf_counter() - t0
    res["sweep"] = {"seconds": wall, "members_per_s": spec.members / wall,
                    "ran_members": summary.get("ran_members"),
                    "kernel_s": summary["kernel_s"], "analysis_s": summary["analysis_s"],
                    "io_s": summary["io_s"], "peak_rss_mb": rss.peak_kb / 1024.0,
                    "worker_peak_rss_mb": summary.get("worker_peak_rss_mb", {}),
                    "load_after": list(os.getloadavg())}
    write_json_atomic(a.out, res)
    import pandas as pd

    # Two columns of the verified shards (`vfensemble map` below reads them whole).
    df = pd.read_parquet(a.work / "shards", columns=["sustained", "label"])
    sus = df["sustained"].to_numpy()
    res["sustained_fraction"] = float(sus.mean())
    res["class_mix_of_sustained"] = {str(k): float(v) for k, v in df.loc[
        sus, "label"].value_counts(normalize=True).items()}
    map_out = a.map_out or a.work.parent / f"map-{a.work.name}"
    t0 = time.perf_counter()
    with PeakRSS() as rss:
        subprocess.run([sys.executable, "-m", "vfensemble", "map", str(a.work), "--out",
                        str(map_out), "--q-lr", "1", "2.4", "--q-ap", "1", "3.6"], check=True)
    res["map"] = {"seconds": time.perf_counter() - t0, "out": str(map_out)}
    write_json_atomic(a.out, res)
    print(f"population 1e6: sweep {wall:.0f} s ({spec.members / wall:.0f} members/s), "
          f"sustained {res['sustained_fraction']:.3f}, map {res['map']['seconds']:.0f} s")


if __name__ == "__main__":
    main()
