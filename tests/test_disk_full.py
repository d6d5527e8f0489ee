"""A full disk while a command writes its outputs (ENOSPC, raised where a file is moved
into place, as a full device does while the file is written): one `error:` line naming the
output and saying that nothing already written was lost, exit 2; the earlier files stay as
they were, and a sweep resumes to the uninterrupted table."""

from __future__ import annotations

import errno
import os
from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

import vfensemble.io as vio
from vfensemble.cli import app

ROOT = Path(__file__).resolve().parents[1]
ENV = {"COLUMNS": "200"}
SAYS = "no space left on the device while writing it; nothing already written was lost"


def run(*args):
    return CliRunner().invoke(app, [str(a) for a in args], env=ENV)


def full_at(monkeypatch, name: str) -> None:
    """Make the device full when a file called `name` is written."""
    replace = os.replace

    def full(src, dst):
        if Path(dst).name == name:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return replace(src, dst)

    monkeypatch.setattr(vio.os, "replace", full)


def one_line(result, path: Path) -> None:
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0] == f"error: {path}: {SAYS}" + lines[0].split(SAYS)[1]
    assert "internal error" not in result.stderr


def test_simulate_names_the_full_output_and_keeps_the_earlier_files(tmp_path, monkeypatch):
    out = tmp_path / "h1"
    assert run("simulate", "--subject", "H1", "--duration", 40, "--out", out).exit_code == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    full_at(monkeypatch, "signals.parquet")
    one_line(run("simulate", "--subject", "H2", "--duration", 40, "--out", out),
             out / "signals.parquet")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_extract_names_the_full_output(tmp_path, monkeypatch):
    full_at(monkeypatch, "area.csv")
    out = tmp_path / "c0"
    one_line(run("extract", ROOT / "datasets" / "bagls" / "clip0.mp4", "--out", out),
             out / "area.csv")
    assert not out.exists()


def test_tune_names_the_full_output(tmp_path, monkeypatch):
    full_at(monkeypatch, "report.json")
    out = tmp_path / "t"
    wave = ROOT / "vfensemble" / "data" / "synthetic" / "H1.csv"
    one_line(run("tune", wave, "--method", "thesis", "--no-region", "--budget", 40,
                 "--out", out), out / "report.json")
    assert not (out / "params.toml").exists()


def test_sweep_keeps_its_shards_and_resumes(tmp_path, monkeypatch):
    spec = ROOT / "datasets" / "examples" / "tiny.toml"
    ref = tmp_path / "ref"
    assert run("sweep", spec, "--out", ref).exit_code == 0
    out = tmp_path / "sw"
    with monkeypatch.context() as m:
        full_at(m, "shard-000001.parquet")
        res = run("sweep", spec, "--out", out)
    one_line(res, out / "shards" / "shard-000001.parquet")
    assert f"`vfensemble sweep {spec} --out {out} --resume` finishes the sweep" in res.stderr
    assert (out / "shards" / "shard-000000.parquet").is_file()
    assert run("sweep", spec, "--out", out, "--resume").exit_code == 0
    for name in ("shard-000000.parquet", "shard-000001.parquet", "shard-000002.parquet"):
        pd.testing.assert_frame_equal(pd.read_parquet(out / "shards" / name),
                                      pd.read_parquet(ref / "shards" / name))


@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EDQUOT])
def test_message_names_where_a_staged_file_was_going(tmp_path, code):
    staged = tmp_path / "out" / f"{vio.STAGE_PREFIX}abc" / ".extract-x" / "waveforms.csv"
    assert vio.disk_full_message(staged).startswith(f"{tmp_path / 'out' / 'waveforms.csv'}: ")
    assert code in vio.DISK_FULL
