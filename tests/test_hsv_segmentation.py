"""The default glottis segmenter on shipped BAGLS frames with expert masks
(datasets/bagls_subset/README.md: four recordings the network was not trained on): Dice above
a floor measured with margin, closed frames predicted empty, determinism."""

from pathlib import Path

import cv2
import numpy as np
import pytest

from vfensemble.hsv.devset import HOLDOUT_IDS, dice_scores, read_recording_folder, recording_folders
from vfensemble.hsv.extract import DEFAULT_SEGMENTER
from vfensemble.hsv.network import (
    BATCH,
    CROP_GAIN,
    CROP_MARGIN_PX,
    INPUT_HW,
    MIN_CROP_PX,
    clip_crop,
    crop_affine,
    frame_logits,
    load_network,
    locate,
    preprocess,
    run_network,
    segment_glottis_network,
    warp_to_input,
)

# Beside the package, in the repository's datasets/ (frames with their licence note).
SUBSET = Path(__file__).resolve().parent.parent / "datasets" / "bagls_subset"
# Measured on the subset (benchmarks/results/segmentation.json has the whole split): mean
# Dice 0.755, worst recording 0.610 (recording 55), closed frames predicted empty 6 of 8.
# These floors guard against regressions with a margin; the goal is 0.85.
MIN_MEAN_DICE = 0.70
MIN_RECORDING_DICE = 0.5
MIN_CLOSED_EMPTY = 0.7


@pytest.fixture(scope="module")
def recordings():
    return [read_recording_folder(f) for f in recording_folders(SUBSET)]


@pytest.fixture(scope="module")
def predicted(recordings):
    return [segment_glottis_network(r.frames) for r in recordings]


def test_the_subset_is_held_out_and_has_closed_frames(recordings):
    assert DEFAULT_SEGMENTER == "network"
    assert {r.video_id for r in recordings} <= set(HOLDOUT_IDS)
    assert sum(int((~r.masks.any(axis=(1, 2))).sum()) for r in recordings) >= 6
    assert len({r.camera for r in recordings}) == 4


def test_dice_on_open_frames_stays_above_the_measured_floor(recordings, predicted):
    per_recording, frames = [], []
    for rec, pred in zip(recordings, predicted, strict=True):
        dice, _ = dice_scores(pred, rec.masks)
        per_recording.append(dice.mean())
        frames.append(dice)
    assert np.concatenate(frames).mean() >= MIN_MEAN_DICE, np.round(per_recording, 3)
    assert min(per_recording) >= MIN_RECORDING_DICE, np.round(per_recording, 3)


def test_closed_frames_are_predicted_empty(recordings, predicted):
    closed = np.concatenate([dice_scores(p, r.masks)[1]
                             for r, p in zip(recordings, predicted, strict=True)])
    assert closed.mean() >= MIN_CLOSED_EMPTY, closed
    # A frame without any glottis-like structure (flat tissue with noise) is empty too.
    flat = 120 + np.random.default_rng(0).normal(0, 3, (2, 256, 256))
    assert not segment_glottis_network(flat).any()


def test_deterministic_and_frame_by_frame(recordings, predicted):
    rec = recordings[0]
    again = segment_glottis_network(rec.frames)
    assert np.array_equal(again, predicted[0])
    # A frame with a candidate of its own is segmented on its own: alone or in a batch, the
    # same mask (up to pixels whose logit is within rounding of 0).
    _, at_clip = frame_logits(rec.frames, load_network())
    own = np.flatnonzero(~at_clip)[:3]
    assert own.size == 3
    single = np.stack([segment_glottis_network(rec.frames[i][None])[0] for i in own])
    assert (single != predicted[0][own]).sum() <= 1e-4 * single.size
    # The clip's order does not matter.
    order = np.random.default_rng(1).permutation(len(rec.frames))
    shuffled = segment_glottis_network(rec.frames[order])
    assert (shuffled != predicted[0][order]).sum() <= 1e-4 * shuffled.size


def test_a_frame_without_a_candidate_is_segmented_at_the_clips_crop(recordings):
    rec = recordings[3]  # recording 450, 512x128: a tall frame, squashed by the locating pass
    net = load_network()
    frames = rec.frames.copy()
    # A blank frame (an overexposed one, say) has no candidate: it takes the clip's crop (the
    # median of the others'), no glottis is found there, and it stays closed.
    frames[0] = 120.0
    logits, at_clip = frame_logits(frames, net)
    crops = [locate(z, frames.shape[1:]) for z in run_network(preprocess(frames), net)]
    assert at_clip[0] and crops[0] is None and logits[0] is not None
    # Its logits cover the clip's crop (clipped to the frame), and only it.
    (cx, cy), side = clip_crop(crops)
    rows, cols = np.nonzero(logits[0] != -30.0)  # outside the crop: the constant border
    h, w = frames.shape[1:]
    for found, centre, size in ((cols, cx, w), (rows, cy, h)):
        assert abs(found.min() - max(0, centre - side / 2)) <= 2
        assert abs(found.max() - min(size - 1, centre + side / 2)) <= 2
    assert not segment_glottis_network(frames)[0].any()
    # With no candidate in any frame there is no clip crop: every frame is closed.
    assert clip_crop([None, None]) is None
    flat = frame_logits(frames[:1], net)
    assert flat[0] == [None] and flat[1].tolist() == [True]


def test_a_clip_longer_than_a_batch_is_segmented_as_one(recordings, predicted):
    # Three copies of a recording (30 frames, BATCH 16: the passes run in chunks): each copy's
    # masks are the recording's (its clip crop is the same median), and the chunks join up.
    rec, pred = recordings[3], predicted[3]
    assert 3 * len(rec.frames) > BATCH
    long = segment_glottis_network(np.concatenate([rec.frames] * 3))
    assert (long != np.concatenate([pred] * 3)).sum() <= 1e-4 * long.size


def test_the_crop_maps_frame_pixels_to_input_pixels_and_back():
    # The segmenting pass warps a crop to the network's input and its logits back onto the
    # frame with one affine map: a smooth image survives the round trip inside the crop, at
    # a crop smaller than the input (magnified) and at one larger (area-averaged first).
    yy, xx = np.mgrid[0:300, 0:200].astype(np.float32)
    image = 100 + 50 * np.sin(xx / 23.0) * np.cos(yy / 31.0)
    for side in (60.0, 180.0):
        center = (90.0, 160.0)
        a = crop_affine(center, side)
        x = warp_to_input(image, a)
        assert x.shape == INPUT_HW
        back = cv2.warpAffine(x, a, (200, 300), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
        inner = (np.abs(xx - center[0]) < 0.4 * side) & (np.abs(yy - center[1]) < 0.4 * side)
        assert np.abs(back - image)[inner].max() < 2.0, side
    # The crop's centre pixel comes from the frame at the crop's centre.
    assert abs(warp_to_input(image, crop_affine((90.0, 160.0), 60.0))[64, 64]
               - image[160, 90]) < 2.0


def test_no_candidate_no_crop_and_the_crop_covers_the_candidate():
    assert locate(np.full(INPUT_HW, -5.0, dtype=np.float32), (512, 128)) is None
    z = np.full(INPUT_HW, -5.0, dtype=np.float32)
    z[60:70, 50:54] = 4.0  # a 10x4 candidate at 128x128 of a 512x128 frame: 40x4 px
    z[10:12, 10:12] = 1.0  # and a weaker one elsewhere
    center, side = locate(z, (512, 128))
    assert np.allclose(center, [52.0, 260.0])
    assert side >= 40.0 and side == max(MIN_CROP_PX, CROP_GAIN * 40.0 + CROP_MARGIN_PX)
