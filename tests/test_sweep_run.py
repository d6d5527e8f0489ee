"""Sweep execution: member table, agreement with a direct simulation, resume, refusal of a
folder of another spec, and a 2-worker Dask LocalCluster giving the identical table."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from vfensemble.analysis.regimes import classify_regimes, first_harmonics
from vfensemble.run.simulate import simulate
from vfensemble.sweep import (
    SweepError,
    read_members,
    run_sweep,
    shard_members,
    spec_from_mapping,
)
from vfensemble.sweep.run import SHARD_COLUMNS, shard_path

DOC = {"base": "nominal", "duration_ms": 80.0, "tail_ms": 40.0, "shard_members": 6,
       "axes": [{"key": "Q_R", "values": [0.8, 0.95, 1.0]},
                {"key": "ap", "values": [1.0, 1.8]},
                {"key": "Ps", "mode": "absolute", "values": [0.006, 0.012]}]}


@pytest.fixture(scope="module")
def spec():
    return spec_from_mapping(DOC, "tiny.toml")


@pytest.fixture(scope="module")
def local(spec, tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "local"
    summary = run_sweep(spec, out, progress=False)
    return out, summary, read_members(out)


def test_member_table(spec, local):
    out, summary, df = local
    assert spec.members == 12 and spec.n_shards == 2
    assert list(df["member"]) == list(range(12))
    for col in ("Q_R", "ap", "Ps", *SHARD_COLUMNS):
        assert col in df.columns
    assert summary["members"] == 12 and summary["shards_run"] == 2
    assert json.loads((out / "sweep.json").read_text())["fingerprint"] == spec.fingerprint
    np.testing.assert_allclose(df["Q_lr"], 1.0 / df["Q_R"], rtol=1e-12)
    np.testing.assert_allclose(df["Q_ap"], df["ap"], rtol=1e-12)
    assert set(df["regime"]) <= {"diverged", "damped", "periodic", "subharmonic",
                                 "quasiperiodic", "irregular"}
    np.testing.assert_array_equal(df["sustained"], ~df["regime"].isin(["damped", "diverged"]))
    assert df["label"].isin(["healthy", "nodule", "polyp", "paralysis"]).all()
    assert ((df["confidence"] > 0.25) & (df["confidence"] <= 1.0)).all()
    # The nominal set at its own pressure vibrates; at 0.012 (1.2 kPa) it damps out
    # (measured on 280 ms runs as well).
    sym = df[(df["Q_R"] == 1.0) & (df["ap"] == 1.0)].set_index("Ps")
    assert sym.loc[0.006, "sustained"] and not sym.loc[0.012, "sustained"]
    assert 150.0 < sym.loc[0.006, "f0_hz"] < 220.0
    assert df.loc[~df["sustained"], "f0_hz"].isna().all()


def test_rows_equal_a_direct_simulation(spec, local):
    _, _, df = local
    ens, _, ids = shard_members(spec, 1)
    res = simulate(ens, duration_ms=spec.duration_ms, dt_ms=spec.dt_ms, fs_hz=spec.fs_hz)
    tail = res.edges[:, -80:]
    reg = classify_regimes(tail, spec.fs_hz, res.diverged)
    f0, a0 = first_harmonics(tail, spec.fs_hz)
    rows = df.set_index("member").loc[ids]
    np.testing.assert_array_equal(rows["regime"], reg.regime)
    main = np.nanargmax(np.where(np.isfinite(a0), a0, -np.inf), axis=1)
    expect = np.where(rows["sustained"], f0[np.arange(len(ids)), main], np.nan)
    np.testing.assert_array_equal(rows["f0_hz"].to_numpy(), expect)


def test_resume_runs_only_missing_shards(spec, local, tmp_path):
    out, _, df = local
    copy = tmp_path / "copy"
    import shutil

    shutil.copytree(out, copy)
    shard_path(copy, 1).unlink()
    kept = shard_path(copy, 0).stat().st_mtime_ns
    with pytest.raises(SweepError, match="pass --resume"):
        run_sweep(spec, copy, progress=False)
    summary = run_sweep(spec, copy, resume=True, progress=False)
    assert summary["shards_run"] == 1 and summary["shards_resumed"] == 1
    assert shard_path(copy, 0).stat().st_mtime_ns == kept
    pd.testing.assert_frame_equal(read_members(copy), df)


def test_folder_of_another_spec_is_refused(spec, local):
    out, _, _ = local
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    other = spec_from_mapping(DOC | {"duration_ms": 90.0}, "other.toml")
    for resume in (False, True):
        with pytest.raises(SweepError, match="another spec") as exc:
            run_sweep(other, out, resume=resume, progress=False)
        assert "\n" not in str(exc.value)
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before


def test_dask_local_cluster_gives_the_identical_table(spec, local, tmp_path):
    _, _, df = local
    summary = run_sweep(spec, tmp_path / "dask", workers=2, progress=False)
    assert summary["workers"] == 2 and summary["shards_run"] == 2
    pd.testing.assert_frame_equal(read_members(tmp_path / "dask"), df)


def test_a_lost_worker_shard_is_retried(tmp_path):
    """Kill a worker process while it runs a shard: Dask reruns that shard elsewhere and the
    table equals a local run's."""
    import logging
    import os
    import signal
    import threading
    import time

    from dask.distributed import Client, LocalCluster

    doc = {**DOC, "duration_ms": 200.0, "tail_ms": 100.0, "shard_members": 3}
    spec = spec_from_mapping(doc, "lost.toml")
    local = run_sweep(spec, tmp_path / "local", progress=False)
    assert local["shards_run"] == 4
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                           dashboard_address=None, silence_logs=logging.CRITICAL)
    client = Client(cluster)
    try:
        done: dict = {}

        def sweep():
            try:
                done["summary"] = run_sweep(spec, tmp_path / "dask",
                                            scheduler=cluster.scheduler_address,
                                            progress=False)
            except Exception as exc:  # surfaced by the assertion below
                done["error"] = exc

        thread = threading.Thread(target=sweep)
        thread.start()
        killed = None
        deadline = time.monotonic() + 120
        while killed is None and time.monotonic() < deadline and thread.is_alive():
            busy = client.processing()  # worker address -> keys in progress
            for addr, keys in busy.items():
                if any(str(k).startswith("vfensemble-launch") for k in keys):
                    pid = client.run(os.getpid, workers=[addr])[addr]
                    os.kill(pid, signal.SIGKILL)
                    killed = addr
                    break
            time.sleep(0.05)
        thread.join(timeout=300)
        assert killed is not None, "no launch was seen running"
        assert "error" not in done, done.get("error")
        assert done["summary"]["shards_run"] == 4
    finally:
        client.close()
        cluster.close()
    pd.testing.assert_frame_equal(read_members(tmp_path / "dask"),
                                  read_members(tmp_path / "local"))
