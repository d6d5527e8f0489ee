"""Damaged and contested sweep folders: every shard is verified against
the spec before use. `sweep --resume` names each damaged shard and recomputes it (the table
then equals an uninterrupted run's); `map` refuses it in one line naming the file and the
command that repairs it. A folder has one writer (a lock naming its pid and host); a sweep
killed by Ctrl-C, SIGTERM or SIGKILL resumes to the uninterrupted table."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from vfensemble.cli import app
from vfensemble.sweep import read_members
from vfensemble.sweep.lock import LOCK_FILE, LockError, folder_lock

ENV = {"COLUMNS": "120"}
# 12 members of 40 ms in 3 shards of 4: small enough to add little to the suite.
SPEC = """
name = "faults"
base = "nominal"
duration_ms = 40.0
tail_ms = 20.0
shard_members = 4
[[axes]]
key = "Q_R"
values = [0.9, 1.0, 1.1]
[[axes]]
key = "ap"
values = [1.0, 1.5]
[[axes]]
key = "Ps"
mode = "absolute"
values = [0.006, 0.008]
"""
NAMES = [f"shard-{i:06d}.parquet" for i in range(3)]
# The interruption needs shards in more than one kernel launch (a launch's shards are
# written one right after another): 1536 members in 3 shards of 512, launches of 2.
LONG_SPEC = SPEC.replace("shard_members = 4", "shard_members = 512").replace(
    "values = [0.9, 1.0, 1.1]", "lo = 0.9\nhi = 1.1\ncount = 384")


def run(*args):
    return CliRunner().invoke(app, [str(a) for a in args], env=ENV)


def _uninterrupted(tmp_path_factory, name: str, text: str):
    """An uninterrupted sweep of spec `text`: (spec file, folder, member table)."""
    root = tmp_path_factory.mktemp(name)
    spec = root / f"{name}.toml"
    spec.write_text(text)
    res = run("sweep", spec, "--out", root / "ref")
    assert res.exit_code == 0, res.output
    return spec, root / "ref", read_members(root / "ref")


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    return _uninterrupted(tmp_path_factory, "faults", SPEC)


@pytest.fixture(scope="module")
def long_reference(tmp_path_factory):
    return _uninterrupted(tmp_path_factory, "faults_long", LONG_SPEC)


def _truncated(shards):
    data = (shards / NAMES[1]).read_bytes()
    (shards / NAMES[1]).write_bytes(data[: len(data) // 2])


def _empty(shards):
    (shards / NAMES[1]).write_bytes(b"")


def _random(shards):
    (shards / NAMES[1]).write_bytes(os.urandom((shards / NAMES[1]).stat().st_size))


def _copy_of_another(shards):
    shutil.copyfile(shards / NAMES[0], shards / NAMES[1])


def _rewrite(shards, change):
    """Rewrite shard 1 as valid Parquet with its identity record kept (the worst case: a
    tool that preserves the schema metadata)."""
    table = pq.read_table(shards / NAMES[1])
    meta = table.schema.metadata
    pq.write_table(change(table).replace_schema_metadata(meta), shards / NAMES[1])


def _two_rows_dropped(shards):
    _rewrite(shards, lambda t: t.slice(0, t.num_rows - 2))


def _f0_altered(shards):
    def change(t):
        i = t.column_names.index("f0_hz")
        return t.set_column(i, "f0_hz", pa.array([123.0] * t.num_rows))
    _rewrite(shards, change)


def _rewritten_by_pandas(shards):
    df = pd.read_parquet(shards / NAMES[1])
    df.to_parquet(shards / NAMES[1], index=False)


def _extra_shard(shards):
    shutil.copyfile(shards / NAMES[0], shards / "shard-000099.parquet")


# (damage, damaged file, what the refusal says)
CASES = {
    "truncated": (_truncated, NAMES[1], "not a readable Parquet file"),
    "empty": (_empty, NAMES[1], "not a readable Parquet file (empty"),
    "random-bytes": (_random, NAMES[1], "not a readable Parquet file"),
    "copy-of-another": (_copy_of_another, NAMES[1], "holds shard 0"),
    "two-rows-dropped": (_two_rows_dropped, NAMES[1], "has 2 rows, shard 1 has 4 members"),
    "f0-altered": (_f0_altered, NAMES[1], "differs from its checksum"),
    "rewritten-by-pandas": (_rewritten_by_pandas, NAMES[1], "carries no shard record"),
    "extra-shard": (_extra_shard, "shard-000099.parquet", "no shard 99 in this sweep of 3"),
}


@pytest.mark.parametrize("case", CASES)
def test_a_damaged_shard_is_refused_by_map_and_recomputed_by_resume(reference, tmp_path, case):
    spec, ref, table = reference
    damage, name, reason = CASES[case]
    folder = tmp_path / "sw"
    shutil.copytree(ref, folder)
    damage(folder / "shards")

    refused = run("map", folder, "--out", tmp_path / "maps")
    assert refused.exit_code == 2, refused.output
    line = refused.stderr
    assert line.count("\n") == 1 and name in line and reason in line, line
    assert f"vfensemble sweep {spec} --out {folder} --resume" in line, line
    assert not (tmp_path / "maps").exists()

    resumed = run("sweep", spec, "--out", folder, "--resume")
    assert resumed.exit_code == 0, resumed.output
    verb = "removed" if case == "extra-shard" else "recomputed"
    [report] = [ln for ln in resumed.stdout.splitlines() if name in ln]
    assert report.startswith(f"{verb} {folder}/shards/{name}: ") and reason in report, report
    ran = "(3 already done); ran 0 members" if case == "extra-shard" else \
        "(2 already done); ran 4 members"
    assert ran in resumed.stdout, resumed.stdout
    assert sorted(p.name for p in (folder / "shards").iterdir()) == NAMES
    pd.testing.assert_frame_equal(read_members(folder), table)


def test_stale_temporary_files_are_removed_on_resume(reference, tmp_path):
    spec, ref, table = reference
    folder = tmp_path / "sw"
    shutil.copytree(ref, folder)
    (folder / "shards" / NAMES[2]).unlink()
    # What an interrupted atomic write leaves: `.NAME.RANDOM.tmp` beside the file.
    (folder / "shards" / f".{NAMES[2]}.k3j2x1.tmp").write_bytes(b"PAR1 half a shard")
    (folder / ".sweep.json.a8f0q.tmp").write_text("{")
    (folder / "notes.txt").write_text("mine")  # not ours: left alone
    res = run("sweep", spec, "--out", folder, "--resume")
    assert res.exit_code == 0, res.output
    assert "removed 2 stale temporary files" in res.stdout
    assert sorted(p.name for p in folder.iterdir()) == [
        "notes.txt", "shards", "spec.json", "sweep.json"]
    assert sorted(p.name for p in (folder / "shards").iterdir()) == NAMES
    pd.testing.assert_frame_equal(read_members(folder), table)


def test_an_edited_spec_json_is_refused(reference, tmp_path):
    _, ref, _ = reference
    folder = tmp_path / "sw"
    shutil.copytree(ref, folder)
    text = (folder / "spec.json").read_text()
    (folder / "spec.json").write_text(text.replace('"duration_ms": 40.0', '"duration_ms": 50.0'))
    res = run("map", folder, "--out", tmp_path / "maps")
    assert res.exit_code == 2 and res.stderr.count("\n") == 1
    assert "spec.json: its spec does not match its fingerprint" in res.stderr


HOLDER = """
import sys
from vfensemble.sweep.lock import folder_lock
with folder_lock(sys.argv[1]):
    print("held", flush=True)
    sys.stdin.read()
"""


def test_a_locked_folder_is_refused_naming_its_owner(reference, tmp_path):
    """A real second process holds the folder: a resume says who and exits 2, touching
    nothing; once that process is killed, its lock is stale and the resume proceeds."""
    spec, ref, table = reference
    folder = tmp_path / "sw"
    shutil.copytree(ref, folder)
    (folder / "shards" / NAMES[1]).unlink()
    holder = subprocess.Popen([sys.executable, "-c", HOLDER, str(folder)],
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline() == "held\n"
        before = {p: p.read_bytes() for p in folder.rglob("*") if p.is_file()}
        res = run("sweep", spec, "--out", folder, "--resume")
        assert res.exit_code == 2, res.output
        assert res.stderr.count("\n") == 1, res.stderr
        assert f"a sweep runs there (pid {holder.pid} on {socket.gethostname()}" in res.stderr
        assert str(folder / LOCK_FILE) in res.stderr
        assert {p: p.read_bytes() for p in folder.rglob("*") if p.is_file()} == before
        with pytest.raises(LockError, match=f"pid {holder.pid} on"):  # the lock itself
            with folder_lock(folder):
                pass
        missing = run("map", folder, "--out", tmp_path / "maps")
        assert missing.exit_code == 2 and f"a sweep is still running there (pid {holder.pid}" \
            in missing.stderr, missing.stderr
    finally:
        holder.kill()
        holder.wait()
    assert (folder / LOCK_FILE).exists()  # SIGKILL left it behind
    res = run("sweep", spec, "--out", folder, "--resume")
    assert res.exit_code == 0, res.output
    assert f"took over the stale lock of pid {holder.pid}" in res.stdout
    assert "(no longer running)" in res.stdout
    assert not (folder / LOCK_FILE).exists()
    pd.testing.assert_frame_equal(read_members(folder), table)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGKILL],
                         ids=["ctrl-c", "sigterm", "sigkill"])
def test_an_interrupted_sweep_resumes_to_the_uninterrupted_table(long_reference, tmp_path, sig):
    """A real `vfensemble sweep` process signalled as soon as its first shard is on disk
    (the second launch is then running)."""
    spec, _, table = long_reference
    folder = tmp_path / "sw"
    env = {**os.environ, "ENABLE_TAICHI_HEADER_PRINT": "0", "TI_SKIP_VERSION_CHECK": "ON"}
    # SIGINT at its default in the child, as at a terminal (pytest-xdist's workers ignore it,
    # and a child inherits that).
    proc = subprocess.Popen([sys.executable, "-m", "vfensemble", "sweep", str(spec), "--out",
                             str(folder)], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    first = folder / "shards" / NAMES[0]
    deadline = time.monotonic() + 300
    while not first.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.005)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    done = sorted(p.name for p in (folder / "shards").glob("shard-*.parquet"))
    assert NAMES[0] in done and len(done) < 3, (done, err)
    if sig == signal.SIGINT:
        assert proc.returncode == 130 and "interrupted" in err
        assert not (folder / LOCK_FILE).exists()
    else:
        assert proc.returncode == -sig
    res = run("sweep", spec, "--out", folder, "--resume")
    assert res.exit_code == 0, res.output
    assert f"({len(done)} already done)" in res.stdout
    pd.testing.assert_frame_equal(read_members(folder), table)


def test_an_unreachable_scheduler_writes_nothing(reference, tmp_path, monkeypatch):
    from vfensemble.sweep import run as sweep_run

    monkeypatch.setattr(sweep_run, "CONNECT_TIMEOUT_S", 1)
    spec, _, _ = reference
    res = run("sweep", spec, "--out", tmp_path / "out", "--scheduler", "tcp://127.0.0.1:1")
    assert res.exit_code == 2, res.output
    assert res.stderr.count("\n") == 1 and "--scheduler tcp://127.0.0.1:1: cannot connect" \
        in res.stderr
    assert not (tmp_path / "out").exists()


def test_a_new_sweep_failing_before_its_first_shard_leaves_nothing(reference, tmp_path,
                                                                   monkeypatch):
    from vfensemble.errors import SpecError
    from vfensemble.sweep import run as sweep_run

    def broken(spec, indices, threads=None):  # the local path runs shards in groups
        raise SpecError(f"{spec.source}: shard {indices[0]}: a bound broken by the axes "
                        f"together")

    monkeypatch.setattr(sweep_run, "run_shards", broken)
    spec, _, _ = reference
    res = run("sweep", spec, "--out", tmp_path / "new")
    assert res.exit_code == 2 and "shard 0: a bound broken" in res.stderr, res.output
    assert list(tmp_path.iterdir()) == []


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_a_ctrl_c_swallowed_in_a_weakref_callback_still_stops_the_sweep():
    """CPython drops a KeyboardInterrupt raised inside a weakref callback ("Exception
    ignored in ..."); under load a real Ctrl-C landed there and the sweep ran on to its end.
    The latch remembers it and raises it between shards."""
    import weakref

    from vfensemble.sweep.interrupt import interrupt_latch

    class Thing:
        pass

    previous = signal.signal(signal.SIGINT, signal.default_int_handler)  # xdist ignores it
    try:
        with interrupt_latch() as latch:
            thing = Thing()
            ref = weakref.ref(thing, lambda _: signal.raise_signal(signal.SIGINT))
            del thing  # the callback's KeyboardInterrupt is swallowed here
            assert ref() is None and latch.requested
            with pytest.raises(KeyboardInterrupt):
                latch.check()
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
        # Over a handler of the caller's own, the latch leaves it in place.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        with interrupt_latch() as latch:
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
            latch.check()
    finally:
        signal.signal(signal.SIGINT, previous)
