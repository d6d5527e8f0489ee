"""A corpus of hostile inputs across every command: each is refused with exit code
2, exactly one `error:` line on stderr naming the file, option or value, nothing on stdout,
and no output left behind (an existing output folder is untouched).

Every case is refused before any computation, so the corpus stays fast; a few subprocess
runs check the real stderr (no Taichi start-up line) and the framework's usage errors.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from vfensemble.cli import app
from vfensemble.tuning.twins import SYNTHETIC_DIR
from vfensemble.waveform import channel_names

ENV = {"COLUMNS": "200"}
H1 = SYNTHETIC_DIR / "H1.csv"
BAGLS = Path(__file__).resolve().parents[1] / "datasets" / "bagls"


def _toml(folder: Path, name: str, body: str) -> str:
    path = folder / name
    path.write_text(body)
    return str(path)


def _waveform(folder: Path, name: str, n: int = 400, dt_ms: float = 0.5, scale: float = 0.01,
              sidecar: dict | None = None) -> str:
    t = np.arange(n) * dt_ms
    df = pd.DataFrame({c: scale * np.sin(2 * np.pi * t / (10 * dt_ms) + i)
                       for i, c in enumerate(channel_names(3))})
    df.insert(0, "time_ms", t)
    path = folder / f"{name}.csv"
    df.to_csv(path, index=False)
    if sidecar is not None:
        path.with_suffix(".json").write_text(json.dumps(sidecar))
    return str(path)


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, str]:
    d = tmp_path_factory.mktemp("hostile")
    f = {
        "n_string": _toml(d, "n_string.toml", '[absolute]\nn = "three"\n'),
        "n_float": _toml(d, "n_float.toml", "[absolute]\nn = 2.7\n"),
        "ps_bool": _toml(d, "ps_bool.toml", 'base = "nominal"\n[absolute]\nPs = true\n'),
        "d_5cm": _toml(d, "d_5cm.toml", 'base = "nominal"\n[absolute]\nd = 5\n'),
        "ps_huge": _toml(d, "ps_huge.toml", 'base = "nominal"\n[absolute]\nPs = 1e6\n'),
        "m_list_str": _toml(d, "m_str.toml", 'base = "nominal"\n[factors]\nm = ["a", 1]\n'),
        "name_int": _toml(d, "name_int.toml", 'base = "nominal"\nname = 3\n'),
        "fs_string": _waveform(d, "fs_string", sidecar={"fs_hz": "2000", "units": "cm"}),
        "fs_null": _waveform(d, "fs_null", sidecar={"fs_hz": None, "units": "cm"}),
        "fs_negative": _waveform(d, "fs_negative", sidecar={"fs_hz": -2000, "units": "cm"}),
        "units_list": _waveform(d, "units_list", sidecar={"fs_hz": 2000, "units": ["cm"]}),
        "five_rows": _waveform(d, "five_rows", n=5),
        "slow_clock": _waveform(d, "slow_clock", dt_ms=5e8),
        "huge_edges": _waveform(d, "huge_edges", scale=7e4),
        "waveform": _waveform(d, "good", sidecar={"fs_hz": 2000.0, "units": "cm",
                                                  "source": "made up"}),
        "file": str(d / "a_file.txt"),
        "empty_rrd": str(d / "empty.rrd"),
        "corrupt_rrd": str(d / "corrupt.rrd"),
        "points_huge": str(d / "points.csv"),
        "dir": str(d),
    }
    Path(f["file"]).write_text("not a folder\n")
    Path(f["empty_rrd"]).write_bytes(b"")
    Path(f["corrupt_rrd"]).write_bytes(b"RRF2" + bytes(range(256)) * 8)
    Path(f["points_huge"]).write_text("Q_lr,Q_ap,name\n1.2,1.1,ok\n1e300,1.0,wild\n")
    return f


# (arguments, words the one error line must hold). `{key}` is a path from `files`;
# `{out}` a fresh output folder that must stay absent.
CASES: dict[str, tuple[list[str], list[str]]] = {
    # TOML parameter files: strict types, physical ranges
    "toml n string": (["simulate", "--params", "{n_string}", "--out", "{out}"],
                      ["n_string.toml", "n = 'three'", "integer"]),
    "toml n float": (["simulate", "--params", "{n_float}", "--out", "{out}"],
                     ["n_float.toml", "n = 2.7", "integer"]),
    "toml Ps bool": (["simulate", "--params", "{ps_bool}", "--out", "{out}"],
                     ["ps_bool.toml", "Ps = True", "not a number"]),
    "toml d 5 cm": (["simulate", "--params", "{d_5cm}", "--out", "{out}"],
                    ["d_5cm.toml", "d_L_lo_1 = 5", "physical range"]),
    "toml Ps 1e6": (["simulate", "--params", "{ps_huge}", "--out", "{out}"],
                    ["ps_huge.toml", "Ps = 1e+06", "physical range"]),
    "toml list of strings": (["asymmetry", "{m_list_str}"], ["m_str.toml", "['a', 1]"]),
    "toml name int": (["classify", "{name_int}"], ["name_int.toml", "name = 3"]),
    # waveforms and sidecars: every error names the file that was passed
    "sidecar fs string": (["analyze", "{fs_string}", "--out", "{out}"],
                          ["fs_string.csv", "fs_string.json", 'fs_hz = "2000"']),
    "sidecar fs null": (["analyze", "{fs_null}", "--out", "{out}"],
                        ["fs_null.csv", "fs_hz = null"]),
    "sidecar fs negative": (["tune", "{fs_negative}", "--out", "{out}"],
                            ["fs_negative.csv", "fs_hz = -2000", "allowed range"]),
    "sidecar units list": (["analyze", "{units_list}", "--out", "{out}"],
                           ["units_list.csv", "units"]),
    "waveform 5 rows": (["analyze", "{five_rows}", "--out", "{out}"],
                        ["five_rows.csv", "only 5 rows"]),
    "waveform fs 2e-6 Hz": (["analyze", "{slow_clock}", "--out", "{out}"],
                            ["slow_clock.csv", "2e-06 Hz", "allowed range"]),
    "waveform 7e4 cm": (["tune", "{huge_edges}", "--out", "{out}"],
                        ["huge_edges.csv", "allowed range", "cm"]),
    # option values: NaN, zero, negative, absurd sizes
    "window-ms nan": (["analyze", "{waveform}", "--window-ms", "nan", "--out", "{out}"],
                      ["'--window-ms'", "nan"]),
    "window-ms 1e300": (["analyze", "{waveform}", "--window-ms", "1e300", "--out", "{out}"],
                        ["'--window-ms'", "1e+300", "allowed range"]),
    "tol-f nan": (["tune", "{waveform}", "--tol-f", "nan", "--out", "{out}"], ["'--tol-f'"]),
    "tol-h negative": (["tune", "{waveform}", "--tol-h", "-1", "--out", "{out}"],
                       ["'--tol-h'", "-1"]),
    "fft-points 1e8": (["analyze", "{waveform}", "--fft-points", "100000000", "--out", "{out}"],
                       ["'--fft-points'", "100000000", "allowed range"]),
    "threads 0": (["simulate", "--threads", "0", "--out", "{out}"], ["'--threads'", "0"]),
    "sweep threads 0": (["sweep", "default", "--threads", "0", "--out", "{out}"],
                        ["'--threads'", "0"]),
    "map workers 0": (["map", "--spec", "default", "--workers", "0", "--out", "{out}"],
                      ["'--workers'", "0"]),
    "budget-mb 0": (["bench", "--budget-mb", "0"], ["'--budget-mb'", "0"]),
    "budget-mb -1": (["bench", "--budget-mb", "-1"], ["'--budget-mb'", "-1"]),
    "budget-mb nan": (["bench", "--budget-mb", "nan"], ["'--budget-mb'", "nan"]),
    "bench duration inf": (["bench", "--duration", "inf"], ["'--duration'", "inf"]),
    "fps 1e12": (["extract", str(BAGLS / "clip0.mp4"), "--fps", "1e12", "--out", "{out}"],
                 ["'--fps'", "1e+12", "allowed range"]),
    "positions abc": (["extract", str(BAGLS / "clip0.mp4"), "--positions", "0.5,abc",
                       "--out", "{out}"], ["'--positions'", "0.5,abc"]),
    "q 1e300": (["simulate", "--q", "1e300", "--out", "{out}"], ["'--q'", "1e+300"]),
    "dt negative": (["tune", "{waveform}", "--dt", "-0.01", "--out", "{out}"], ["'--dt'"]),
    "dt 1e-12": (["simulate", "--dt", "1e-12", "--out", "{out}"], ["'--dt'", "1e-12"]),
    "bench sizes 1e12": (["bench", "--sizes", "1000000000000"], ["--sizes", "1000000000000"]),
    "simulate duration 1e7": (["simulate", "--duration", "1e7", "--out", "{out}"],
                              ["7360 MB", "budget"]),
    "simulate duration 1e9": (["simulate", "--duration", "1e9", "--out", "{out}"],
                              ["1e+09", "RK4 steps, over the kernel's"]),
    "classify Q 1e300": (["classify", "--points", "{points_huge}"],
                         ["points.csv", "row 3", "1e+300", "allowed range"]),
    "collision choice": (["simulate", "--collision", "2k", "--out", "{out}"],
                         ["'--collision'", "'2k'", "'k', '3k'"]),
    "body-damping choice": (["simulate", "--body-damping", "half", "--out", "{out}"],
                            ["'--body-damping'", "'half'", "'nominal', 'printed'"]),
    "unknown subject": (["simulate", "--subject", "Z9", "--out", "{out}"], ["'Z9'"]),
    # framework usage errors
    "missing argument": (["analyze"], ["Missing argument", "WAVEFORM"]),
    "unknown option": (["simulate", "--speed", "3"], ["No such option", "--speed"]),
    "bad int": (["tune", "{waveform}", "--seed", "x1"], ["'--seed'", "'x1'"]),
    # output locations, refused before any work
    "out is a file": (["simulate", "--out", "{file}"], ["--out", "a_file.txt", "not a folder"]),
    "out under a file": (["analyze", "{waveform}", "--out", "{file}/sub"],
                         ["--out", "a_file.txt", "is a file"]),
    "sweep out is a file": (["sweep", "default", "--out", "{file}"], ["--out", "a_file.txt"]),
    "map out is a file": (["map", "--spec", "default", "--out", "{file}"],
                          ["--out", "a_file.txt"]),
    "extract out is a file": (["extract", str(BAGLS / "clip0.mp4"), "--out", "{file}"],
                              ["--out", "a_file.txt"]),
    # review checks the file before the viewer starts
    "review empty": (["review", "{empty_rrd}"], ["empty.rrd", "empty"]),
    "review corrupt": (["review", "{corrupt_rrd}"], ["corrupt.rrd", "not a readable"]),
    "review not rrd": (["review", "{file}"], ["a_file.txt", "not a .rrd file"]),
}


def _refused(res, words: list[str]) -> str:
    assert res.exit_code == 2, (res.exit_code, res.output)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), lines
    for w in words:
        assert w in lines[0], (w, lines[0])
    assert res.stdout == ""
    assert "Traceback" not in res.stderr
    return lines[0]


@pytest.mark.parametrize("case", list(CASES))
def test_hostile_input_is_refused_in_one_line(case, files, tmp_path):
    args, words = CASES[case]
    out = tmp_path / "out"
    argv = [a.format(out=out, **files) for a in args]
    res = CliRunner().invoke(app, argv, env=ENV)
    _refused(res, [w.format(**files) for w in words])
    assert not out.exists()


def test_an_output_name_taken_by_a_folder_is_refused_before_the_work(tmp_path):
    out = tmp_path / "out"
    (out / "simulation.rrd").mkdir(parents=True)
    (out / "summary.json").write_text("previous\n")
    res = CliRunner().invoke(app, ["simulate", "--out", str(out)], env=ENV)
    line = _refused(res, ["--out", "simulation.rrd", "is a folder"])
    assert "simulation.rrd" in line
    assert sorted(p.name for p in out.iterdir()) == ["simulation.rrd", "summary.json"]
    assert (out / "summary.json").read_text() == "previous\n"


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0,
                    reason="root writes into read-only folders")
def test_a_read_only_output_folder_is_refused(tmp_path):
    out = tmp_path / "ro"
    out.mkdir()
    out.chmod(0o500)
    try:
        res = CliRunner().invoke(app, ["simulate", "--out", str(out / "x")], env=ENV)
        _refused(res, ["--out", "not writable"])
    finally:
        out.chmod(0o700)


def test_a_failure_during_the_work_leaves_previous_results_untouched(tmp_path, monkeypatch):
    """All files of a command or none: a crash while writing the recording (the last file)
    leaves the previous set as it was and no staging folder behind."""
    import vfensemble.recording.analysis as rec

    out = tmp_path / "out"
    out.mkdir()
    (out / "features.json").write_text("previous\n")

    def broken(*a, **k):
        raise KeyboardInterrupt  # as if Ctrl-C came while the recording was written

    monkeypatch.setattr(rec, "write_analysis", broken)
    res = CliRunner().invoke(app, ["analyze", str(H1), "--out", str(out)], env=ENV)
    assert res.exit_code == 130
    assert [p.name for p in out.iterdir()] == ["features.json"]
    assert (out / "features.json").read_text() == "previous\n"


def test_unusual_but_valid_values_warn_in_one_line(tmp_path):
    p = tmp_path / "loud.toml"
    p.write_text('base = "nominal"\n[absolute]\nPs = 0.06\n')
    res = CliRunner().invoke(app, ["asymmetry", str(p)], env=ENV)
    assert res.exit_code == 0, res.output
    assert res.stderr.strip().splitlines() == [
        f"warning: {p}: Ps = 0.06 is unusual (|Ps| > 0.05, subglottal pressure "
        "(g/(cm ms^2)))"]


def test_subject_ids_are_case_insensitive():
    res = CliRunner().invoke(app, ["classify", "--subject", "h1", "--json"], env=ENV)
    assert res.exit_code == 0, res.output
    upper = CliRunner().invoke(app, ["classify", "--subject", "H1", "--json"], env=ENV)
    assert json.loads(res.stdout)["label"] == json.loads(upper.stdout)["label"]
    assert json.loads(res.stdout)["Q_lr"] == json.loads(upper.stdout)["Q_lr"]


def _run(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if not k.startswith("VFENSEMBLE")}
    return subprocess.run([sys.executable, "-m", "vfensemble", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)


def test_real_stderr_holds_only_the_project_lines(tmp_path):
    """A real process: no `[Taichi] Starting on arch=x64` (nor any other library line) on
    stderr, the default --out follows recordings/<command>-<input stem>/."""
    res = _run("simulate", "--subject", "h1", "--duration", "10", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    noise = [ln for ln in res.stderr.splitlines() if "ticache.lock" not in ln]
    assert noise == [], res.stderr  # (a concurrent run may hold Taichi's cache lock)
    assert "[Taichi]" not in res.stdout
    out = tmp_path / "recordings" / "simulate-H1"
    assert sorted(p.name for p in out.iterdir()) == [
        "signals.csv", "signals.json", "signals.parquet", "simulation.rrd", "summary.json"]


@pytest.mark.parametrize("args, words", [
    (["extract", "clip.mp4", "--positions", "0.5,abc"], ["'--positions'", "'0.5,abc'"]),
    (["analyze"], ["Missing argument 'WAVEFORM'"]),
    (["simulate", "--speed"], ["No such option: --speed"]),
])
def test_real_usage_errors_are_one_line(tmp_path, args, words):
    res = _run(*args, cwd=tmp_path)
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), res.stderr
    assert all(w in lines[0] for w in words), lines[0]
    assert res.stdout == "" and not any(tmp_path.iterdir())



def test_staged_outputs_all_or_nothing(tmp_path):
    from vfensemble.errors import OutputError
    from vfensemble.io import staged_outputs

    out = tmp_path / "new" / "out"
    with pytest.raises(RuntimeError), staged_outputs(out, ["a.txt"]) as stage:
        (stage / "a.txt").write_text("half")
        raise RuntimeError("failed mid-work")
    assert not (tmp_path / "new").exists()  # the folders made for the failed run are gone
    with staged_outputs(out, ["a.txt", "b.txt"]) as stage:
        (stage / "a.txt").write_text("1")
        (stage / "b.txt").write_text("2")
        assert not (out / "a.txt").exists()  # nothing in place before the end
    assert sorted(p.name for p in out.iterdir()) == ["a.txt", "b.txt"]
    (out / "c.txt").mkdir()
    with pytest.raises(OutputError, match="c.txt is a folder"), staged_outputs(out) as stage:
        (stage / "a.txt").write_text("new")
        (stage / "c.txt").write_text("clash")  # a name nobody declared, taken by a folder
    assert (out / "a.txt").read_text() == "1"  # the previous set is untouched
    assert sorted(p.name for p in out.iterdir()) == ["a.txt", "b.txt", "c.txt"]
