"""Fold-edge displacements from the glottal axis and the glottal area (MODEL.md section 2,
thesis section 5.1).

At a probe point (25 %, 50 %, 75 % of the glottal length from the anterior end: ventral,
medial, dorsal), the mask is sampled along the perpendicular to the axis with bilinear
interpolation; the glottis is the run of samples >= 0.5 containing the axis (or nearest to
it), and its two ends, found to sub-pixel precision where the interpolated mask crosses 0.5,
are the fold edges: signed distances from the axis, right fold positive, left negative.
Rays a few pixels before and after the probe are averaged, so the pixel staircase of a
slanted edge averages out.

Closure: where fewer than half of a probe's rays meet the glottis, that section is closed and
both edges sit at the contact position, as in the model's observation (MODEL.md section 2:
y^R = y^L). Where the folds touch cannot be seen in the image, so the contact position is
taken on the axis: 0.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage as ndi

from .axis import Axis

DEFAULT_FRACTIONS = (0.25, 0.5, 0.75)
BAND_OFFSETS_PX = (-2.0, -1.0, 0.0, 1.0, 2.0)  # rays along the axis around each probe
STEP_PX = 0.25  # sampling step along a ray


def glottal_area(masks: np.ndarray) -> np.ndarray:
    """Glottal area per frame (frames,), px²."""
    return np.asarray(masks, dtype=bool).sum(axis=(1, 2)).astype(np.float64)


def edge_displacements(mask: np.ndarray, axis: Axis,
                       fractions: tuple[float, ...] = DEFAULT_FRACTIONS
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(left, right, open) at each fraction for one mask (H, W): signed px, right positive.

    `open` (P,) is False where the section is closed; there left = right = 0 (contact).
    """
    fractions = np.asarray(fractions, dtype=np.float64)
    p = fractions.size
    left = np.zeros(p)
    right = np.zeros(p)
    is_open = np.zeros(p, dtype=bool)
    if not mask.any():
        return left, right, is_open
    reach = 0.6 * axis.length_px + 5.0  # the glottis is far narrower than it is long
    s = np.arange(-reach, reach + STEP_PX / 2, STEP_PX)
    offsets = np.asarray(BAND_OFFSETS_PX)
    # centres (P, R, 2) of every ray, then sample points (P, R, S, 2) as (x, y)
    centres = (axis.anterior + (fractions[:, None, None] * axis.length_px + offsets[None, :, None])
               * axis.direction)
    pts = centres[:, :, None, :] + s[None, None, :, None] * axis.normal
    rows_cols = [pts[..., 1].ravel(), pts[..., 0].ravel()]
    values = ndi.map_coordinates(mask.astype(np.float32), rows_cols, order=1, mode="constant",
                                 cval=0.0).reshape(pts.shape[:3])
    for i in range(p):
        edges = [e for e in (_run_edges(v, s) for v in values[i]) if e is not None]
        if 2 * len(edges) < len(offsets):
            continue
        lo, hi = np.mean(edges, axis=0)
        left[i], right[i], is_open[i] = lo, hi, True
    return left, right, is_open


def _run_edges(v: np.ndarray, s: np.ndarray) -> tuple[float, float] | None:
    """Ends of the run of v >= 0.5 containing s = 0 (or nearest to it), sub-sample precise."""
    inside = v >= 0.5
    if not inside.any():
        return None
    d = np.diff(np.concatenate([[0], inside.astype(np.int8), [0]]))
    starts, stops = np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1  # inclusive indices
    zero = int(np.argmin(np.abs(s)))
    gap = np.where(zero < starts, starts - zero, np.where(zero > stops, zero - stops, 0))
    k = int(np.argmin(gap))
    a, b = starts[k], stops[k]
    return _crossing(v, s, a - 1, a), _crossing(v, s, b, b + 1)


def _crossing(v: np.ndarray, s: np.ndarray, i: int, j: int) -> float:
    """Where v crosses 0.5 between samples i and j (linear); the ray's end if outside."""
    if i < 0:
        return float(s[0])
    if j >= len(v):
        return float(s[-1])
    vi, vj = v[i], v[j]
    t = (0.5 - vi) / (vj - vi) if vj != vi else 0.5
    return float(s[i] + t * (s[j] - s[i]))


def clip_displacements(masks: np.ndarray, axes: list[Axis],
                       fractions: tuple[float, ...] = DEFAULT_FRACTIONS
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per frame: left (T, P), right (T, P), open (T, P) for masks (T, H, W) and their axes."""
    out = [edge_displacements(m, a, fractions) for m, a in zip(masks, axes, strict=True)]
    left, right, is_open = (np.stack(x) for x in zip(*out, strict=True))
    return left, right, is_open
