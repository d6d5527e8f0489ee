"""Run a sweep in shards: one kernel launch per shard, then the per-member features.

Folder layout (DIR):

- `spec.json`: the resolved spec (every default filled in) and its fingerprint;
- `shards/shard-NNNNNN.parquet`: one file per shard, written atomically (a file that
  exists is complete), one row per member (`SHARD_COLUMNS` after the axis columns);
- `sweep.json`: timings of the last run (kernel, analysis, IO, members/s, peak memory).

Per member: the regime of the tail window (analysis.regimes: diverged, damped, periodic,
subharmonic, quasiperiodic, irregular), `sustained` = neither diverged nor damped, the
first-harmonic f0 and amplitude of the largest channel (interpolated FFT, thesis eqs.
5.1-5.4), the asymmetry factors (eqs. 5.11-5.14) and the plane classifier's label and
confidence. Shards run locally or on a Dask cluster; the result is the same either way
(the kernel is bitwise repeatable across thread counts, STYLE.md).
"""

from __future__ import annotations

import json
import os
import resource
import time
from collections.abc import Iterator
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import VfError
from ..io import write_atomic, write_json_atomic
from .members import shard_members
from .spec import SweepSpec

SPEC_FILE = "spec.json"
SUMMARY_FILE = "sweep.json"
SHARD_DIR = "shards"
SHARD_COLUMNS = ("member", "Q_lr", "Q_ap", "Qm_lr", "Qk_lr", "Qm_ap", "Qk_ap", "label",
                 "confidence", "regime", "sustained", "f0_hz", "amplitude_cm", "f0_left_hz",
                 "f0_right_hz", "lr_ratio", "period", "diverged")
DASK_RETRIES = 3


class SweepError(VfError, RuntimeError):
    """A sweep folder or cluster that cannot be used."""


@dataclass
class ShardResult:
    index: int
    table: Any  # pandas.DataFrame, one row per member
    kernel_s: float
    analysis_s: float


def shard_path(out: Path, index: int) -> Path:
    return Path(out) / SHARD_DIR / f"shard-{index:06d}.parquet"


@lru_cache(maxsize=1)
def _classifier():
    from ..classify import default_classifier

    return default_classifier()


def analyze_shard(spec: SweepSpec, ens, points: np.ndarray, ids: np.ndarray, edges: np.ndarray,
                  diverged: np.ndarray):
    """The member table of one shard from its edges (M, samples, 2n) cm."""
    import pandas as pd

    from ..analysis.regimes import DAMPED, DIVERGED, classify_regimes, first_harmonics
    from ..asymmetry import asymmetry_factors

    n_tail = int(round(spec.tail_ms * spec.fs_hz / 1000.0))
    tail = edges[:, -n_tail:]
    reg = classify_regimes(tail, spec.fs_hz, diverged)
    f0, a0 = first_harmonics(np.where(np.isfinite(tail), tail, 0.0), spec.fs_hz)
    sustained = (reg.code != DIVERGED) & (reg.code != DAMPED)
    a_safe = np.where(np.isfinite(a0), a0, -np.inf)
    main = np.argmax(a_safe, axis=1)  # the largest channel carries the member's f0
    rows = np.arange(len(ids))
    f0_main = np.where(sustained, f0[rows, main], np.nan)
    a_main = np.where(sustained, a0[rows, main], np.nan)
    q = asymmetry_factors(ens)
    pred = _classifier().predict(q["Q_lr"], q["Q_ap"])
    table = {"member": ids.astype(np.int64)}
    for a, axis in enumerate(spec.axes):
        table[axis.name] = points[:, a]
    table.update({
        "Q_lr": q["Q_lr"], "Q_ap": q["Q_ap"], "Qm_lr": q["Qm_lr"], "Qk_lr": q["Qk_lr"],
        "Qm_ap": q["Qm_ap"], "Qk_ap": q["Qk_ap"],
        "label": pred.labels.astype(str), "confidence": pred.confidence,
        "regime": reg.regime.astype(str), "sustained": sustained,
        "f0_hz": f0_main, "amplitude_cm": a_main,
        "f0_left_hz": np.where(sustained, reg.f_left_hz, np.nan),
        "f0_right_hz": np.where(sustained, reg.f_right_hz, np.nan),
        "lr_ratio": reg.lr_ratio.astype(str), "period": reg.period.astype(np.int64),
        "diverged": reg.code == DIVERGED,
    })
    return pd.DataFrame(table)


def run_shard(spec: SweepSpec, index: int, threads: int | None = None) -> ShardResult:
    """Simulate and analyze shard `index` (one kernel launch). Initializes Taichi once per
    process, so a Dask worker pays the start-up on its first shard only."""
    from ..kernels import init, initialized
    from ..simulate import iter_chunks

    if initialized() is None:
        init("cpu", threads)
    ens, points, ids = shard_members(spec, index)
    t0 = time.perf_counter()
    [(_, res)] = list(iter_chunks(ens, duration_ms=spec.duration_ms, dt_ms=spec.dt_ms,
                                  fs_hz=spec.fs_hz, chunk_members=len(ens)))
    t1 = time.perf_counter()
    table = analyze_shard(spec, ens, points, ids, res.edges, res.diverged)
    t2 = time.perf_counter()
    return ShardResult(index, table, t1 - t0, t2 - t1)


def prepare_folder(spec: SweepSpec, out: str | Path, resume: bool) -> list[int]:
    """Check DIR against the spec and return the shards still to run.

    A folder of another spec is refused (with or without --resume); a folder of the same
    spec needs --resume. Nothing in DIR is overwritten.
    """
    out = Path(out)
    spec_file = out / SPEC_FILE
    if spec_file.exists():
        try:
            old = json.loads(spec_file.read_text())["fingerprint"]
        except (ValueError, KeyError, TypeError):
            raise SweepError(f"{spec_file}: not a vfensemble sweep spec.json") from None
        if old != spec.fingerprint:
            raise SweepError(f"{out}: holds a sweep of another spec (fingerprint {old[:12]}, "
                             f"{spec.source} is {spec.fingerprint[:12]}); choose another --out")
        if not resume:
            raise SweepError(f"{out}: already holds this sweep; pass --resume to continue it")
    elif (out / SHARD_DIR).exists():
        raise SweepError(f"{out}: has a {SHARD_DIR}/ folder but no {SPEC_FILE}; choose "
                         f"another --out")
    else:
        write_json_atomic(spec_file, {"fingerprint": spec.fingerprint, "spec": spec.to_dict()})
    return [i for i in range(spec.n_shards) if not shard_path(out, i).exists()]


def run_sweep(spec: SweepSpec, out: str | Path, *, resume: bool = False,
              workers: int | None = None, scheduler: str | None = None,
              threads: int | None = None, progress: bool = True) -> dict[str, Any]:
    """Run every unfinished shard of `spec` into `out`; returns the timings (sweep.json).

    `workers`: a Dask LocalCluster of that many processes; `scheduler`: the address of an
    existing Dask cluster; neither: shards run in this process, one after another.
    """
    from ..progress import Progress

    out = Path(out)
    pending = prepare_folder(spec, out, resume)
    done_before = spec.n_shards - len(pending)
    total = sum(np.subtract(*spec.shard_range(i)[::-1]) for i in pending)
    bar = Progress(int(total), "members", enabled=progress)
    times = {"kernel_s": 0.0, "analysis_s": 0.0, "io_s": 0.0}
    t0 = time.perf_counter()
    try:
        for res in _execute(spec, pending, workers, scheduler, threads):
            t_io = time.perf_counter()
            table = res.table
            write_atomic(shard_path(out, res.index),
                         lambda p, t=table: t.to_parquet(p, index=False))
            times["io_s"] += time.perf_counter() - t_io
            times["kernel_s"] += res.kernel_s
            times["analysis_s"] += res.analysis_s
            bar.update(len(table))
    finally:
        bar.close()
    wall = time.perf_counter() - t0
    summary = {
        "members": int(total), "shards_run": len(pending), "shards_resumed": done_before,
        "shard_members": spec.shard_members, "wall_s": wall, **times,
        "members_per_s": total / wall if wall > 0 else None,
        "workers": workers, "scheduler": scheduler,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "fingerprint": spec.fingerprint,
    }
    write_json_atomic(out / SUMMARY_FILE, summary)
    return summary


def _execute(spec: SweepSpec, pending: list[int], workers: int | None, scheduler: str | None,
             threads: int | None) -> Iterator[ShardResult]:
    if workers is not None and scheduler is not None:
        raise SweepError("give either --workers or --scheduler, not both")
    if workers is None and scheduler is None:
        for i in pending:
            yield run_shard(spec, i, threads)
        return
    if workers is not None and workers < 1:
        raise SweepError(f"--workers = {workers} must be >= 1")
    yield from _dask(spec, pending, workers, scheduler, threads)


def _dask(spec: SweepSpec, pending: list[int], workers: int | None, scheduler: str | None,
          threads: int | None) -> Iterator[ShardResult]:
    import logging

    from dask.distributed import Client, LocalCluster, as_completed

    cluster = None
    if scheduler is not None:
        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise SweepError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
        per_worker = threads
    else:
        # One Taichi thread per core share: workers must not oversubscribe the machine.
        per_worker = threads or max(1, (os.cpu_count() or 1) // workers)
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=logging.ERROR)
        client = Client(cluster)
    try:
        # retries: a shard whose worker died is resubmitted to another worker.
        futures = [client.submit(run_shard, spec, i, per_worker, retries=DASK_RETRIES,
                                 pure=False, key=f"vfensemble-shard-{spec.fingerprint[:12]}-{i}")
                   for i in pending]
        for fut in as_completed(futures):
            yield fut.result()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def read_spec(out: str | Path) -> SweepSpec:
    """The resolved spec of a sweep folder."""
    out = Path(out)
    path = out / SPEC_FILE
    try:
        doc = json.loads(path.read_text())
        return SweepSpec.from_dict(doc["spec"], source=str(path))
    except FileNotFoundError:
        raise SweepError(f"{out}: not a sweep folder (no {SPEC_FILE})") from None
    except (ValueError, KeyError, TypeError) as exc:
        raise SweepError(f"{path}: not a vfensemble sweep spec ({exc})") from None


def read_members(out: str | Path, columns: list[str] | None = None):
    """The member table of every finished shard (pandas), ordered by member."""
    import pandas as pd

    out = Path(out)
    files = sorted((out / SHARD_DIR).glob("shard-*.parquet"))
    if not files:
        raise SweepError(f"{out}: no finished shards in {SHARD_DIR}/")
    df = pd.concat([pd.read_parquet(f, columns=columns) for f in files], ignore_index=True)
    return df.sort_values("member", kind="stable").reset_index(drop=True) \
        if "member" in df.columns else df


def missing_shards(out: str | Path, spec: SweepSpec) -> list[int]:
    return [i for i in range(spec.n_shards) if not shard_path(out, i).exists()]

