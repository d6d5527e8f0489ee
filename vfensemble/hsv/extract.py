"""`extract(...)`: from a high-speed video to the six displacement waveforms and the glottal
area (docs/model.md §2; thesis section 5.1).

Pipeline: read frames and capture rate (`video`), take given masks (`masks`) or segment
(`segment`), fit the glottal axis (`axis`), measure the edges at the probe fractions
(`displacement`), calibrate. Everything is computed in memory; writing is `output`'s job, so
a failure anywhere leaves nothing on disk.
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from ..errors import VfWarning, VideoError
from ..waveform import MIN_ROWS, Waveform, channel_names, segment_names
from .axis import AXIS_MODES, Axis, anterior_side, clip_axes, contour_points, pooled_end_widths
from .displacement import DEFAULT_FRACTIONS, clip_displacements, glottal_area
from .masks import read_masks
from .network import default_model, segment_glottis_network
from .segment import segment_glottis
from .video import capture_rate, read_frames

SEGMENTERS = ("network", "classical")
DEFAULT_SEGMENTER = "network"  # benchmarks/results/segmentation.json: the better one
# A glottis vibrates: the pixels a segmenter finds must change between frames at least this
# many times more than the frame's tissue does (`temporal_contrast`; docs/extraction.md).
MIN_TEMPORAL_CONTRAST = 2.0
TISSUE_SD_FLOOR = 0.5  # grey levels: a noiseless rendered video still has a finite contrast
# A glottis that stays open through a clip (1-4 cycles of a low-amplitude or breathy voice)
# changes little, yet is a dark opening: its median grey at most this fraction of the tissue
# just around it (`darkness`), with an outline that changes more than sensor noise
# (`edge_contrast`). Chosen on the 64 dev clips and made-up textures
# (benchmarks/glottis_contrast.py, benchmarks/results/glottis_contrast.json).
MAX_DARKNESS = 0.65
MIN_EDGE_CONTRAST = 1.15
RING_PX = (3, 6)  # the tissue ring around the region: from 3 to 6 px outside it
# `--anterior auto` needs one end of the opening wider than the other by this fraction.
MIN_END_CONTRAST = 0.1


def _tissue_sd(sd: np.ndarray, found: np.ndarray) -> float:
    tissue = float(np.median(sd[~found])) if (~found).any() else 0.0
    return max(tissue, TISSUE_SD_FLOOR)


def temporal_contrast(frames: np.ndarray, masks: np.ndarray) -> float:
    """How much the segmented region changes between frames against the tissue: the mean
    temporal standard deviation of the grey levels (T, H, W) over the pixels any mask holds,
    over the median one of the pixels none holds (floored at TISSUE_SD_FLOOR)."""
    found = np.asarray(masks, dtype=bool).any(axis=0)
    sd = np.asarray(frames, dtype=np.float64).std(axis=0)
    return float(sd[found].mean()) / _tissue_sd(sd, found)


def edge_contrast(frames: np.ndarray, masks: np.ndarray) -> float:
    """`temporal_contrast` over the pixels some masks hold and others not (where an outline
    moves); 0 when every mask is the same."""
    masks = np.asarray(masks, dtype=bool)
    found = masks.any(axis=0)
    band = found & ~masks.all(axis=0)
    if not band.any():
        return 0.0
    sd = np.asarray(frames, dtype=np.float64).std(axis=0)
    return float(sd[band].mean()) / _tissue_sd(sd, found)


def darkness(frames: np.ndarray, masks: np.ndarray) -> float:
    """Median over the frames with a mask of the region's median grey over that of the
    tissue ring RING_PX around it: near 0 for a dark opening, near 1 for a shade."""
    near, far = (cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
                 for r in RING_PX)
    ratios = []
    for frame, mask in zip(frames, np.asarray(masks, dtype=bool), strict=True):
        if not mask.any():
            continue
        m8 = mask.astype(np.uint8)
        ring = (cv2.dilate(m8, far) > 0) & ~(cv2.dilate(m8, near) > 0)
        if not ring.any():
            continue
        ratios.append(float(np.median(frame[mask])) / max(float(np.median(frame[ring])), 1.0))
    return float(np.median(ratios)) if ratios else 1.0


def glottis_like(frames: np.ndarray, masks: np.ndarray, dark_opening: bool = True
                 ) -> tuple[bool, dict[str, float]]:
    """Whether what a segmenter found is a glottis: it changes between frames
    (MIN_TEMPORAL_CONTRAST), or (with `dark_opening`) it is a dark opening (MAX_DARKNESS)
    whose outline moves (MIN_EDGE_CONTRAST). The second route is for the network, whose
    regions are glottis-shaped: the classical segmenter's darkening region takes in shaded
    tissue, through which a moving highlight passes as a moving outline. Returns the verdict
    and the three measures."""
    m = {"temporal_contrast": temporal_contrast(frames, masks),
         "darkness": darkness(frames, masks), "edge_contrast": edge_contrast(frames, masks)}
    ok = (m["temporal_contrast"] >= MIN_TEMPORAL_CONTRAST
          or (dark_opening and m["darkness"] <= MAX_DARKNESS
              and m["edge_contrast"] >= MIN_EDGE_CONTRAST))
    return ok, m


@dataclass
class Extraction:
    """Everything `extract` measured; arrays are per frame (P probe points per fold)."""

    waveform: Waveform  # the six edge signals, signed, right fold positive
    area: np.ndarray  # (frames,) glottal area in `area_units`
    area_units: str
    frames: np.ndarray  # (frames, H, W) float32 grey
    masks: np.ndarray  # (frames, H, W) bool
    axes: list[Axis]  # per frame (the same object for every frame in mode "fixed")
    fractions: tuple[float, ...]
    edges_px: np.ndarray  # (frames, P, 2) left, right signed distance from the axis, px
    is_open: np.ndarray  # (frames, P) bool
    meta: dict[str, Any] = field(default_factory=dict)

    def probe_points(self) -> np.ndarray:
        """Image positions (frames, P, 2 sides, 2) as (x, y) px of the left and right edges."""
        out = np.zeros(self.edges_px.shape + (2,))
        for t, ax in enumerate(self.axes):
            for i, f in enumerate(self.fractions):
                for side in range(2):
                    out[t, i, side] = ax.point(f) + self.edges_px[t, i, side] * ax.normal
        return out

    def contours(self) -> list[np.ndarray]:
        """Outer contour pixels (N, 2) as (x, y) per frame."""
        return [contour_points(m) for m in self.masks]


def extract(video: str | os.PathLike, mask: str | os.PathLike | None = None, *,
            fps: float | None = None, anterior: str = "auto", left_fold: str = "image-right",
            cm_per_px: float | None = None, glottal_length_cm: float | None = None,
            axis_mode: str = "fixed",
            fractions: tuple[float, ...] = DEFAULT_FRACTIONS,
            segmenter: str = DEFAULT_SEGMENTER,
            model: str | os.PathLike | None = None) -> Extraction:
    """Edge waveforms and glottal area of a high-speed video of the glottis (docs/model.md §2).

    Per frame: segment the glottis, fit the glottal axis, and measure each fold's edge at
    the probe points as its signed distance from the axis (right fold positive); where a
    section is closed both edges sit at the contact position.

    Args:
        video: An mp4/avi file (a BAGLS `.meta` beside it gives the capture rate), a folder
            of images, or a `.npy` array (frames, H, W).
        mask: Glottis masks of the same kinds (a mask video is thresholded at grey > 128),
            used instead of the automatic segmentation.
        fps: Capture rate (frames/s); overrides the `.meta` (a container's own rate is
            never trusted).
        anterior: Which image side is anterior: "top", "bottom", "left", "right" or "auto".
        left_fold: Which image side shows the patient's left fold: "image-left" or
            "image-right" (it depends on the endoscope).
        cm_per_px: Pixel scale (cm); without it and `glottal_length_cm`, units are px.
        glottal_length_cm: Calibrate so that the fitted glottal length is this many cm.
        axis_mode: "fixed" (one axis for the clip) or "per-frame" (one per frame).
        fractions: Probe points as fractions of the glottal length from the anterior end
            (default ventral, medial, dorsal at 25, 50 and 75 %).
        segmenter: "network" (the shipped U-Net, or the ONNX file `model`) or "classical";
            ignored with `mask`.
        model: An ONNX glottis network to use instead of the shipped one.

    Returns:
        The `Extraction`: the waveform (2 × len(fractions) channels, cm or px), the area
        per frame, the masks, axes and probe points, and what was assumed in `meta`.

    Raises:
        VideoError: Unusable input or options, fewer than `MIN_ROWS` (8) frames, no frame
            showing a glottis, or a segmented region that is not glottis-like
            (`glottis_like`: it neither changes between frames nor is a dark opening whose
            outline moves).
    """
    if segmenter not in SEGMENTERS:
        raise VideoError(f"segmenter must be one of {', '.join(SEGMENTERS)}, got {segmenter!r}")
    if cm_per_px is not None and glottal_length_cm is not None:
        raise VideoError("give --cm-per-px or --glottal-length-cm, not both")
    for name, value in (("--cm-per-px", cm_per_px), ("--glottal-length-cm", glottal_length_cm)):
        if value is not None and not (np.isfinite(value) and value > 0):
            raise VideoError(f"{name} must be a positive number, got {value}")
    if axis_mode not in AXIS_MODES:
        raise VideoError(f"axis mode must be one of {', '.join(AXIS_MODES)}, got {axis_mode!r}")
    fractions = tuple(float(f) for f in fractions)
    if not fractions or any(not 0.0 <= f <= 1.0 for f in fractions):
        raise VideoError(f"probe fractions must lie in [0, 1], got {fractions}")

    frames = read_frames(video)
    if len(frames) < MIN_ROWS:
        raise VideoError(f"{video}: {len(frames)} frame{'s' if len(frames) != 1 else ''}: too "
                         f"few for a waveform (the f0 of a clip needs at least {MIN_ROWS})")
    fs_hz, rate_source = capture_rate(video, fps)
    if mask is not None:
        masks = read_masks(mask, frames.shape)
        segmentation = f"given masks: {mask}"
    elif segmenter == "network":
        masks = segment_glottis_network(frames, model)
        segmentation = f"automatic (network: U-Net {model or default_model().name}, cv2.dnn)"
    else:
        masks = segment_glottis(frames)
        segmentation = ("automatic (classical: darkening region, half-level threshold, "
                        "3-D connected components)")
    if not masks.any():
        raise VideoError(f"{video}: no glottis found in any of the {len(frames)} frames "
                         f"(segmenter {segmenter if mask is None else 'given masks'})")
    if mask is None:
        # A static texture, a highlight or the vignette can look like a dark slit in one
        # frame; a glottis opens and closes, or at least is a dark opening whose edges move.
        ok, m = glottis_like(frames, masks, dark_opening=segmenter == "network")
        if not ok:
            opening = (f"nor is a dark opening with moving edges (darkness "
                       f"{m['darkness']:.2f}, at most {MAX_DARKNESS:g}; edge contrast "
                       f"{m['edge_contrast']:.2f}, at least {MIN_EDGE_CONTRAST:g})"
                       if segmenter == "network" else
                       "(a glottis that stays open is recognised by --segmenter network)")
            raise VideoError(
                f"{video}: nothing glottis-like: the region the {segmenter} segmenter found "
                f"{'neither changes' if segmenter == 'network' else 'does not change'} "
                f"between frames (temporal contrast "
                f"{m['temporal_contrast']:.2f}; a vibrating glottis gives at least "
                f"{MIN_TEMPORAL_CONTRAST:g}) {opening}")
    axes = clip_axes(masks, axis_mode, anterior, left_fold)
    if axes is None:
        raise VideoError(f"{video}: no glottis large enough for an axis in any frame")
    orientation_note = None
    if anterior == "auto":
        narrow, wide = pooled_end_widths(masks) or (0.0, 0.0)
        if wide <= (1.0 + MIN_END_CONTRAST) * narrow:
            # The opening is about as wide at both ends: which is anterior is a guess, and it
            # names the ventral and dorsal channels.
            orientation_note = (f"{video}: the anterior end cannot be told from the image "
                                f"(the opening is {narrow:.0f} and {wide:.0f} px wide at its "
                                f"ends); took {anterior_side(axes[0])}: --anterior decides")
            warnings.warn(orientation_note, VfWarning, stacklevel=2)

    left, right, is_open, contact_found = clip_displacements(masks, axes, fractions, frames)
    scale, units, calibration = _calibration(axes, cm_per_px, glottal_length_cm)
    # Channel names follow the waveform format (ventral/medial/dorsal for three probes,
    # seg1..segN otherwise); the sidecar says at which fractions they were measured.
    names = segment_names(len(fractions))
    channels = channel_names(len(fractions))
    time_ms = np.arange(len(frames)) * (1000.0 / fs_hz)
    data = np.concatenate([left, right], axis=1) * scale
    reference = axes[0] if axis_mode == "fixed" else None
    meta = {
        "capture_rate_source": rate_source,
        "frames": int(len(frames)),
        "frame_size_hw": [int(frames.shape[1]), int(frames.shape[2])],
        "segmentation": segmentation,
        "open_frames": int(masks.any(axis=(1, 2)).sum()),
        "axis": {
            "method": "total-least-squares line through the glottal contour (thesis 5.1)",
            "mode": axis_mode,
            "mode_meaning": ("one axis through the contours of all open frames, held for every "
                             "frame" if axis_mode == "fixed" else
                             "one axis per open frame; closed frames hold the nearest one"),
            **({"angle_deg": reference.angle_deg, "length_px": reference.length_px,
                "anterior_end_xy_px": reference.anterior.tolist(),
                "posterior_end_xy_px": reference.posterior.tolist()} if reference else {}),
        },
        "orientation": {
            "anterior": anterior_side(axes[0]),
            "anterior_option": anterior,
            "anterior_rule": ("auto: the narrower end of the opening is anterior"
                              if anterior == "auto" else "given"),
            "anterior_undecided": orientation_note,
            "left_fold": left_fold,
            "sign": "signed distance from the glottal axis: right fold positive, left negative",
        },
        "probe_fractions": list(fractions),
        "probe_names": list(names),
        "closure": ("closed sections: both edges at the contact position, the darkest line "
                    "between the folds in the image; on the axis (0) where none stands out"),
        "closed_sections": int((~is_open).sum()),
        "closed_sections_contact_measured": int(contact_found.sum()),
        "calibration": calibration,
        "area_units": "cm^2" if units == "cm" else "px^2",
    }
    waveform = Waveform(time_ms=time_ms, data=data, channels=channels, fs_hz=fs_hz,
                        units=units, source=str(Path(video)), meta=meta)
    return Extraction(waveform=waveform, area=glottal_area(masks) * scale**2,
                      area_units=meta["area_units"], frames=frames, masks=masks, axes=axes,
                      fractions=fractions, edges_px=np.stack([left, right], axis=-1),
                      is_open=is_open, meta=meta)


def _calibration(axes: list[Axis], cm_per_px: float | None,
                 glottal_length_cm: float | None) -> tuple[float, str, dict[str, Any]]:
    """(scale to output units, units, statement for the sidecar)."""
    if cm_per_px is not None:
        return cm_per_px, "cm", {"cm_per_px": cm_per_px, "source": "--cm-per-px"}
    if glottal_length_cm is not None:
        length_px = max(a.length_px for a in axes)
        scale = glottal_length_cm / length_px
        return scale, "cm", {"cm_per_px": scale, "source": "--glottal-length-cm",
                             "glottal_length_cm": glottal_length_cm,
                             "glottal_length_px": length_px}
    return 1.0, "px", {"cm_per_px": None, "source": "none: displacements in pixels"}
