"""`extraction.rrd`: the high-speed frames with the glottis mask, contour, glottal axis and the
probe points per frame, and the extracted waveforms, on a stored blueprint.

Entity layout (both timelines `time` and `sample` index frames, as in every time series):

- `video/frame` (Image), `video/mask` (SegmentationImage, class 1 = glottis),
  `video/contour`, `video/axis` (LineStrips2D) with `video/axis/ends` ("anterior",
  "posterior" beyond its ends), `video/probes` (Points2D, left blue, right orange) with
  `video/probes/labels` (each probe's name beside its point, on the outer side of its fold,
  so that the labels of the two folds and of the axis do not overlap)
- `waveforms/edges` (six scalar series), `waveforms/area`
- `summary` (Markdown: the assumptions)
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from ..hsv.extract import Extraction
from ._core import LEFT_RGB, RIGHT_RGB, recording_file, send_markdown, send_series

GLOTTIS_RGBA = (0, 158, 115, 110)  # translucent, so the frame shows through the overlay
AXIS_RGB = (240, 228, 66)
# Left fold in cool, right fold in warm Okabe-Ito colours, one per segment.
LEFT_SHADES = [LEFT_RGB, (86, 180, 233), (0, 158, 115)]
RIGHT_SHADES = [RIGHT_RGB, (213, 94, 0), (204, 121, 167)]


def _series_colors(channels: Sequence[str]) -> list[tuple[int, int, int]]:
    colors, n_left, n_right = [], 0, 0
    for c in channels:
        if c.startswith("left"):
            colors.append(LEFT_SHADES[n_left % 3])
            n_left += 1
        else:
            colors.append(RIGHT_SHADES[n_right % 3])
            n_right += 1
    return colors


def _outward(axis_ends: np.ndarray, probes: np.ndarray
             ) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """Per frame: the unit vector along the axis (anterior to posterior), the unit normal
    pointing from the right fold's edge to the left one's (its sign fixed over the clip: the
    folds keep their image sides) and a label gap in px (1/4 of the axis length, >= 12)."""
    d = axis_ends[:, 1] - axis_ends[:, 0]
    length = np.hypot(d[:, 0], d[:, 1])
    along = d / np.where(length > 0, length, 1.0)[:, None]
    normal = np.stack([-along[:, 1], along[:, 0]], axis=1)
    sep = probes[:, :, 0] - probes[:, :, 1]  # left minus right, (T, P, 2)
    sign = 1.0 if np.einsum("tpc,tc->", sep, normal) >= 0 else -1.0
    gap = np.maximum(12.0, 0.25 * length)
    return [(along[k], sign * normal[k], float(gap[k])) for k in range(len(d))]


def extraction_blueprint() -> rrb.Blueprint:
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial2DView(origin="/video", name="frames"),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="/waveforms/edges", name="fold edges"),
                rrb.TimeSeriesView(origin="/waveforms/area", name="glottal area"),
                rrb.TextDocumentView(origin="/summary", name="assumptions"),
            ),
            column_shares=[1, 2],
        ),
        collapse_panels=True,
    )


def write_extraction_recording(path: str | Path, *, time_ms: np.ndarray, frames: np.ndarray,
                               masks: np.ndarray, contours: Sequence[np.ndarray],
                               axis_ends: np.ndarray, probes: np.ndarray,
                               probe_names: Sequence[str], channels: Sequence[str],
                               data: np.ndarray, units: str, area: np.ndarray, area_units: str,
                               summary_md: str) -> Path:
    """Write the recording atomically.

    frames (T, H, W) uint8; masks (T, H, W) bool; contours: T arrays (N, 2) of (x, y) px;
    axis_ends (T, 2, 2) anterior and posterior end; probes (T, P, 2 sides, 2) edge points;
    data (T, channels) in `units`; area (T,) in `area_units`.
    """
    path = Path(path)
    with recording_file(path, extraction_blueprint(), recording_name=path.stem) as rec:
        rec.log("video/mask", rr.AnnotationContext([(0, "background", (0, 0, 0, 0)),
                                                    (1, "glottis", GLOTTIS_RGBA)]), static=True)
        labels = [f"{side} {name}" for name in probe_names for side in ("left", "right")]
        colors = [c for _ in probe_names for c in (LEFT_RGB, RIGHT_RGB)]
        axis_ends = np.asarray(axis_ends, dtype=np.float64)
        probes = np.asarray(probes, dtype=np.float64)
        outward = _outward(axis_ends, probes)
        for k, t in enumerate(np.asarray(time_ms, dtype=np.float64)):
            rec.set_time("sample", sequence=k)
            rec.set_time("time", duration=t * 1e-3)
            rec.log("video/frame", rr.Image(frames[k]))
            rec.log("video/mask", rr.SegmentationImage(masks[k].astype(np.uint8)))
            contour = contours[k]
            rec.log("video/contour", rr.LineStrips2D(
                [np.vstack([contour, contour[:1]])] if len(contour) else [],
                colors=[GLOTTIS_RGBA[:3]]))
            rec.log("video/axis", rr.LineStrips2D([axis_ends[k]], colors=[AXIS_RGB]))
            along, normal, gap = outward[k]
            rec.log("video/axis/ends", rr.Points2D(
                axis_ends[k] + np.outer([-1.0, 1.0], along) * gap, colors=[AXIS_RGB],
                labels=["anterior", "posterior"], radii=0.5, show_labels=True))
            rec.log("video/probes", rr.Points2D(probes[k].reshape(-1, 2), colors=colors,
                                                labels=labels, radii=1.5, show_labels=False))
            # Left labels beyond the left edge, right ones beyond the right edge.
            side = np.stack([normal, -normal])[None, :, :] * gap
            rec.log("video/probes/labels", rr.Points2D(
                (probes[k] + side).reshape(-1, 2), colors=colors, labels=labels, radii=0.5,
                show_labels=True))
        colors = _series_colors(channels)
        send_series(rec, "waveforms/edges", time_ms, data,
                    [f"{c} ({units})" for c in channels], colors)
        send_series(rec, "waveforms/area", time_ms, area, [f"glottal area ({area_units})"])
        send_markdown(rec, "summary", summary_md)
    return path


def record_extraction(path: str | Path, ex: Extraction) -> Path:
    """extraction.rrd of an extraction (`hsv.extract`), written atomically."""
    return write_extraction_recording(path, **_recording_args(ex))


def summary_markdown(ex: Extraction) -> str:
    """What was assumed, for the recording's text panel."""
    m = ex.meta
    o, c, a = m["orientation"], m["calibration"], m["axis"]
    lines = [
        f"# Extraction of `{ex.waveform.source}`",
        "",
        f"- capture rate: {ex.waveform.fs_hz:g} Hz (from {m['capture_rate_source']})",
        f"- frames: {m['frames']} of {m['frame_size_hw'][0]}x{m['frame_size_hw'][1]} px, "
        f"{m['open_frames']} with an open glottis",
        f"- segmentation: {m['segmentation']}",
        f"- axis: {a['method']}, mode `{a['mode']}` ({a['mode_meaning']})",
        f"- anterior end towards image {o['anterior']} ({o['anterior_rule']}); "
        f"patient's left fold on the {o['left_fold']} side",
        f"- {o['sign']}; units {ex.waveform.units} (calibration: {c['source']})",
        f"- probes at {', '.join(f'{100 * f:g}%' for f in ex.fractions)} of the glottal length "
        f"from the anterior end ({', '.join(m['probe_names'])})",
        f"- {m['closure']}",
    ]
    return "\n".join(lines)


def _recording_args(ex: Extraction) -> dict:
    """`write_extraction_recording`'s arrays of an extraction."""
    peak = float(ex.frames.max()) if ex.frames.size else 0.0
    scale = 255.0 / peak if peak > 255.0 else 1.0  # 16-bit or float frames shown as 8-bit
    grey = np.clip(ex.frames * scale, 0, 255).astype(np.uint8)
    return {
        "time_ms": ex.waveform.time_ms,
        "frames": grey,
        "masks": ex.masks,
        "contours": ex.contours(),
        "axis_ends": np.stack([np.stack([a.anterior, a.posterior]) for a in ex.axes]),
        "probes": ex.probe_points(),
        "probe_names": ex.meta["probe_names"],
        "channels": ex.waveform.channels,
        "data": ex.waveform.data,
        "units": ex.waveform.units,
        "area": ex.area,
        "area_units": ex.area_units,
        "summary_md": summary_markdown(ex),
    }
