"""Fold-edge displacements from the glottal axis and the glottal area (docs/model.md §2,
thesis section 5.1).

At a probe point (25 %, 50 %, 75 % of the glottal length from the anterior end: ventral,
medial, dorsal), the mask is sampled along the perpendicular to the axis with bilinear
interpolation; the glottis is the run of samples >= 0.5 containing the axis (or nearest to
it), and its two ends, found to sub-pixel precision where the interpolated mask crosses 0.5,
are the fold edges: signed distances from the axis, right fold positive, left negative.
Rays a few pixels before and after the probe are averaged, so the pixel staircase of a
slanted edge averages out.

Closure: where fewer than half of a probe's rays meet the glottis, that section is closed and
both edges sit at the contact position, as in the model's observation (docs/model.md §2:
y^R = y^L = (e^R - e^L)/2, which lies off the axis when the folds are asymmetric). The
contact is measured in the image (`contact_positions`): the folds meet along a dark line, so
along the same rays the grey profile's minimum within the glottis' reach is the contact,
refined to sub-pixel precision by a parabola. Where no such line stands out (its dip is less
than `CONTACT_DIP` of the tissue level, or the minimum lies at the end of the search), the
contact is taken on the axis: 0, and counted as such.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage as ndi

from .axis import Axis

DEFAULT_FRACTIONS = (0.25, 0.5, 0.75)
BAND_OFFSETS_PX = (-2.0, -1.0, 0.0, 1.0, 2.0)  # rays along the axis around each probe
STEP_PX = 0.25  # sampling step along a ray
CONTACT_DIP = 0.05  # a contact line is darker than the tissue beside it by this fraction
CONTACT_FIT_PX = 1.0  # half width of the parabola fitted around the profile's minimum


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


def contact_positions(frame: np.ndarray, axis: Axis, reach_px: np.ndarray,
                      fractions: tuple[float, ...] = DEFAULT_FRACTIONS
                      ) -> tuple[np.ndarray, np.ndarray]:
    """(contact, found) at each fraction for one grey frame (H, W): the signed distance (px,
    right positive) of the darkest line within `reach_px` (P,) of the axis (module
    docstring), and whether one stood out; contact = 0 where not found."""
    fractions = np.asarray(fractions, dtype=np.float64)
    contact = np.zeros(fractions.size)
    found = np.zeros(fractions.size, dtype=bool)
    offsets = np.asarray(BAND_OFFSETS_PX)
    for i, (f, reach) in enumerate(zip(fractions, np.asarray(reach_px, float), strict=True)):
        s = np.arange(-reach, reach + STEP_PX / 2, STEP_PX)
        centres = axis.anterior + (f * axis.length_px + offsets[:, None]) * axis.direction
        pts = centres[:, None, :] + s[None, :, None] * axis.normal
        profile = ndi.map_coordinates(np.asarray(frame, dtype=np.float32),
                                      [pts[..., 1].ravel(), pts[..., 0].ravel()], order=1,
                                      mode="nearest").reshape(pts.shape[:2]).mean(axis=0)
        k = int(np.argmin(profile))
        near = np.abs(s - s[k]) <= CONTACT_FIT_PX
        tissue = float(np.median(profile))
        if (k == 0 or k == len(s) - 1 or near.sum() < 3
                or tissue - profile[k] < CONTACT_DIP * tissue):
            continue
        a, b, _ = np.polyfit(s[near] - s[k], profile[near], 2)
        shift = -b / (2 * a) if a > 0 else 0.0
        contact[i] = s[k] + float(np.clip(shift, -CONTACT_FIT_PX, CONTACT_FIT_PX))
        found[i] = True
    return contact, found


def clip_displacements(masks: np.ndarray, axes: list[Axis],
                       fractions: tuple[float, ...] = DEFAULT_FRACTIONS,
                       frames: np.ndarray | None = None
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per frame: left (T, P), right (T, P), open (T, P), contact found (T, P) for masks
    (T, H, W) and their axes. With the grey `frames` (T, H, W), closed sections get the
    contact measured in the image (`contact_positions`, searched within the widest opening
    the clip shows at that probe, at least 2 px); without, or where none is found, 0."""
    out = [edge_displacements(m, a, fractions) for m, a in zip(masks, axes, strict=True)]
    left, right, is_open = (np.stack(x) for x in zip(*out, strict=True))
    found = np.zeros_like(is_open)
    if frames is None or is_open.all():
        return left, right, is_open, found
    extent = np.where(is_open, np.maximum(np.abs(left), np.abs(right)), 0.0).max(axis=0)
    reach = np.maximum(extent, 2.0)
    for t in np.flatnonzero(~is_open.all(axis=1)):
        contact, ok = contact_positions(frames[t], axes[t], reach, fractions)
        closed = ~is_open[t]
        left[t, closed] = right[t, closed] = contact[closed]
        found[t] = closed & ok
    return left, right, is_open, found
