"""Reading given glottis masks: a mask video, a folder of PNG masks or a `.npy` array.

A mask video is lossy (BAGLS: H.264), so it is thresholded at grey level > 128
(datasets/bagls/README.md); image folders and arrays are thresholded the same way unless they
are already boolean or 0/1.
"""

from __future__ import annotations

import os

import numpy as np

from ..errors import VideoError
from .video import read_frames

MASK_THRESHOLD = 128


def to_mask(values: np.ndarray) -> np.ndarray:
    """Binary mask from grey levels: > 128, or > 0.5 for arrays whose values lie in [0, 1]."""
    values = np.asarray(values)
    if values.dtype == bool:
        return values.copy()
    if values.size and float(values.max()) <= 1.0:
        return values > 0.5
    return values > MASK_THRESHOLD


def read_masks(path: str | os.PathLike, shape: tuple[int, int, int]) -> np.ndarray:
    """Masks (frames, H, W) bool from `path`; `shape` is the video's, and must match exactly."""
    if str(path).endswith(".npy") and os.path.isfile(path):
        try:
            raw = np.load(path, allow_pickle=False)
        except (ValueError, OSError) as exc:
            raise VideoError(f"{path}: cannot read mask .npy ({exc})") from None
        if raw.ndim != 3:
            raise VideoError(f"{path}: mask array of shape {raw.shape}, expected (frames, H, W)")
        masks = to_mask(raw)
    else:
        masks = to_mask(read_frames(path))
    if masks.shape != tuple(shape):
        raise VideoError(
            f"{path}: mask is {masks.shape[0]} frames of {masks.shape[1]}x{masks.shape[2]} px, "
            f"the video is {shape[0]} frames of {shape[1]}x{shape[2]} px"
        )
    return masks
