"""BAGLS-style frame folders with expert masks, the split used to fit and judge segmenters,
and the scoring rule.

A recording folder holds `KK.jpg` (or `.png`) frames and `KK_seg.png` expert masks (0/255) of
the same size, as in the BAGLS development split (its README). Its frames are samples of one
recording, not consecutive frames: they serve per-frame segmentation only.

Split: `HOLDOUT_IDS` are recordings kept out of every choice (training, thresholds, post-
processing); they were picked before any training as every fourth recording of the
development split ordered by (camera, video id), the KayPentax 9700 and 9710 taken as one
camera, starting with the first: every camera is in both parts (10 held out, 27 to fit).

Scoring (the development split's README): Dice per frame whose expert mask is non-empty,
averaged over frames; frames with an empty expert mask (closed glottis) are scored as the
fraction predicted empty.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import VideoError
from .masks import to_mask
from .video import read_frames

HOLDOUT_IDS = (17, 46, 55, 79, 149, 286, 340, 384, 392, 450)


@dataclass
class Recording:
    """One recording's frames (N, H, W) float32 grey, expert masks (N, H, W) bool, camera."""

    video_id: int
    camera: str
    frames: np.ndarray
    masks: np.ndarray


def read_recording_folder(folder: str | os.PathLike) -> Recording:
    """Frames, expert masks and camera of one `recording_NNN` folder (module docstring)."""
    folder = Path(folder)
    stems = sorted({p.stem for p in folder.iterdir()
                    if p.suffix in (".jpg", ".png") and not p.stem.endswith("_seg")},
                   key=lambda s: (len(s), s))
    if not stems:
        raise VideoError(f"{folder}: no frames (KK.jpg or KK.png)")
    frames, masks = [], []
    for stem in stems:
        image = folder / f"{stem}.jpg"
        if not image.exists():
            image = folder / f"{stem}.png"
        frames.append(read_frames(image)[0])
        seg = folder / f"{stem}_seg.png"
        if not seg.exists():
            raise VideoError(f"{seg}: expert mask missing")
        masks.append(to_mask(read_frames(seg)[0]))
        if masks[-1].shape != frames[-1].shape:
            raise VideoError(f"{seg}: mask {masks[-1].shape} differs from frame "
                             f"{frames[-1].shape}")
    camera = "unknown"
    meta = folder / f"{stems[0]}.meta"
    if meta.exists():
        camera = json.loads(meta.read_text()).get("Camera", camera)
    video_id = int(folder.name.rsplit("_", 1)[-1]) if folder.name[-1].isdigit() else -1
    return Recording(video_id, camera, np.stack(frames), np.stack(masks))


def recording_folders(root: str | os.PathLike) -> list[Path]:
    """The `recording_NNN` folders under `root`, by video id."""
    return sorted(Path(root).glob("recording_*"), key=lambda p: int(p.name.rsplit("_", 1)[-1]))


def dice_scores(predicted: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(Dice of each frame with a non-empty expert mask, True for each empty-truth frame
    predicted empty), for masks (N, H, W) bool."""
    predicted = np.asarray(predicted, dtype=bool)
    truth = np.asarray(truth, dtype=bool)
    open_ = truth.any(axis=(1, 2))
    p, t = predicted[open_], truth[open_]
    inter = (p & t).sum(axis=(1, 2))
    dice = 2.0 * inter / (p.sum(axis=(1, 2)) + t.sum(axis=(1, 2)))
    closed_empty = ~predicted[~open_].any(axis=(1, 2))
    return dice, closed_empty
