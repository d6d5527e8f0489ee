"""Run a sweep in shards: one kernel launch per shard, then the per-member features.

Folder layout (DIR):

- `spec.json`: the resolved spec (every default filled in) and its fingerprint;
- `shards/shard-NNNNNN.parquet`: one file per shard, written atomically, one row per
  member (`SHARD_COLUMNS` after the axis columns), carrying what identifies it (spec
  fingerprint, index, member range, rows, content checksum: `shards`);
- `sweep.json`: timings of the last run (kernel, analysis, IO, members/s, peak memory) and
  what the run repaired;
- `sweep.lock` while a run writes (`lock`): one writer per folder.

Every shard is verified against the spec before it is used: `--resume` recomputes a
damaged one (and removes files named like shards that belong to no shard, and temporary
files an interrupted run left), `read_members` refuses it naming the file and the repair.

Per member: the regime of the tail window (analysis.regimes: diverged, damped, periodic,
subharmonic, quasiperiodic, irregular), `sustained` = neither diverged nor damped, the
first-harmonic f0 and amplitude of the largest channel (interpolated FFT, thesis eqs.
5.1-5.4), the asymmetry factors (eqs. 5.11-5.14) and the plane classifier's label and
confidence. Shards run locally or on a Dask cluster; the result is the same either way
(the kernel is bitwise repeatable across thread counts, STYLE.md).
"""

from __future__ import annotations

import itertools
import json
import os
import resource
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import DiskFullError, VfError
from ..io import write_json_atomic
from .heap import keep_freed_memory
from .interrupt import interrupt_latch
from .lock import folder_lock, lock_holder, locked
from .members import joined, shard_members
from .shards import (
    SHARD_COLUMNS,
    SHARD_DIR,
    ShardDamage,
    check_shard,
    encode_shard,
    extra_shard_files,
    shard_path,
    survey,
    write_shard,
)
from .spec import SweepSpec

SPEC_FILE = "spec.json"
SUMMARY_FILE = "sweep.json"
DASK_RETRIES = 3
IN_FLIGHT_PER_WORKER = 2  # shards queued per worker thread: one running, one waiting
CONNECT_TIMEOUT_S = 10  # how long an unreachable --scheduler is waited for
__all__ = ["SHARD_COLUMNS", "SHARD_DIR", "SweepError", "read_members", "read_spec",
           "run_shard", "run_sweep", "shard_path"]


class SweepError(VfError, RuntimeError):
    """A sweep folder or cluster that cannot be used."""


@dataclass
class ShardResult:
    index: int
    table: Any  # pandas.DataFrame, one row per member
    parquet: bytes  # the shard's file (`encode_shard` of `table`)
    kernel_s: float
    analysis_s: float
    # The peak resident memory of the process that ran it so far (MB): on a cluster, a
    # worker's.
    peak_rss_mb: float = 0.0
    worker: str = ""  # the process that ran it: host:pid


@lru_cache(maxsize=1)
def _classifier():
    from ..plane.classify import default_classifier

    return default_classifier()


def analyze_shard(spec: SweepSpec, ens, points: np.ndarray, ids: np.ndarray, edges: np.ndarray,
                  diverged: np.ndarray):
    """The member table of one shard from its edges (M, samples, 2n) cm."""
    import pandas as pd

    from ..analysis.regimes import DAMPED, DIVERGED, classify_regimes
    from ..plane.asymmetry import asymmetry_factors

    n_tail = int(round(spec.tail_ms * spec.fs_hz / 1000.0))
    tail = edges[:, -n_tail:]
    reg = classify_regimes(tail, spec.fs_hz, diverged)
    sustained = (reg.code != DIVERGED) & (reg.code != DAMPED)
    f0_main, a_main = _main_harmonic(tail, sustained, spec.fs_hz)
    q = asymmetry_factors(ens)
    pred = _classifier().predict(q["Q_lr"], q["Q_ap"])
    table = {"member": ids.astype(np.int64)}
    if spec.sampling == "prior":
        from .members import PRIOR_COLUMNS

        names = list(PRIOR_COLUMNS)
    else:
        names = [axis.name for axis in spec.axes]
    for a, name in enumerate(names):
        table[name] = points[:, a]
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


def _main_harmonic(tail: np.ndarray, sustained: np.ndarray, fs_hz: float
                   ) -> tuple[np.ndarray, np.ndarray]:
    """First-harmonic frequency (Hz) and amplitude (cm) of each member's largest channel
    (`analysis.first_harmonics` of the tail (M, samples, 2n)), NaN where the member does
    not sustain: only those are transformed (on a damped sweep, a small minority), each
    exactly as `first_harmonics` of the whole tail gives it."""
    from ..analysis.regimes import first_harmonics

    f0_main = np.full(len(tail), np.nan)
    a_main = np.full(len(tail), np.nan)
    idx = np.flatnonzero(sustained)
    if idx.size:
        x = tail[idx]
        f0, a0 = first_harmonics(np.where(np.isfinite(x), x, 0.0), fs_hz)
        a_safe = np.where(np.isfinite(a0), a0, -np.inf)
        main = np.argmax(a_safe, axis=1)  # the largest channel carries the member's f0
        rows = np.arange(idx.size)
        f0_main[idx], a_main[idx] = f0[rows, main], a0[rows, main]
    return f0_main, a_main


def run_shard(spec: SweepSpec, index: int, threads: int | None = None) -> ShardResult:
    """Simulate and analyze shard `index` (one kernel launch). Initializes Taichi once per
    process, so a Dask worker pays the start-up on its first shard only."""
    [res] = run_shards(spec, [index], threads)
    return res


def run_launch(spec: SweepSpec, indices: list[int], threads: int | None = None
               ) -> list[ShardResult]:
    """`run_shards` as one list: a Dask task's result."""
    return list(run_shards(spec, indices, threads))


def run_shards(spec: SweepSpec, indices: list[int], threads: int | None = None
               ) -> Iterator[ShardResult]:
    """Simulate shards `indices` in one kernel launch, then analyze them side by side on
    `threads` threads (default: one a core), yielded in the order of `indices`, each as
    `run_shard` gives it (a member's trajectory does not depend on the members beside it
    in a launch, bitwise; the analysis of a shard depends on that shard alone). Each
    result's `kernel_s` and `analysis_s` are its members' share of the launch's and of the
    analysis' wall time."""
    from ..kernels import init, initialized
    from ..run.simulate import iter_chunks

    if initialized() is None:
        init("cpu", threads)
    keep_freed_memory()  # the shard's temporaries reuse memory instead of faulting it in
    parts = [shard_members(spec, i) for i in indices]
    ens = joined([e for e, _, _ in parts])
    prior = spec.load_prior() if spec.sampling == "prior" else None
    over = prior.camera.oversample if prior is not None else 1
    t0 = time.perf_counter()
    [(_, res)] = list(iter_chunks(ens, duration_ms=spec.duration_ms, dt_ms=spec.dt_ms,
                                  fs_hz=spec.fs_hz * over, chunk_members=len(ens),
                                  progress=False))
    kernel_s = time.perf_counter() - t0
    bounds = np.cumsum([0] + [len(ids) for _, _, ids in parts])

    def analyze(k: int):
        sub, points, ids = parts[k]
        sel = slice(bounds[k], bounds[k + 1])
        table = analyze_shard(spec, sub, points, ids, res.edges[sel, ::over],
                              res.diverged[sel])
        if prior is not None:
            table = _observe(spec, prior, indices[k], points, res.edges[sel], table)
        return table, encode_shard(spec, indices[k], table)

    # The launch's shards are analysed and encoded side by side, one thread a core: numpy
    # and Arrow release the GIL in their loops, and while the analysis runs the kernel's
    # cores would otherwise idle (a Taichi launch holds the GIL, so the analysis cannot
    # overlap the next launch). 4 shards of the main job: 1.4-1.8x faster than one after
    # another on 2 cores.
    _classifier()  # built once, before the threads share it
    t1 = time.perf_counter()
    workers = min(len(parts), threads or os.cpu_count() or 1)
    if workers > 1:
        with ThreadPoolExecutor(workers) as pool:
            tables = list(pool.map(analyze, range(len(parts))))
    else:
        tables = [analyze(k) for k in range(len(parts))]
    analysis_s = time.perf_counter() - t1
    for index, (table, parquet) in zip(indices, tables, strict=True):
        share = len(table) / len(ens)
        yield ShardResult(index, table, parquet, kernel_s * share, analysis_s * share,
                          _peak_rss_mb(), f"{os.uname().nodename}:{os.getpid()}")


LAUNCH_MEMBERS = 1024  # members per kernel launch on the local path (several shards)


def launch_shards(spec: SweepSpec) -> int:
    """Shards per kernel launch when they run here: as many as make `LAUNCH_MEMBERS`
    members, within the memory budget; a prior sweep's one (its observation arrays are
    the large ones). Why: on 2 cores shared with other work, 256-member launches ran 6 %
    slower than 4096-member ones and 1024-member ones 13 % faster (medians of 3
    interleaved, load 9): a launch of few blocks per thread cannot even out a thread the
    OS preempts."""
    from ..run.simulate import DEFAULT_BUDGET_MB, step_plan
    from .spec import shard_bytes

    if spec.sampling == "prior":
        return 1
    n_samples = step_plan(spec.duration_ms, spec.dt_ms, spec.fs_hz)[0]
    n_tail = int(round(spec.tail_ms * spec.fs_hz / 1000.0))
    n = shard_members(spec, 0)[0].n  # the model's size, as the members are built
    one = shard_bytes(n, n_samples, n_tail, spec.shard_members)
    fit = int(DEFAULT_BUDGET_MB * 1e6 // max(one, 1))
    return max(1, min(LAUNCH_MEMBERS // spec.shard_members, fit))


def _peak_rss_mb() -> float:
    """This process's peak resident memory (MB): VmHWM, the peak of its own address space.
    (Not getrusage's ru_maxrss: Linux carries it across exec, so a Dask worker spawned by a
    process that once held 2.8 GB reported 2.8 GB from its first shard on.)"""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _observe(spec: SweepSpec, prior, index: int, points: np.ndarray, fine: np.ndarray,
             table):
    """A prior sweep's shard table with the camera observation's features of every member
    (`posterior.observe`; camera noise from `default_rng([seed, index, 1])`), NaN for the
    members that do not sustain."""
    import pandas as pd

    from ..posterior.observe import FEATURES, camera_frames, features
    from .members import PRIOR_COLUMNS

    cam = prior.camera
    col = {k: points[:, i] for i, k in enumerate(PRIOR_COLUMNS)}
    frames = camera_frames(np.where(np.isfinite(fine), fine, 0.0),
                           spec.fs_hz * cam.oversample, cam, col["glottal_px"],
                           col["noise_px"], col["start_ms"],
                           np.random.default_rng([spec.seed, index, 1]))
    ok = table["sustained"].to_numpy()
    feats = np.full((len(table), len(FEATURES)), np.nan)
    if ok.any():
        with np.errstate(all="ignore"):
            feats[ok] = features(frames[ok], cam.frame_rate_hz)
    return pd.concat([table, pd.DataFrame(feats, columns=list(FEATURES))], axis=1)


def check_folder(spec: SweepSpec, out: str | Path, resume: bool) -> None:
    """Refuse, reading only, an --out that cannot hold this sweep.

    A folder of another spec is refused (with or without --resume); a folder of the same
    spec needs --resume; a path that is a file, lies under a file or cannot be written is
    refused. Nothing in DIR is overwritten."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise SweepError(f"--out {out}: is a file, not a folder")
    parent = out
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise SweepError(f"--out {out}: {parent} is a file, not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise SweepError(f"--out {out}: {parent} is not writable")
    spec_file = out / SPEC_FILE
    if spec_file.exists():
        try:
            old = json.loads(spec_file.read_text())["fingerprint"]
        except (ValueError, KeyError, TypeError, UnicodeDecodeError):
            raise SweepError(f"{spec_file}: not a vfensemble sweep spec.json") from None
        if old != spec.fingerprint:
            raise SweepError(f"{out}: holds a sweep of another spec (fingerprint "
                             f"{str(old)[:12]}, {spec.source} is {spec.fingerprint[:12]}); "
                             f"choose another --out")
        if not resume:
            raise SweepError(f"{out}: already holds this sweep; pass --resume to continue it")
    elif (out / SHARD_DIR).exists():
        raise SweepError(f"{out}: has a {SHARD_DIR}/ folder but no {SPEC_FILE}; choose "
                         f"another --out")


@dataclass
class Prepared:
    """The state of a sweep folder ready to run: what to run and what was repaired."""

    pending: list[int]
    damaged: list[dict]  # {"file", "reason", "recomputed"}: each removed
    temps_removed: list[str]


def prepare_folder(spec: SweepSpec, out: str | Path, resume: bool) -> Prepared:
    """Check DIR against the spec (the caller holds its lock), write spec.json into a new
    folder, verify every shard, remove the damaged ones and stale temporary files, and
    return the shards still to run."""
    out = Path(out)
    check_folder(spec, out, resume)  # again: another process may have written meanwhile
    if not (out / SPEC_FILE).exists():
        write_json_atomic(out / SPEC_FILE, {"fingerprint": spec.fingerprint,
                                            "source": spec.source, "spec": spec.to_dict()})
    found = survey(out, spec)
    # Holding the lock, no writer of this folder is alive: its temporary files are stale.
    for p in found.temps:
        p.unlink(missing_ok=True)
    damaged = []
    for p, why in found.damaged:
        try:
            p.unlink(missing_ok=True)
        except OSError as exc:  # a folder, or not ours to remove
            raise SweepError(f"{p}: {why}, and cannot be removed ({exc.strerror}); remove "
                             f"it, then resume again") from None
        recomputed = any(p == shard_path(out, i) for i in found.pending)
        damaged.append({"file": str(p.relative_to(out)), "reason": why,
                        "recomputed": recomputed})
    return Prepared(found.pending, damaged, [str(p.relative_to(out)) for p in found.temps])


def run_sweep(spec: SweepSpec, out: str | Path, *, resume: bool = False,
              workers: int | None = None, scheduler: str | None = None,
              threads: int | None = None, progress: bool = True,
              memory_limit: str | float | None = "auto") -> dict[str, Any]:
    """Run every unfinished or damaged shard of `spec` into `out`.

    Nothing is written before the folder is checked and the cluster answers; the folder is
    locked while the run writes. Every shard is verified against the spec before it is
    trusted, so an interrupted or damaged sweep resumes to the table an uninterrupted run
    gives.

    Args:
        spec: The sweep (`vfensemble.sweep.load_spec`).
        out: The sweep folder: `spec.json`, `shards/shard-NNNNNN.parquet`, `sweep.json`.
        resume: Continue a folder that holds this spec's shards (recompute damaged ones,
            remove foreign and temporary files); False refuses a folder already in use.
        workers: Run the shards on a Dask LocalCluster of that many processes.
        scheduler: Run them on an existing Dask cluster at this address
            (`tcp://HOST:PORT`); with neither, shards run here one after another.
        threads: Taichi threads per process (None: the machine's default).
        progress: A shards bar on stderr.
        memory_limit: With `workers`: each worker's memory limit (Dask's: bytes, or a
            string like "2GB"; "auto": the machine's memory shared among the workers;
            None: no limit). A worker over it is restarted and its shard retried.

    Returns:
        The summary written as sweep.json: members, shards, timings (kernel, analysis, IO)
        and the shards recomputed because they failed verification.

    Raises:
        SweepError: An `out` that is a file or not writable, a folder that holds another
            spec (or this one, without `resume`), both `workers` and `scheduler`, or an
            unreachable scheduler.
        LockError: Another process holds the folder's lock (named in the message).
    """
    out = Path(out)
    check_folder(spec, out, resume)
    holder = lock_holder(out)  # early, before a cluster starts; folder_lock decides
    if holder is not None:
        raise locked(out, holder)
    with _executor(spec, workers, scheduler, threads, memory_limit) as execute:
        created = _make_folder(out)
        try:
            with folder_lock(out) as took_over:
                try:
                    return _run_prepared(spec, out, resume, execute, workers, scheduler,
                                         progress, took_over)
                except BaseException:
                    if created:
                        _remove_unstarted(out)
                    raise
        except BaseException:
            if created:
                try:
                    out.rmdir()  # only if empty: files another run put there since stay
                except OSError:
                    pass
            raise


def _make_folder(out: Path) -> bool:
    """Create --out; True when this call created it."""
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        out.mkdir()
    except FileExistsError:
        return False
    return True


def _remove_unstarted(out: Path) -> None:
    """What a run that created `out` wrote before its first shard (the caller holds the
    lock): a failure there leaves nothing behind."""
    shards = out / SHARD_DIR
    if shards.is_dir() and any(shards.iterdir()):
        return
    for p in (out / SPEC_FILE, out / SUMMARY_FILE):
        p.unlink(missing_ok=True)
    if shards.is_dir():
        shards.rmdir()


def _run_prepared(spec: SweepSpec, out: Path, resume: bool,
                  execute: Callable[[list[int]], Iterator[ShardResult]], workers: int | None,
                  scheduler: str | None, progress: bool, took_over: str | None
                  ) -> dict[str, Any]:
    from ..progress import Progress

    prep = prepare_folder(spec, out, resume)
    pending = prep.pending
    done_before = spec.n_shards - len(pending)
    total = sum(stop - start for start, stop in map(spec.shard_range, pending))
    bar = Progress(int(total), "members", enabled=progress)
    times = {"kernel_s": 0.0, "analysis_s": 0.0, "io_s": 0.0}
    peaks: dict[str, float] = {}  # process that ran shards -> its peak RSS (MB)
    t0 = time.perf_counter()
    try:
        with interrupt_latch() as latch:
            for res in execute(pending):
                t_io = time.perf_counter()
                try:
                    write_shard(out, res.index, res.parquet)
                except DiskFullError as exc:
                    raise DiskFullError(f"{exc}; the shards already written are kept, and "
                                        f"`{repair_command(out)}` finishes the sweep") from None
                times["io_s"] += time.perf_counter() - t_io
                times["kernel_s"] += res.kernel_s
                times["analysis_s"] += res.analysis_s
                peaks[res.worker] = max(peaks.get(res.worker, 0.0), res.peak_rss_mb)
                bar.update(len(res.table))
                latch.check()  # a Ctrl-C swallowed during this shard stops before the next
    finally:
        bar.close()
    wall = time.perf_counter() - t0
    summary = {
        "members": int(total), "shards_run": len(pending),
        "shards_resumed": done_before, "shard_members": spec.shard_members,
        "wall_s": wall, **times, "members_per_s": total / wall if wall > 0 else None,
        "workers": workers, "scheduler": scheduler,
        "peak_rss_mb": _peak_rss_mb(),
        "worker_peak_rss_mb": peaks if (workers or scheduler) else {},
        "fingerprint": spec.fingerprint, "damaged": prep.damaged,
        "temps_removed": prep.temps_removed, "stale_lock": took_over,
    }
    write_json_atomic(out / SUMMARY_FILE, summary)
    return summary


def check_parallel(workers: int | None, scheduler: str | None) -> None:
    """Refuse --workers and --scheduler together, fewer than one worker, or an address
    that is none."""
    if workers is not None and scheduler is not None:
        raise SweepError("give either --workers or --scheduler, not both")
    if workers is not None and workers < 1:
        raise SweepError(f"--workers = {workers} must be >= 1")
    if scheduler is not None and not scheduler.startswith(("tcp://", "tls://", "inproc://")):
        raise SweepError(f"--scheduler = {scheduler!r}: expected an address like "
                         f"tcp://HOST:PORT")


@contextmanager
def _executor(spec: SweepSpec, workers: int | None, scheduler: str | None,
              threads: int | None, memory_limit: str | float | None = "auto"
              ) -> Iterator[Callable[[list[int]], Iterator[ShardResult]]]:
    """A function running shards (in this process or on Dask), its cluster connected on
    entry: an unreachable scheduler fails here, before anything is written."""
    check_parallel(workers, scheduler)
    if workers is None and scheduler is None:
        group = launch_shards(spec)

        def local(pending: list[int]) -> Iterator[ShardResult]:
            for k in range(0, len(pending), group):
                yield from run_shards(spec, pending[k:k + group], threads)

        yield local
        return
    import logging

    from dask.distributed import Client, LocalCluster, as_completed

    cluster = None
    if scheduler is not None:
        try:
            client = Client(scheduler, timeout=f"{CONNECT_TIMEOUT_S}s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise SweepError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
        per_worker = threads
    else:
        # One Taichi thread per core share: workers must not oversubscribe the machine.
        per_worker = threads or max(1, (os.cpu_count() or 1) // workers)
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=logging.ERROR,
                               memory_limit=memory_limit)
        client = Client(cluster)

    # A task is a launch of `launch_shards` shards, as on the local path: a worker's kernel
    # then runs 1024-member launches instead of one per 256-member shard.
    group = launch_shards(spec)

    def submit(indices: list[int]):
        # retries: a launch whose worker died is resubmitted to another worker.
        return client.submit(run_launch, spec, indices, per_worker, retries=DASK_RETRIES,
                             pure=False, key=f"vfensemble-launch-{spec.fingerprint[:12]}-"
                                             f"{indices[0]}-{indices[-1]}")

    def execute(pending: list[int]) -> Iterator[ShardResult]:
        # A bounded window of launches in flight, each future dropped once its tables are
        # here: the cluster holds a few launches' results whatever the sweep's size.
        window = IN_FLIGHT_PER_WORKER * max(1, sum(client.nthreads().values()))
        todo = (pending[k:k + group] for k in range(0, len(pending), group))
        running = as_completed([submit(g) for g in itertools.islice(todo, window)])
        for fut in running:
            results = fut.result()
            fut.release()
            nxt = next(todo, None)
            if nxt is not None:
                running.add(submit(nxt))
            yield from results

    try:
        yield execute
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def read_spec(out: str | Path) -> SweepSpec:
    """The resolved spec of a sweep folder (its spec.json, checked against its fingerprint)."""
    out = Path(out)
    path = out / SPEC_FILE
    try:
        doc = json.loads(path.read_text())
        spec = SweepSpec.from_dict(doc["spec"], source=str(path))
        stored = doc["fingerprint"]
    except FileNotFoundError:
        raise SweepError(f"{out}: not a sweep folder (no {SPEC_FILE})") from None
    except (ValueError, KeyError, TypeError, AttributeError, UnicodeDecodeError) as exc:
        raise SweepError(f"{path}: not a vfensemble sweep spec ({exc})") from None
    if stored != spec.fingerprint:
        raise SweepError(f"{path}: its spec does not match its fingerprint {str(stored)[:12]} "
                         f"(edited?); sweep again into a new --out")
    return spec


def repair_command(out: str | Path) -> str:
    """The command that repairs the sweep folder `out` (its spec named as it was given)."""
    try:
        source = json.loads((Path(out) / SPEC_FILE).read_text()).get("source") or "SPEC.toml"
    except (OSError, ValueError, AttributeError):
        source = "SPEC.toml"
    return f"vfensemble sweep {source} --out {out} --resume"


def read_members(out: str | Path):
    """The member table of a finished sweep (pandas), ordered by member.

    Every shard is verified against the folder's spec first; a missing or damaged shard, or
    a file named like a shard that is none, raises SweepError naming the file and the
    command that repairs the folder."""
    import pyarrow as pa

    out = Path(out)
    spec = read_spec(out)
    fix = f"repair with `{repair_command(out)}`"
    extra = extra_shard_files(out, spec)
    if extra:
        path, why = extra[0]
        raise SweepError(f"{path}: {why}; {fix}")
    tables, missing = [], []
    for i in range(spec.n_shards):
        path = shard_path(out, i)
        if not path.exists():
            missing.append(path)
            continue
        try:
            tables.append(check_shard(path, spec, i))
        except ShardDamage as exc:
            raise SweepError(f"{path}: {exc}; {fix}") from None
    if missing:
        running = lock_holder(out)
        state = (f"a sweep is still running there ({running})" if running else fix)
        raise SweepError(f"{missing[0]}: missing ({len(missing)} of {spec.n_shards} shards "
                         f"unfinished); {state}")
    df = pa.concat_tables(tables).to_pandas()
    return df.sort_values("member", kind="stable").reset_index(drop=True)
