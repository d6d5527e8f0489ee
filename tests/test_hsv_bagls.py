"""The five shipped BAGLS clips (datasets/bagls/README.md): segmentation against the clip0
mask, and the extracted waveforms on every clip."""

from pathlib import Path

import numpy as np
import pytest

from vfensemble.analysis.f0 import short_clip_f0
from vfensemble.hsv import extract, read_frames, read_masks, segment_glottis

BAGLS = Path(__file__).resolve().parents[1] / "datasets" / "bagls"
CLIPS = ["clip0", "clip40", "clip57", "clip109", "clip359"]


@pytest.fixture(scope="module")
def clip0():
    frames = read_frames(BAGLS / "clip0.mp4")
    truth = read_masks(BAGLS / "clip0_mask.mp4", frames.shape)
    return frames, truth, segment_glottis(frames)


@pytest.fixture(scope="module", params=CLIPS)
def extraction(request):
    return request.param, extract(BAGLS / f"{request.param}.mp4")


def test_shipped_clips_decode_with_the_meta_rate():
    for name in CLIPS:
        frames = read_frames(BAGLS / f"{name}.mp4")
        assert frames.shape[0] == 30 and frames.shape[1] in (256, 512)
    mask = read_frames(BAGLS / "clip0_mask.mp4")
    assert mask.shape == (30, 512, 256)


def test_clip0_dice_against_the_shipped_mask(clip0):
    _, truth, auto = clip0
    assert truth.any(axis=(1, 2)).sum() > 20  # the mask clip really has glottis frames
    dice = [2 * (a & t).sum() / (a.sum() + t.sum())
            for a, t in zip(auto, truth, strict=True) if t.any()]
    assert np.mean(dice) >= 0.80, np.round(dice, 3)


def test_clip0_area_waveform_correlates_with_the_mask_area(clip0):
    _, truth, auto = clip0
    r = np.corrcoef(auto.sum(axis=(1, 2)), truth.sum(axis=(1, 2)))[0, 1]
    assert r >= 0.95


def test_clip0_with_the_given_mask_uses_it():
    ex = extract(BAGLS / "clip0.mp4", BAGLS / "clip0_mask.mp4")
    truth = read_masks(BAGLS / "clip0_mask.mp4", ex.frames.shape)
    assert np.array_equal(ex.masks, truth)
    assert ex.meta["segmentation"].startswith("given masks")
    np.testing.assert_array_equal(ex.area, truth.sum(axis=(1, 2)))


def test_every_clip_extracts_with_a_plausible_medial_f0(extraction):
    name, ex = extraction
    wf = ex.waveform
    assert wf.fs_hz == 4000.0 and wf.units == "px"
    assert wf.data.shape == (30, 6) and np.isfinite(wf.data).all()
    np.testing.assert_allclose(np.diff(wf.time_ms), 0.25)
    for channel in ("left_medial", "right_medial"):
        x = wf.channel(channel)
        assert np.ptp(x) > 1.0, (name, channel)  # it moves by more than a pixel
        f0, _ = short_clip_f0(x, wf.fs_hz, fmin_hz=50.0, fmax_hz=1000.0)
        assert 80.0 <= f0 <= 500.0, (name, channel, f0)


def test_every_clip_edges_move_apart_while_the_glottis_opens(extraction):
    name, ex = extraction
    wf = ex.waveform
    left, right = wf.channel("left_medial"), wf.channel("right_medial")
    assert np.all(right >= left - 1e-9)  # the right edge never crosses the left one
    opening = np.diff(ex.area) > 0.02 * ex.area.max()
    assert opening.sum() >= 5, name
    assert np.mean(np.diff(right)[opening]) > 0, name  # right fold moves to positive
    assert np.mean(np.diff(left)[opening]) < 0, name  # left fold moves to negative
    assert np.corrcoef(right - left, ex.area)[0, 1] > 0.9, name
