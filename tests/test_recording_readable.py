"""Recordings are readable in the viewer's dark theme. tuning.rrd, read back: the
experiment's and the model's traces carry visible colours (no series is black), every
region panel has its frame with ticks and axis names, and each profile has its threshold
line with a label that states its value. analysis.rrd: the cycle starts are light and the
spectra have a frame with frequency and amplitude ticks."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from vfensemble.recording._core import read_recording
from vfensemble.recording.tuning import EXP_RGB, MODEL_RGB, region_frames, write_tuning

CHANNELS = [f"{side}_{seg}" for side in ("left", "right") for seg in ("ventral", "medial",
                                                                        "dorsal")]


def rgb(packed: int) -> tuple[int, int, int]:
    """Rerun stores a colour as one 0xRRGGBBAA integer."""
    return (packed >> 24) & 255, (packed >> 16) & 255, (packed >> 8) & 255


def luminance(c: tuple[int, int, int]) -> float:
    return 0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2]


@pytest.fixture(scope="module")
def rrd(tmp_path_factory):
    """A tuning recording with a region: the fields of `Region` the recording reads."""
    rng = np.random.default_rng(0)
    n = 40
    ql = 1.0 + 0.4 * rng.random(n)
    qa = 1.0 + rng.random(n)
    dchi = 600.0 * rng.random(n)
    dchi[0] = 0.0
    kinds = np.array(["optimum"] + ["Q_lr"] * 10 + ["Q_ap"] * 10 + ["envelope"] * 19)
    region = SimpleNamespace(
        points={"profile": kinds, "Q_lr": ql, "Q_ap": qa, "delta_chi2": dchi,
                "inside": dchi <= 20.0, "reached": np.ones(n, dtype=bool)},
        threshold_1d=3.841458820694124, shortfall_chi2=11.1, level=0.95,
        parsimonious_q={"Q_lr": 1.05, "Q_ap": 1.1})
    t = np.arange(200) / 2000.0
    exp = 0.05 * np.sin(2 * np.pi * 160.0 * t)[:, None] * np.ones(6)
    path = tmp_path_factory.mktemp("rec") / "tuning.rrd"
    write_tuning(path, history=[{"call": 1, "best_objective": 3.0},
                                {"call": 2, "best_objective": 2.0}],
                 exp=exp, model=0.9 * exp, fs_hz=2000.0, channels=CHANNELS,
                 trajectory=[{"values": np.ones(9)}, {"values": np.linspace(0.9, 1.1, 9)}],
                 columns=[f"p{i}" for i in range(9)], report_md="# report", region=region)
    return read_recording(path), region


def _column(batches, name):
    return [v for b in batches if name in b.schema.names for v in b.column(name).to_pylist()]


def test_traces_are_coloured_for_the_dark_theme(rrd):
    entities, _ = rrd
    for c in CHANNELS:
        for root in ("traces", "spectra"):
            colors = [rgb(v) for row in _column(entities[f"/{root}/{c}"], "SeriesLines:colors")
                      for v in row]
            assert colors == [EXP_RGB, MODEL_RGB], (root, c, colors)
    # Every series of the recording, the parameters' nine included, is visible on dark grey.
    for entity, batches in entities.items():
        for row in _column(batches, "SeriesLines:colors"):
            assert all(luminance(rgb(v)) > 60 for v in row), entity


def test_every_region_panel_has_axes_and_ticks(rrd):
    entities, _ = rrd
    for panel, (x_name, y_name) in {"plane": ("Q_lr", "Q_ap"), "profile_Q_lr": ("Q_lr", "Δχ²"),
                                    "profile_Q_ap": ("Q_ap", "Δχ²")}.items():
        root = f"/region/{panel}"
        assert "ViewCoordinates:xyz" in entities[root][0].schema.names
        assert {f"{root}/frame/border", f"{root}/frame/tick_marks", f"{root}/frame/grid"} <= set(
            entities)
        ticks = [t for row in _column(entities[f"{root}/frame/ticks"], "Points3D:labels")
                 for t in row]
        assert f"{x_name} →" in ticks and f"↑ {y_name}" in ticks, ticks
        numbers = [t for t in ticks if t.replace(".", "", 1).isdigit()]
        assert len(numbers) >= 4, ticks  # at least two ticks on each axis
    assert "/region/plane/grid" in entities and "/region/plane/fits" in entities
    fits = [t for row in _column(entities["/region/plane/fits"], "Points3D:labels") for t in row]
    assert fits == ["best fit", "point reported"]


def test_the_threshold_is_drawn_and_labelled(rrd):
    entities, region = rrd
    thr = region.threshold_1d + region.shortfall_chi2
    for axis in ("Q_lr", "Q_ap"):
        root = f"/region/profile_{axis}"
        assert f"{root}/profile" in entities
        strips = _column(entities[f"{root}/threshold"], "LineStrips3D:strips")
        assert len(strips) == 1
        # Drawn at Δχ² = threshold across the panel, in the panel's own coordinates.
        frame = region_frames(region)[axis]
        want = frame.scene(list(frame.x_range), [thr, thr], layer=1)
        np.testing.assert_allclose(np.asarray(strips[0][0])[:, :2], want[:, :2], atol=1e-6)
        label = [t for row in _column(entities[f"{root}/threshold/label"], "Points3D:labels")
                 for t in row]
        assert label == [f"threshold {thr:.4g}"]
        line = _column(entities[f"{root}/threshold"], "LineStrips3D:labels")[0][0]
        assert "3.84" in line and "shortfall 11.1" in line


def test_analysis_recording_is_readable(tmp_path):
    from vfensemble import analyze, nominal, simulate
    from vfensemble.recording.analysis import write_analysis

    wf = simulate(nominal(aero="segment"), duration_ms=100, progress=False).waveform(0)
    features = analyze(wf)
    path = write_analysis(tmp_path / "analysis.rrd", wf, features, ["channel"], [["x"]])
    entities = read_recording(path)
    for seg in ("ventral", "medial", "dorsal"):
        for row in _column(entities[f"/signals/{seg}/cycles"], "SeriesPoints:colors"):
            assert all(luminance(rgb(v)) > 200 for v in row)
    ticks = [t for row in _column(entities["/spectra/frame/ticks"], "Points3D:labels")
             for t in row]
    assert "Hz →" in ticks and "↑ amplitude (cm)" in ticks, ticks
    assert "/spectra/left_medial/peak" in entities
