"""`vfensemble simulate` and `vfensemble bench` end to end, recordings read back."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from vfensemble.cli import app
from vfensemble.recording import inspect_recording, read_recording, read_scalars

ENV = {"COLUMNS": "120"}


@pytest.fixture(scope="module")
def h1_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim") / "H1"
    res = CliRunner().invoke(app, ["simulate", "--subject", "H1", "--duration", "60",
                                   "--out", str(out)], env=ENV)
    assert res.exit_code == 0, res.output
    return out, res


def test_simulate_writes_signals_summary_recording(h1_run):
    out, res = h1_run
    df = pd.read_csv(out / "signals.csv")
    assert list(df.columns) == ["time_ms", "left_ventral", "left_medial", "left_dorsal",
                                "right_ventral", "right_medial", "right_dorsal"]
    assert len(df) == 120 and df["time_ms"].iloc[1] == 0.5
    pq = pd.read_parquet(out / "signals.parquet")
    np.testing.assert_allclose(pq.to_numpy(), df.to_numpy(), rtol=1e-9, atol=1e-15)
    assert (df["right_medial"] >= df["left_medial"]).all()  # right positive, left negative
    summary = json.loads((out / "summary.json").read_text())
    assert summary["diverged"] is False
    ch = summary["channels"]["left_medial"]
    assert 120 < ch["f0_hz"] < 220 and ch["amplitude_cm"] > 0.01 and ch["sustained"]
    assert summary["parameters"]["name"] == "H1"
    assert "left_medial" in res.stdout and "sustained" in res.stdout


def test_simulation_recording_layout_and_values(h1_run):
    out, _ = h1_run
    rrd = out / "simulation.rrd"
    entities = set(read_recording(rrd))
    for seg in ("ventral", "medial", "dorsal"):
        assert f"/edges/{seg}" in entities
    for e in ("/masses/left", "/masses/right", "/aero/area", "/aero/pressure", "/aero/flow",
              "/parameters"):
        assert e in entities
    samples, values = read_scalars(rrd, "edges/medial")
    df = pd.read_csv(out / "signals.csv")
    np.testing.assert_array_equal(samples, np.arange(120))
    np.testing.assert_allclose(values[:, 0], df["left_medial"], rtol=1e-9)
    np.testing.assert_allclose(values[:, 1], df["right_medial"], rtol=1e-9)
    _, masses = read_scalars(rrd, "masses/left")
    assert masses.shape == (120, 7)
    info = inspect_recording(rrd)
    assert info["/edges/ventral"]["timelines"]["sample"] == (0, 119)
    # the blueprint travels in the file
    from rerun.chunk import RrdReader

    assert sum(1 for _ in RrdReader(str(rrd)).stream()) > 0


@pytest.mark.parametrize("preset", ["two-mass", "three-mass", "multi-mass"])
def test_simulate_presets_and_q(tmp_path, preset):
    out = tmp_path / preset
    res = CliRunner().invoke(app, ["simulate", "--preset", preset, "--q", "0.8",
                                   "--duration", "30", "--out", str(out)], env=ENV)
    assert res.exit_code == 0, res.output
    df = pd.read_csv(out / "signals.csv")
    n = {"two-mass": 1, "three-mass": 1, "multi-mass": 3}[preset]
    if n == 1:
        assert list(df.columns) == ["time_ms", "left_seg1", "right_seg1"]
    assert (out / "simulation.rrd").exists()


def test_simulate_params_toml_and_states(tmp_path):
    p = tmp_path / "mine.toml"
    p.write_text('base = "nominal"\naero = "segment"\n[factors]\nm_R = 1.1\n')
    out = tmp_path / "out"
    res = CliRunner().invoke(app, ["simulate", "--params", str(p), "--duration", "20",
                                   "--states", "--out", str(out)], env=ENV)
    assert res.exit_code == 0, res.output
    st = pd.read_parquet(out / "states.parquet")
    assert "x_right_upper_dorsal" in st.columns and "flow" in st.columns and len(st) == 40
    assert json.loads((out / "summary.json").read_text())["parameters"]["aero"] == "segment"


@pytest.mark.parametrize("args,needle", [
    (["--subject", "Q9"], "unknown id 'Q9'"),
    (["--params", "missing.toml"], "no such file"),
    (["--duration", "-5"], "'--duration': -5 is outside the allowed range > 0"),
    (["--dt", "0.003"], "must divide the output period"),
    (["--subject", "H1", "--preset", "two-mass"], "only one of"),
    (["--collision", "2k"], "'2k' is not one of 'k', '3k'"),
])
def test_simulate_bad_input_one_line_exit_2_nothing_written(tmp_path, args, needle):
    out = tmp_path / "out"
    res = CliRunner().invoke(app, ["simulate", *args, "--out", str(out)], env=ENV)
    assert res.exit_code == 2, res.output
    assert needle in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    assert "Traceback" not in res.output
    assert not out.exists() or not any(out.iterdir())


def test_invalid_toml_names_key(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text('base = "nominal"\n[factors]\nstiffness = 2\n')
    res = CliRunner().invoke(app, ["simulate", "--params", str(p), "--out",
                                   str(tmp_path / "o")], env=ENV)
    assert res.exit_code == 2 and "stiffness" in res.stderr


def test_bench_json_structure():
    res = CliRunner().invoke(app, ["bench", "--sizes", "1,50", "--duration", "10",
                                   "--scipy-members", "1", "--json"], env=ENV)
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["model"] == "seven-mass" and doc["duration_ms"] == 10
    assert doc["machine"]["cpu"] and doc["machine"]["cpus"] >= 1  # the CPU is named
    assert [r["n_members"] for r in doc["runs"]] == [1, 50]
    for r in doc["runs"]:
        assert r["members_per_s"] > 0 and r["member_steps_per_s"] > r["members_per_s"]
        assert r["peak_rss_mb"] > 10
    assert doc["scipy"]["members_per_s"] > 0
    assert doc["speedup_vs_scipy"] == pytest.approx(
        doc["runs"][-1]["members_per_s"] / doc["scipy"]["members_per_s"])


def test_python_dash_m_help():
    out = subprocess.run([sys.executable, "-m", "vfensemble", "--help"], capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0 and "simulate" in out.stdout and "bench" in out.stdout


def test_cuda_only_when_available(tmp_path):
    """--arch cuda is probed in a child process: without a GPU it is refused in one line
    (Taichi would otherwise fall back to the CPU silently)."""
    import subprocess

    out = tmp_path / "cu"
    proc = subprocess.run([sys.executable, "-m", "vfensemble", "simulate", "--arch", "cuda",
                           "--duration", "10", "--out", str(out)], capture_output=True,
                          text=True, timeout=300)
    if proc.returncode == 0:  # a machine with CUDA
        assert (out / "signals.csv").exists()
    else:
        assert proc.returncode == 2, proc.stderr
        assert "no usable CUDA device" in proc.stderr and not out.exists()


def test_float32_kernels_follow_float64_on_a_periodic_set(h1_run, tmp_path):
    """`--precision f32` (its own process: Taichi's float type is one per process) runs the
    f32 kernels, with twice the lanes, and H1's edges stay within 1e-4 cm of f64's over 60 ms
    (amplitude about 0.1 cm; f32 resolves about 1e-7 cm per step)."""
    out = tmp_path / "H1_f32"
    run = subprocess.run([sys.executable, "-m", "vfensemble", "simulate", "--subject", "H1",
                          "--duration", "60", "--precision", "f32", "--out", str(out)],
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    f64 = pd.read_csv(h1_run[0] / "signals.csv").to_numpy()
    f32 = pd.read_csv(out / "signals.csv").to_numpy()
    diff = np.abs(f32[:, 1:] - f64[:, 1:]).max()
    assert 0 < diff < 1e-4, diff  # not the f64 kernels (0), and close to them


def test_precision_is_one_choice_per_process():
    from vfensemble.kernels import backend

    backend.init("cpu")
    with pytest.raises(RuntimeError, match="precision=f64; cannot switch"):
        backend.init("cpu", precision="f32")
    with pytest.raises(ValueError, match="precision: expected one of f64, f32, got 'f16'"):
        backend.init("cpu", precision="f16")
