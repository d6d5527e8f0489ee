"""Classical glottis segmentation (no network weights can be fetched here).

The glottis is the dark region that changes: it is dark when open and covered by bright fold
tissue when closed. Steps, on the whole clip at once:

1. Remove specular highlights with a grey opening (they flicker and would look like motion).
2. Region of interest: the "darkening" map, per pixel the temporal median minus the temporal
   minimum (how much darker than usual a pixel gets), smoothed; its strongest connected
   region, dilated.
3. One threshold for the clip, halfway between the glottis' dark level (1st percentile inside
   the darkening region) and the tissue level (median of the region of interest): the
   half-intensity level is where a blurred dark/bright step has its edge.
4. Morphological opening per frame, then connected components in (time, y, x): the component
   with the most darkening is the glottis, so a posterior gap that never closes stays linked
   to the opening glottis through the frames, while dark corners elsewhere are dropped.
   A glottis that closes completely gives one component per cycle: components lying mostly
   inside the darkening region are kept as well.
5. Holes filled per frame. A frame with no pixels left is a closed glottis, not a failure.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy import ndimage as ndi

SPECULAR_PX = 7  # grey-opening diameter: wider than highlights, narrower than the glottis
ROI_FRACTION = 0.3  # darkening above this fraction of its maximum seeds the region of interest
ROI_MARGIN_PX = 8  # the glottis at its widest may reach beyond the region that darkens most
CORE_OVERLAP = 0.5  # components at least this much inside the core are glottis cycles
MIN_AREA_PX = 8  # smaller components are noise of the lossy compression
STAT_FRAMES = 128  # at most about this many frames enter the darkening map


def _despeckle(frames: np.ndarray) -> np.ndarray:
    """Grey opening (removes highlights) then a 1-px Gaussian (compression noise), per frame."""
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (SPECULAR_PX, SPECULAR_PX))
    return np.stack([
        cv2.GaussianBlur(cv2.morphologyEx(np.ascontiguousarray(f, dtype=np.float32),
                                          cv2.MORPH_OPEN, kernel), (0, 0), 1.0)
        for f in frames])


def segment_glottis(frames: np.ndarray) -> np.ndarray:
    """Glottis masks (frames, H, W) bool from grey frames (frames, H, W).

    Returns all-False masks when nothing in the clip darkens (no glottis visible); the
    caller decides whether that is an error.
    """
    frames = np.asarray(frames, dtype=np.float32)
    n, h, w = frames.shape
    masks = np.zeros((n, h, w), dtype=bool)
    if n < 2:
        return masks  # a single frame shows no change, so no glottis can be told apart
    smooth = _despeckle(frames)
    # The darkening map only locates the glottis: a strided subset of a long clip still
    # samples every phase of the cycle, and keeps the temporal median cheap.
    sample = smooth[:: max(1, n // STAT_FRAMES)]
    dark = cv2.GaussianBlur(np.median(sample, axis=0) - sample.min(axis=0), (0, 0), 2.0)
    if not np.isfinite(dark).all() or dark.max() <= 0:
        return masks
    labels, count = ndi.label(dark > ROI_FRACTION * dark.max())
    strength = ndi.sum(dark, labels, np.arange(1, count + 1))
    core = labels == (int(np.argmax(strength)) + 1)
    roi = ndi.binary_dilation(core, iterations=ROI_MARGIN_PX)
    # Everything below happens inside the region's bounding box.
    rows, cols = np.flatnonzero(roi.any(axis=1)), np.flatnonzero(roi.any(axis=0))
    box = np.s_[rows[0]:rows[-1] + 1, cols[0]:cols[-1] + 1]
    smooth, dark, core, roi = smooth[(slice(None), *box)], dark[box], core[box], roi[box]

    dark_level = np.percentile(smooth[:, core], 1.0)
    tissue_level = np.median(smooth[:, roi])
    if tissue_level <= dark_level:
        return masks
    threshold = 0.5 * (dark_level + tissue_level)

    cross = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
    volume = ((smooth < threshold) & roi[None]).astype(np.uint8)
    volume = np.stack([cv2.morphologyEx(v, cv2.MORPH_OPEN, cross) for v in volume]) > 0
    labels3, count3 = ndi.label(volume)
    if count3 == 0:
        return masks
    ids = np.arange(1, count3 + 1)
    score = ndi.sum(np.broadcast_to(dark, volume.shape), labels3, ids)
    in_core = ndi.mean(np.broadcast_to(core, volume.shape), labels3, ids)
    # The strongest component is the glottis; a glottis that closes completely splits into
    # one component per cycle, so every other component lying mostly in the darkening core
    # is kept too.
    keep = (ids == ids[np.argmax(score)]) | (in_core >= CORE_OVERLAP)
    glottis = np.isin(labels3, ids[keep])
    masks[(slice(None), *box)] = np.stack([ndi.binary_fill_holes(m) for m in glottis])
    masks[masks.sum(axis=(1, 2)) < MIN_AREA_PX] = False
    return masks
