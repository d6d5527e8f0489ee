"""`vfensemble analyze` and the waveform reader's validation."""

import json
from pathlib import Path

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
    (lambda df: df.assign(**{c: 0.25 for c in channel_names(3)}),
     "column left_ventral, rows 1-560: constant"),
    (lambda df: df.iloc[:6], "column time_ms, row 6: only 6 rows (need at least 8)"),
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


def test_one_immobile_edge_is_analyzed_without_it(tmp_path):
    """A real clip's edge may not move (clip109's left dorsal edge): that channel and its
    segment are null with the reason, the others are analyzed."""
    p = write_csv(tmp_path, base_frame().assign(left_dorsal=0.25))
    r = CliRunner().invoke(app, ["analyze", str(p), "--out", str(tmp_path / "o")], env=ENV)
    assert r.exit_code == 0, r.output
    feats = json.loads((tmp_path / "o" / "features.json").read_text())
    assert all(v is None for v in feats["channels"]["left_dorsal"].values())
    assert feats["segments"]["dorsal"]["asi"] is None
    assert "constant" in feats["unavailable"]["left_dorsal"]
    assert feats["channels"]["right_medial"]["f0_hz"] == pytest.approx(191.5, abs=0.1)
    assert feats["segments"]["ventral"]["asi"] == pytest.approx(0.8, abs=1e-6)


def test_errors_name_the_csv_not_the_sidecar_source(signals, tmp_path):
    """Issue 12/14: the message names the file passed and the option, never `source`."""
    csv = signals / "signals.csv"
    side = json.loads((signals / "signals.json").read_text())
    side["source"] = "datasets/bagls/clip0.mp4"
    (signals / "signals.json").write_text(json.dumps(side))
    # A value no file could make valid is refused while the options are parsed, naming the
    # option and the value; one that this file cannot satisfy names the file and the option.
    for opt, names_file in ((["--window-ms", "nan"], False), (["--window-ms", "1000"], True),
                            (["--fft-points", "100000000"], False)):
        r = CliRunner().invoke(app, ["analyze", str(csv), *opt, "--out", str(tmp_path / "o")],
                               env=ENV)
        assert r.exit_code == 2, r.output
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and opt[0] in lines[0] and opt[1] in lines[0].lower(), lines
        assert (str(csv) in lines[0]) == names_file, lines
        assert "clip0.mp4" not in lines[0]
    assert not (tmp_path / "o" / "features.json").exists()


def short_clip(n=30, fs=4000.0, f=280.0, noise=0.0, seed=0):
    t = np.arange(n) / fs
    th = 2 * np.pi * f * t + 1.0
    e = 10.0 * np.maximum(0.0, np.sin(th) - 0.2)
    rng = np.random.default_rng(seed)
    data = np.stack([-0.8 * e] * 3 + [e] * 3, axis=1) + noise * rng.standard_normal((n, 6))
    return Waveform(time_ms=t * 1e3, data=data, channels=channel_names(3), fs_hz=fs,
                    units="px", source="a video.mp4")


def test_short_clip_uses_the_short_clip_f0_and_marks_fft_features_unavailable(tmp_path):
    """30 samples at 4000 Hz of 280 Hz: 2.1 cycles (a BAGLS clip)."""
    write_waveform(short_clip(), tmp_path, "clip")
    r = CliRunner().invoke(app, ["analyze", str(tmp_path / "clip.csv"), "--out",
                                 str(tmp_path / "o")], env=ENV)
    assert r.exit_code == 0, r.output
    assert [ln for ln in r.stdout.splitlines() if ln.startswith("short clip")]
    feats = json.loads((tmp_path / "o" / "features.json").read_text())
    assert feats["short_clip"] and "short-clip" in feats["f0_method"]
    assert feats["f0_hz"] == pytest.approx(280.0, rel=0.02)
    assert 0 < feats["f0_uncertainty_hz"] < 10
    ch = feats["channels"]["right_medial"]
    assert ch["f0_hz"] == pytest.approx(280.0, rel=0.02) and ch["amplitude_px"] is None
    for key in ("amplitude_px", "phase_rad", "phase_lr_deg", "regime"):
        assert feats["unavailable"][key]
    assert feats["regime"] is None and feats["period"] is None
    assert feats["cycles"] == 1  # two closures inside the clip: one complete cycle
    seg = feats["segments"]["medial"]
    assert seg["asi"] == pytest.approx(0.8, abs=1e-6) and 0 < seg["open_quotient"] < 1
    assert seg["phase_lr_deg"] is None
    assert {"/signals/medial", "/features"} <= set(read_recording(tmp_path / "o" /
                                                                  "analysis.rrd"))


@pytest.fixture(scope="module")
def bagls_waveforms(tmp_path_factory):
    """extract -> waveforms.csv of the five shipped real clips (30 frames each)."""
    bagls = Path(__file__).resolve().parents[1] / "datasets" / "bagls"
    base = tmp_path_factory.mktemp("bagls")
    out = {}
    for clip in ("clip0", "clip40", "clip57", "clip109", "clip359"):
        r = CliRunner().invoke(app, ["extract", str(bagls / f"{clip}.mp4"),
                                     "--out", str(base / clip)], env=ENV)
        assert r.exit_code == 0, r.output
        out[clip] = base / clip / "waveforms.csv"
    return out


def test_real_clips_extract_then_analyze(bagls_waveforms, tmp_path):
    """The real chain on the five shipped clips: every analyze runs, says it is a short clip,
    gives the short-clip f0 (the clips' medial f0 is 200-400 Hz) and no FFT amplitude, and
    names the CSV (not the video) in what it prints."""
    for clip, csv in bagls_waveforms.items():
        r = CliRunner().invoke(app, ["analyze", str(csv), "--out", str(tmp_path / clip)],
                               env=ENV)
        assert r.exit_code == 0, (clip, r.output)
        assert r.stdout.startswith(str(csv)) and "short clip (30 samples" in r.stdout
        feats = json.loads((tmp_path / clip / "features.json").read_text())
        assert feats["short_clip"] and feats["regime"] is None
        assert 150 < feats["f0_hz"] < 450 and feats["f0_uncertainty_hz"] > 0
        assert all(ch["amplitude_px"] is None for ch in feats["channels"].values())
        assert feats["unavailable"]["regime"] and feats["unavailable"]["amplitude_px"]
        assert feats["file"] == str(csv)
        if feats["cycles"] == 0:
            assert feats["unavailable"]["cycle_metrics"]
        else:
            assert 0 < feats["segments"]["medial"]["open_quotient"] <= 1
    r = CliRunner().invoke(app, ["analyze", str(bagls_waveforms["clip0"]), "--window-ms",
                                 "100", "--out", str(tmp_path / "x")], env=ENV)
    assert r.exit_code == 2 and str(bagls_waveforms["clip0"]) in r.stderr
    assert "clip0.mp4" not in r.stderr


def _analyse(tmp_path, wf):
    write_waveform(wf, tmp_path, "clip")
    r = CliRunner().invoke(app, ["analyze", str(tmp_path / "clip.csv"), "--out",
                                 str(tmp_path / "o")], env=ENV)
    assert r.exit_code == 0, r.output
    return r, json.loads((tmp_path / "o" / "features.json").read_text())


def test_too_few_rows_for_a_cycle_give_f0_unavailable_not_a_refusal(tmp_path):
    """9 samples at 2000 Hz of a 191.5 Hz waveform (0.86 cycles): analysed, not refused.
    The fit of so short a clip lands near one cycle (255 Hz: 1.15): f0 is then given with
    the flag that fewer than 1.25 cycles may bias it; 12 samples of 60 Hz (0.36 cycles at
    2000 Hz) give none, with the bound the clip sets."""
    r, feats = _analyse(tmp_path, make_wave(n=9))
    assert any(f.startswith("f0: the clip holds 1.1") and "fewer than 1.25" in f
               for f in feats["flags"]), feats["flags"]
    t = np.arange(12) / FS
    e = 0.05 * np.maximum(0.0, np.sin(2 * np.pi * 60.0 * t + 0.3))
    wf = Waveform(time_ms=t * 1e3, data=np.stack([-e] * 3 + [e] * 3, axis=1),
                  channels=channel_names(3), fs_hz=FS, source="synthetic")
    r, feats = _analyse(tmp_path / "b", wf)
    assert feats["f0_hz"] is None
    reason = feats["unavailable"]["f0_hz"]
    assert "less than one cycle" in reason and "below about 166.7 Hz" in reason
    assert "f0 unavailable" in r.stdout


def test_one_channel_without_enough_cycles_is_unavailable_not_the_clip(tmp_path):
    """One edge moving at 60 Hz (0.45 cycles in 7.5 ms) while the others give 280 Hz: that
    channel's f0 is null with its reason, the clip and the other channels are analysed."""
    wf = short_clip()
    slow = 3.0 * np.sin(2 * np.pi * 60.0 * wf.time_ms * 1e-3)
    wf.data[:, 3] = 0.6 * wf.data[:, 4] + slow  # right_ventral
    r, feats = _analyse(tmp_path, wf)
    assert feats["f0_hz"] == pytest.approx(280.0, rel=0.03)
    assert feats["channels"]["right_medial"]["f0_hz"] == pytest.approx(280.0, rel=0.02)
    rv = feats["channels"]["right_ventral"]
    status = feats["agreement"]["channels"]["right_ventral"]["status"]
    assert rv["f0_hz"] is None and status in ("disagrees", "half", "too short")
    assert feats["unavailable"]["right_ventral.f0_hz"]


def test_a_channel_at_double_the_gap_f0_is_flagged(tmp_path):
    """A dorsal edge at 560 Hz in a 280 Hz clip: flagged as double, its f0 null in the
    table; a left/right medial pair 8 % apart is flagged as such."""
    wf = short_clip()
    t = wf.time_ms * 1e-3
    wf.data[:, 5] = 2.0 * np.maximum(0.0, np.sin(2 * np.pi * 560.0 * t)) + 0.5  # right_dorsal
    r, feats = _analyse(tmp_path, wf)
    agreement = feats["agreement"]
    assert agreement["channels"]["right_dorsal"]["status"] == "double"
    assert feats["channels"]["right_dorsal"]["f0_hz"] is None
    assert any(f.startswith("right_dorsal: f0 ") and "double the glottal gap's" in f
               for f in feats["flags"])
    assert "flag: right_dorsal" in r.stdout
    assert agreement["medial_left_right"]["agrees"]

    wf = short_clip()
    th = 2 * np.pi * 280.0 * 1.08 * t + 1.0
    wf.data[:, 1] = -8.0 * np.maximum(0.0, np.sin(th) - 0.2)  # left_medial 8 % faster
    r, feats = _analyse(tmp_path / "b", wf)
    medial = feats["agreement"]["medial_left_right"]
    if medial is not None:  # both still within 5 % of the gap: the pair is flagged
        assert not medial["agrees"] and any(f.startswith("medial: ") for f in feats["flags"])
    else:  # one of them is 5 % off the gap itself: flagged on its own
        assert any(f.startswith(("left_medial", "right_medial")) for f in feats["flags"])


def test_a_clip_the_fft_resolves_still_checks_its_channels(tmp_path):
    """30 samples at 4000 Hz of 450 Hz (3.4 cycles: the FFT path, as the dev clip clip277 at
    423 Hz takes): too few cycles for a regime (unavailable, not the 'damped' or 'diverged'
    that thirds of one cycle each, or pixel magnitudes, would give), and a dorsal edge at
    twice the gap's f0 is flagged and null in the table, as on a short clip."""
    wf = short_clip(f=450.0)
    t = wf.time_ms * 1e-3
    wf.data[:, 5] = 40.0 + 2.0 * np.sin(2 * np.pi * 900.0 * t)  # right_dorsal, px far off 0
    r, feats = _analyse(tmp_path, wf)
    assert not feats["short_clip"] and feats["f0_method"].startswith("interpolated FFT")
    assert feats["regime"] is None and "4 complete cycles" in feats["unavailable"]["regime"]
    agreement = feats["agreement"]
    assert agreement["reference"].startswith("interpolated FFT")
    assert agreement["reference_hz"] == pytest.approx(450.0, rel=0.03)
    assert agreement["channels"]["right_dorsal"]["status"] == "double"
    assert feats["channels"]["right_dorsal"]["f0_hz"] is None
    assert feats["channels"]["right_medial"]["f0_hz"] == pytest.approx(450.0, rel=0.03)
    assert "flag: right_dorsal" in r.stdout and agreement["medial_left_right"]["agrees"]
