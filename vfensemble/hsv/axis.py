"""The glottal axis (docs/model.md §2, thesis section 5.1) and the orientation conventions.

The axis is the first-order least-squares line through the glottal contour. It is fitted as a
total-least-squares line (principal direction of the contour points) so that it does not
depend on how the glottis lies in the image: a line y = a·x + b would fail for the vertical
glottis of most clips. Its ends are the extreme projections of the contour, the anterior and
the posterior end; the glottal length is the distance between them.

Two ways to cope with closed or partly visible glottis frames (`mode`):

- `"fixed"` (default): one axis for the clip, fitted through the contour points of all open
  frames together and held for every frame, closed ones included. The 25/50/75 % points then
  stay at the same tissue positions while the glottis opens and closes.
- `"per-frame"`: one axis per open frame (fewer than `MIN_CONTOUR_POINTS` contour points
  counts as closed); closed frames hold the axis of the nearest open frame.

Orientation: `anterior` says which image side the anterior end lies towards (`top`, `bottom`,
`left`, `right`) or `auto`: the narrower end of the opening is anterior (the folds meet at the
anterior commissure; a glottal gap, if any, is posterior). `left_fold` says which image side
holds the patient's left fold: `image-left` or `image-right`. For an axis within 45° of
vertical these are the image's left and right; for a more horizontal axis, `image-left` is the
lower side (the image's left after a quarter turn clockwise). The displacement normal points
towards the right fold (right fold positive, docs/model.md §2).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

ANTERIOR_CHOICES = ("auto", "top", "bottom", "left", "right")
LEFT_FOLD_CHOICES = ("image-left", "image-right")
AXIS_MODES = ("fixed", "per-frame")
MIN_CONTOUR_POINTS = 8
END_FRACTION = 0.2  # the part of the length at each end whose width decides `anterior=auto`


@dataclass(frozen=True)
class Axis:
    """A glottal axis in image pixels (x = column, y = row)."""

    anterior: np.ndarray  # (2,) anterior end, px
    direction: np.ndarray  # (2,) unit vector from the anterior to the posterior end
    normal: np.ndarray  # (2,) unit vector perpendicular to it, towards the right fold
    length_px: float

    @property
    def posterior(self) -> np.ndarray:
        return self.anterior + self.length_px * self.direction

    @property
    def angle_deg(self) -> float:
        """Angle of the anterior-to-posterior direction from the image x axis (y down), deg."""
        return float(np.degrees(np.arctan2(self.direction[1], self.direction[0])))

    def point(self, fraction: float) -> np.ndarray:
        """The axis point at `fraction` of the glottal length from the anterior end, px."""
        return self.anterior + fraction * self.length_px * self.direction

    def coordinates(self, points: np.ndarray) -> np.ndarray:
        """(along, across) px of points (N, 2): distance from the anterior end along the axis
        and signed distance from the axis, right fold positive."""
        rel = np.asarray(points, dtype=np.float64) - self.anterior
        return np.stack([rel @ self.direction, rel @ self.normal], axis=-1)


def contour_points(mask: np.ndarray) -> np.ndarray:
    """Outer contour pixels (N, 2) as (x, y) of every region of a boolean mask."""
    contours, _ = cv2.findContours(np.ascontiguousarray(mask, dtype=np.uint8),
                                   cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return np.zeros((0, 2))
    return np.concatenate([c.reshape(-1, 2) for c in contours]).astype(np.float64)


def fit_line(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Total-least-squares line through points (N, 2): (centroid, unit direction)."""
    points = np.asarray(points, dtype=np.float64)
    centre = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - centre, full_matrices=False)
    return centre, vt[0]


def image_left_normal(direction: np.ndarray) -> np.ndarray:
    """Unit normal of a line pointing to the image-left side (see module docstring)."""
    u = np.asarray(direction, dtype=np.float64)
    dominant = 1 if abs(u[1]) >= abs(u[0]) else 0
    if u[dominant] < 0:
        u = -u  # make it point down (near-vertical line) or right (near-horizontal line)
    return np.array([-u[1], u[0]])


def fit_axis(points: np.ndarray, anterior: str = "auto", left_fold: str = "image-right",
             reference: np.ndarray | None = None) -> Axis | None:
    """The glottal axis through contour points (N, 2), oriented; None if too few points.

    With a `reference` direction, the axis is oriented to agree with it instead of by
    `anterior` (used per frame, to follow the orientation decided on the whole clip).
    """
    if anterior not in ANTERIOR_CHOICES:
        raise ValueError(f"anterior must be one of {ANTERIOR_CHOICES}, got {anterior!r}")
    if left_fold not in LEFT_FOLD_CHOICES:
        raise ValueError(f"left_fold must be one of {LEFT_FOLD_CHOICES}, got {left_fold!r}")
    points = np.asarray(points, dtype=np.float64)
    if len(points) < MIN_CONTOUR_POINTS:
        return None
    centre, d = fit_line(points)
    if reference is not None:
        if d @ reference < 0:
            d = -d
    elif _points_posterior_first(points, centre, d, anterior):
        d = -d
    along = (points - centre) @ d
    lo, hi = float(along.min()), float(along.max())
    if hi - lo <= 0:
        return None
    left = image_left_normal(d)
    normal = -left if left_fold == "image-left" else left
    return Axis(anterior=centre + lo * d, direction=d, normal=normal, length_px=hi - lo)


def _points_posterior_first(points: np.ndarray, centre: np.ndarray, d: np.ndarray,
                            anterior: str) -> bool:
    """True if direction `d` must be flipped to run from the anterior to the posterior end."""
    if anterior == "top":
        return d[1] < 0 or (d[1] == 0 and d[0] < 0)
    if anterior == "bottom":
        return d[1] > 0 or (d[1] == 0 and d[0] > 0)
    if anterior == "left":
        return d[0] < 0 or (d[0] == 0 and d[1] < 0)
    if anterior == "right":
        return d[0] > 0 or (d[0] == 0 and d[1] > 0)
    # auto: the end where the opening is wider is posterior.
    width_lo, width_hi = end_widths(points, centre, d)
    return bool(width_lo > width_hi)


def end_widths(points: np.ndarray, centre: np.ndarray, d: np.ndarray) -> tuple[float, float]:
    """Widths (px) of the opening across the axis over the END_FRACTION of its length at
    the end `d` points away from and at the end it points to (what `auto` compares)."""
    rel = np.asarray(points, dtype=np.float64) - centre
    along = rel @ d
    across = rel @ np.array([-d[1], d[0]])
    lo, hi = along.min(), along.max()
    span = END_FRACTION * (hi - lo)
    near_lo = across[along <= lo + span]
    near_hi = across[along >= hi - span]
    return (float(np.ptp(near_lo)) if near_lo.size else 0.0,
            float(np.ptp(near_hi)) if near_hi.size else 0.0)


def pooled_end_widths(masks: np.ndarray) -> tuple[float, float] | None:
    """(narrower, wider) end widths (px) of the opening pooled over the open frames, the
    ends `auto` decides between; None without an axis."""
    pooled = [p for p in (contour_points(m) for m in masks) if len(p) >= MIN_CONTOUR_POINTS]
    if not pooled:
        return None
    points = np.concatenate(pooled)
    centre, d = fit_line(points)
    a, b = end_widths(points, centre, d)
    return min(a, b), max(a, b)


def anterior_side(axis: Axis) -> str:
    """Which image side the anterior end of `axis` lies towards (for the output's statement)."""
    dx, dy = axis.direction
    if abs(dy) >= abs(dx):
        return "top" if dy > 0 else "bottom"
    return "left" if dx > 0 else "right"


def clip_axes(masks: np.ndarray, mode: str = "fixed", anterior: str = "auto",
              left_fold: str = "image-right") -> list[Axis] | None:
    """One axis per frame of masks (frames, H, W), by `mode` (module docstring).

    Returns None when no frame has an open glottis.
    """
    if mode not in AXIS_MODES:
        raise ValueError(f"axis mode must be one of {AXIS_MODES}, got {mode!r}")
    per_frame = [contour_points(m) for m in masks]
    pooled = [p for p in per_frame if len(p) >= MIN_CONTOUR_POINTS]
    if not pooled:
        return None
    fixed = fit_axis(np.concatenate(pooled), anterior, left_fold)
    if fixed is None:
        return None
    if mode == "fixed":
        return [fixed] * len(masks)
    # Per frame, `auto` is decided once on the pooled contour: one frame's opening can be
    # wider at either end, and the anatomy does not flip between frames.
    axes = [fit_axis(p, anterior, left_fold, reference=fixed.direction) for p in per_frame]
    valid = np.array([a is not None for a in axes])
    index = np.flatnonzero(valid)
    nearest = index[np.abs(np.arange(len(axes))[:, None] - index[None, :]).argmin(axis=1)]
    return [axes[i] for i in nearest]
