"""Reading videos, image folders and arrays, the capture rate, masks, and the classical
segmentation on synthetic frames."""

import json

import cv2
import numpy as np
import pytest

from vfensemble.errors import VideoError
from vfensemble.hsv import capture_rate, extract, read_frames, read_masks, segment_glottis

T, H, W = 24, 96, 80
TISSUE, GLOTTIS = 170.0, 25.0


def oscillating_glottis(n=T, f0_hz=250.0, fs_hz=4000.0, closed_fraction=0.3):
    """Masks of an elliptic glottis opening and closing at f0, and grey frames showing it.

    The glottis is closed for `closed_fraction` of each cycle. The frames have a tissue
    texture (so that variance alone does not find the glottis) and a blurred edge.
    """
    t = np.arange(n) / fs_hz
    s0 = -np.cos(np.pi * closed_fraction)  # sin(2 pi f t) < s0 for that fraction of a cycle
    opening = np.clip((np.sin(2 * np.pi * f0_hz * t) - s0) / (1 - s0), 0, 1)
    yy, xx = np.mgrid[0:H, 0:W]
    cy, cx, half_length = 48.0, 40.0, 32.0
    masks = np.stack([(a > 0) & (((yy - cy) / half_length) ** 2
                                 + ((xx - cx) / max(a * 9.0, 1e-6)) ** 2 <= 1) for a in opening])
    rng = np.random.default_rng(4)
    texture = cv2.GaussianBlur(rng.normal(0, 12, (H, W)).astype(np.float32), (0, 0), 3)
    frames = np.where(masks, GLOTTIS, TISSUE + texture[None]).astype(np.float32)
    frames = np.stack([cv2.GaussianBlur(f, (0, 0), 0.8) for f in frames])
    frames += rng.normal(0, 2.0, frames.shape).astype(np.float32)
    return masks, np.clip(frames, 0, 255), opening


def test_segmentation_finds_a_synthetic_glottis_and_empty_closed_frames():
    truth, frames, opening = oscillating_glottis()
    auto = segment_glottis(frames)
    open_frames = truth.sum(axis=(1, 2)) > 30
    dice = [2 * (a & t).sum() / (a.sum() + t.sum())
            for a, t in zip(auto[open_frames], truth[open_frames], strict=True)]
    assert np.mean(dice) > 0.9, np.round(dice, 3)
    closed = opening == 0
    assert closed.sum() >= 3
    assert auto[closed].sum() == 0  # closure is an empty mask, not a failure


def test_segmentation_of_a_clip_without_change_is_empty():
    frames = np.full((5, 32, 32), 100.0, dtype=np.float32)
    assert not segment_glottis(frames).any()


def test_npy_folder_and_colour_video_read_the_same_frames(tmp_path):
    _, frames, _ = oscillating_glottis(n=6)
    grey = np.round(frames).astype(np.uint8)
    np.save(tmp_path / "clip.npy", grey)
    np.testing.assert_array_equal(read_frames(tmp_path / "clip.npy"), grey)
    folder = tmp_path / "frames"
    folder.mkdir()
    for k, f in enumerate(grey):
        cv2.imwrite(str(folder / f"f{k:03d}.png"), f)
    np.testing.assert_array_equal(read_frames(folder), grey)
    colour = np.repeat(grey[..., None], 3, axis=-1)
    colour[..., 0] = 0  # a colour video: blue channel off, so luma is not any one channel
    writer = cv2.VideoWriter(str(tmp_path / "clip.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 25,
                             (W, H), True)
    for f in colour:
        writer.write(f)
    writer.release()
    decoded = read_frames(tmp_path / "clip.avi")
    assert decoded.shape == grey.shape
    expected = 0.587 * grey + 0.299 * grey  # BT.601 luma of (B=0, G=R=grey)
    assert np.abs(decoded - expected).mean() < 6.0  # MJPG is lossy


def test_capture_rate_from_meta_or_fps_never_from_the_container(tmp_path):
    video = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (W, H), False)
    for _ in range(3):
        writer.write(np.zeros((H, W), np.uint8))
    writer.release()
    with pytest.raises(VideoError, match="capture rate unknown.*10 fps.*--fps"):
        capture_rate(video)
    assert capture_rate(video, 2000.0) == (2000.0, "--fps")
    (tmp_path / "clip.meta").write_text(json.dumps({"Sampling rate (Hz)": 4000}))
    assert capture_rate(video)[0] == 4000.0
    assert capture_rate(video, 3000.0)[0] == 3000.0  # --fps wins over the .meta file
    (tmp_path / "clip.meta").write_text(json.dumps({"Camera": "x"}))
    with pytest.raises(VideoError, match="Sampling rate"):
        capture_rate(video)
    with pytest.raises(VideoError, match="positive"):
        capture_rate(video, -5.0)


def test_bad_inputs_raise_video_error(tmp_path):
    with pytest.raises(VideoError, match="no such file"):
        read_frames(tmp_path / "missing.mp4")
    (tmp_path / "junk.mp4").write_bytes(np.random.default_rng(0).bytes(4000))
    with pytest.raises(VideoError, match="cannot decode"):
        read_frames(tmp_path / "junk.mp4")
    np.save(tmp_path / "empty.npy", np.zeros((0, 8, 8), np.uint8))
    with pytest.raises(VideoError, match="zero frames"):
        read_frames(tmp_path / "empty.npy")
    (tmp_path / "nothing").mkdir()
    with pytest.raises(VideoError, match="zero frames"):
        read_frames(tmp_path / "nothing")
    np.save(tmp_path / "flat.npy", np.zeros((8, 8), np.uint8))
    with pytest.raises(VideoError, match="expected"):
        read_frames(tmp_path / "flat.npy")


def test_masks_threshold_and_must_match_the_video(tmp_path):
    truth, _, _ = oscillating_glottis(n=5)
    np.save(tmp_path / "m.npy", (truth * 200).astype(np.uint8))
    np.testing.assert_array_equal(read_masks(tmp_path / "m.npy", truth.shape), truth)
    np.save(tmp_path / "b.npy", truth)
    np.testing.assert_array_equal(read_masks(tmp_path / "b.npy", truth.shape), truth)
    with pytest.raises(VideoError, match="mask is 5 frames of 96x80 px, the video is 5 frames "
                                         "of 96x81 px"):
        read_masks(tmp_path / "m.npy", (5, 96, 81))
    with pytest.raises(VideoError, match="the video is 6 frames"):
        read_masks(tmp_path / "m.npy", (6, 96, 80))


def test_extract_calibration_and_probe_positions(tmp_path):
    truth, frames, _ = oscillating_glottis()
    np.save(tmp_path / "v.npy", frames)
    np.save(tmp_path / "m.npy", truth)
    px = extract(tmp_path / "v.npy", tmp_path / "m.npy", fps=4000.0, anterior="top")
    assert px.waveform.units == "px" and px.meta["calibration"]["cm_per_px"] is None
    cm = extract(tmp_path / "v.npy", tmp_path / "m.npy", fps=4000.0, anterior="top",
                 cm_per_px=0.01)
    np.testing.assert_allclose(cm.waveform.data, 0.01 * px.waveform.data)
    np.testing.assert_allclose(cm.area, 1e-4 * px.area)
    assert cm.waveform.units == "cm" and cm.area_units == "cm^2"
    length = extract(tmp_path / "v.npy", tmp_path / "m.npy", fps=4000.0, anterior="top",
                     glottal_length_cm=1.6)
    scale = 1.6 / px.axes[0].length_px
    np.testing.assert_allclose(length.waveform.data, scale * px.waveform.data)
    # the widest frame: the ellipse's half-width is 9 px at its middle (mask edges drawn by
    # pixel centres, so within half a pixel)
    k = int(np.argmax(px.area))
    assert abs(px.waveform.channel("right_medial")[k] - 9.0) < 0.75
    assert abs(px.waveform.channel("left_medial")[k] + 9.0) < 0.75
    more = extract(tmp_path / "v.npy", tmp_path / "m.npy", fps=4000.0, anterior="top",
                   fractions=(0.1, 0.5, 0.9, 0.95))
    assert more.waveform.channels[:4] == ["left_seg1", "left_seg2", "left_seg3", "left_seg4"]
    assert more.meta["probe_fractions"] == [0.1, 0.5, 0.9, 0.95]
    np.testing.assert_allclose(more.waveform.channel("left_seg2"),
                               px.waveform.channel("left_medial"))
    with pytest.raises(VideoError, match="not both"):
        extract(tmp_path / "v.npy", fps=4000.0, cm_per_px=0.01, glottal_length_cm=1.6)
