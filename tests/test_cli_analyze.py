"""`vfensemble analyze` and the waveform reader's validation (issue 3 section 5)."""

import json

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from vfensemble.cli import app
from vfensemble.recording import read_recording, read_scalars
from vfensemble.waveform import Waveform, channel_names, write_waveform

FS = 2000.0
ENV = {"COLUMNS": "120"}


def make_wave(n=560, f=191.5):
    t = np.arange(n) / FS
    th = 2 * np.pi * f * t
    e = 0.05 * np.maximum(0.0, np.sin(th) - 0.3) + 0.002 * np.sin(2 * th)
    data = np.stack([-0.8 * e] * 3 + [e] * 3, axis=1)
    return Waveform(time_ms=t * 1e3, data=data, channels=channel_names(3), fs_hz=FS,
                    source="synthetic")


@pytest.fixture()
def signals(tmp_path):
    write_waveform(make_wave(), tmp_path, "signals")
    return tmp_path


def test_analyze_writes_features_and_recording(signals, tmp_path):
    out = tmp_path / "out"
    r = CliRunner().invoke(app, ["analyze", str(signals / "signals.csv"), "--fft-points",
                                 "512", "--out", str(out)], env=ENV)
    assert r.exit_code == 0, r.output
    assert "left_medial" in r.stdout and "periodic" in r.stdout
    feats = json.loads((out / "features.json").read_text())
    ch = feats["channels"]["right_medial"]
    assert set(ch) >= {"f0_hz", "f0_uncertainty_hz", "amplitude_cm", "phase_rad", "h_cm"}
    assert ch["f0_hz"] == pytest.approx(191.5, abs=0.1)
    seg = feats["segments"]["ventral"]
    assert set(seg) >= {"phase_lr_deg", "open_quotient", "closed_quotient", "asi", "pai"}
    assert seg["asi"] == pytest.approx(0.8, abs=1e-6)
    assert feats["regime"] == "periodic" and feats["lr_ratio"] == "1:1"
    assert feats["window"]["samples"] == 512
    table = pd.read_csv(out / "features.csv")
    assert list(table["channel"]) == channel_names(3)
    entities = read_recording(out / "analysis.rrd")
    assert {"/signals/medial", "/features", "/spectra/left_medial/peak"} <= set(entities)
    _, values = read_scalars(out / "analysis.rrd", "signals/medial")
    assert values.shape == (512, 2)


def test_parquet_and_hann(signals, tmp_path):
    r = CliRunner().invoke(app, ["analyze", str(signals / "signals.parquet"), "--window",
                                 "hann", "--window-ms", "200", "--out", str(tmp_path / "o")],
                           env=ENV)
    assert r.exit_code == 0, r.output
    feats = json.loads((tmp_path / "o" / "features.json").read_text())
    assert feats["window"]["window"] == "hann" and feats["window"]["samples"] == 400


def write_csv(tmp_path, df, name="bad.csv"):
    p = tmp_path / name
    df.to_csv(p, index=False)
    return p


def base_frame():
    return make_wave().to_frame()


@pytest.mark.parametrize("mutate, expect", [
    (lambda df: df.drop(columns=["right_dorsal"]), "column right_dorsal, row header: missing"),
    (lambda df: df.assign(extra=1.0), "column extra, row header: unknown"),
    (lambda df: df.drop(columns=["time_ms"]), "missing column 'time_ms'"),
    (lambda df: df.assign(left_medial=df.left_medial.where(df.index != 7, np.nan)),
     "column left_medial, row 8: NaN"),
    (lambda df: df.assign(right_ventral=df.right_ventral.where(df.index != 3, np.inf)),
     "column right_ventral, row 4: infinite"),
    (lambda df: df.assign(time_ms=df.time_ms.where(df.index != 10, 0.0)),
     "column time_ms, row 11: time not increasing"),
    (lambda df: df.assign(time_ms=df.time_ms + 0.1 * (df.index >= 20)),
     "column time_ms, row 21: uneven time step"),
    (lambda df: df.assign(left_dorsal=0.25), "column left_dorsal, rows 1-560: constant"),
    (lambda df: df.iloc[:15], "fewer than 2 cycles"),
])
def test_invalid_waveforms_exit_2(tmp_path, mutate, expect):
    p = write_csv(tmp_path, mutate(base_frame()))
    r = CliRunner().invoke(app, ["analyze", str(p), "--out", str(tmp_path / "o")], env=ENV)
    assert r.exit_code == 2, r.output
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and str(p) in lines[0] and expect in lines[0], lines
    assert not (tmp_path / "o" / "features.json").exists()


def test_sidecar_disagreeing_and_missing_file(signals, tmp_path):
    (signals / "signals.json").write_text(json.dumps({"fs_hz": 4000.0, "units": "cm"}))
    r = CliRunner().invoke(app, ["analyze", str(signals / "signals.csv")], env=ENV)
    assert r.exit_code == 2 and "fs_hz = 4000" in r.stderr
    r = CliRunner().invoke(app, ["analyze", str(tmp_path / "nope.csv")], env=ENV)
    assert r.exit_code == 2 and "no such file" in r.stderr


def test_pixel_units_named_in_keys(tmp_path):
    wf = make_wave()
    wf.units = "px"
    write_waveform(wf, tmp_path, "clip")
    r = CliRunner().invoke(app, ["analyze", str(tmp_path / "clip.csv"), "--out",
                                 str(tmp_path / "o")], env=ENV)
    assert r.exit_code == 0, r.output
    ch = json.loads((tmp_path / "o" / "features.json").read_text())["channels"]["left_ventral"]
    assert "amplitude_px" in ch and "h_px" in ch
