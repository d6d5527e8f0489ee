"""Maps drawn in their own coordinates (map.rrd, classification.rrd).

A 2-D view of an image has no axes, ticks or colour scale (STYLE.md, Rerun facts), and
Rerun's 2-D views put y downward (rerun-io/rerun#1387), so a map is sent to a 3-D view
looking straight down on the z = 0 plane with y up (`ViewCoordinates.RUB`): each cell a
filled box (Boxes3D, solid) at its coordinates, on the (Q_lr, Q_ap) plane Q itself, so
hovering shows (Q_lr, Q_ap, 0). Each cell's values are its label (shown on selection) and
an `AnyValues` batch of the same length; each map carries a frame with tick labels and a
legend: swatches for classes and regimes (whose colours and names also come from an
`AnnotationContext`), a colour scale for the rest. Lines and points sit slightly above the
cells (z > 0), so they are drawn over them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

FRAME_RGB = (150, 150, 150)
TEXT_RGB = (235, 235, 235)  # labels are drawn in their point's colour on the dark viewer
BOUNDARY_RGB = (0, 0, 0)
HALO_RGB = (255, 255, 255)
# How far a label's point is lifted, in units of the frame's larger side, so that the label
# (which the viewer hangs below its point) is centred where it belongs.
LABEL_LIFT = 0.04
GRID_RGB = (70, 70, 70)


@dataclass(frozen=True)
class Frame:
    """Data (x, y) -> scene coordinates: scene x = (x - x0) * sx, scene y = -(y - y0) * sy
    + offsets, so that the plane keeps Q units (sx = sy = 1, x0 = y0 = 0) while the axis
    maps of arbitrary quantities fill a unit square."""

    x_range: tuple[float, float]
    y_range: tuple[float, float]
    x_name: str
    y_name: str
    unit_square: bool = False

    def scale(self) -> tuple[float, float]:
        if not self.unit_square:
            return 1.0, 1.0
        return (1.0 / (self.x_range[1] - self.x_range[0]),
                1.0 / (self.y_range[1] - self.y_range[0]))

    def scene(self, x, y, layer: float = 0.0) -> np.ndarray:
        """(N, 3) scene positions of data points; `layer` lifts them towards the eye (in
        thousandths of the frame's size: 0 cells, 1 lines, 2 points)."""
        sx, sy = self.scale()
        x0, y0 = (self.x_range[0], self.y_range[0]) if self.unit_square else (0.0, 0.0)
        x = np.ravel((np.asarray(x, dtype=np.float64) - x0) * sx)
        y = np.ravel((np.asarray(y, dtype=np.float64) - y0) * sy)
        return np.stack([x, y, np.full(x.size, 1e-3 * layer * self.unit())], axis=1)

    def width(self) -> float:
        return (self.x_range[1] - self.x_range[0]) * self.scale()[0]

    def height(self) -> float:
        return (self.y_range[1] - self.y_range[0]) * self.scale()[1]

    def corner(self) -> np.ndarray:
        """Scene (x, y) of the top-left corner (x lo, y hi)."""
        return self.scene(self.x_range[0], self.y_range[1])[0, :2]

    def unit(self) -> float:
        """A length for offsets and legends: the larger side of the frame."""
        return max(self.width(), self.height())

    def view(self, origin: str, name: str, contents) -> rrb.Spatial3DView:
        """A 3-D view looking straight down (y up) on the frame, its ticks and legend."""
        w, h, u = self.width(), self.height(), self.unit()
        left, top = self.corner()
        x0, x1 = left - 0.14 * u, left + w + 0.55 * u
        y0, y1 = top - h - 0.14 * u, top + 0.12 * u
        cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
        # The viewer's field of view is about 58 degrees: at distance d it shows about
        # 1.1 d; fit the larger side with some room.
        d = 1.0 * max(x1 - x0, y1 - y0)
        return rrb.Spatial3DView(origin=origin, name=name, contents=contents, line_grid=False,
                                 eye_controls=rrb.EyeControls3D(
                                     kind=rrb.Eye3DKind.Orbital, position=(cx, cy, d),
                                     look_target=(cx, cy, 0.0), eye_up=(0.0, 1.0, 0.0)))


def send_cells(rec: rr.RecordingStream, entity: str, frame: Frame, x: np.ndarray,
               y: np.ndarray, half_w: np.ndarray, half_h: np.ndarray, hover: Sequence[str],
               colors: np.ndarray | None = None, class_ids: np.ndarray | None = None,
               values: dict[str, np.ndarray] | None = None) -> None:
    """Filled cells centred at data (x, y) with data half sizes; `hover` their labels."""
    sx, sy = frame.scale()
    hw = np.broadcast_to(np.asarray(half_w, dtype=np.float64) * sx, np.shape(x))
    hh = np.broadcast_to(np.asarray(half_h, dtype=np.float64) * sy, np.shape(x))
    rec.log(entity, rr.Boxes3D(centers=frame.scene(x, y),
                               half_sizes=np.stack([hw, hh, np.zeros(hw.shape)], axis=1),
                               fill_mode="solid", colors=colors, class_ids=class_ids,
                               labels=list(hover), show_labels=False), static=True)
    if values:
        rec.log(entity, rr.AnyValues(**{k: np.asarray(v) for k, v in values.items()}),
                static=True)


def _ticks(lo: float, hi: float, n: int = 5) -> np.ndarray:
    step = (hi - lo) / (n - 1)
    mag = 10 ** np.floor(np.log10(step))
    step = min((m * mag for m in (1, 2, 2.5, 5, 10) if m * mag >= step), default=step)
    t = np.arange(np.ceil(lo / step) * step, hi + 1e-9 * step, step)
    return t[(t >= lo - 1e-9 * step) & (t <= hi + 1e-9 * step)]


def _text(rec: rr.RecordingStream, entity: str, pos: np.ndarray, labels: Sequence[str]) -> None:
    """Labels shown at scene positions (tiny points). The viewer centres a label
    horizontally on its point and hangs it below the point (measured on screenshots: its
    centre about 20 px lower); callers that want a label level with something lift it."""
    rec.log(entity, rr.Points3D(pos, labels=list(labels), colors=[TEXT_RGB],
                                radii=rr.Radius.ui_points(0.5), show_labels=True), static=True)


def send_frame(rec: rr.RecordingStream, entity: str, frame: Frame, grid: bool = False) -> None:
    """The frame's border, tick labels, tick marks and axis names (`entity`/border,
    /ticks, /tick_marks); with `grid`, faint lines across the frame at every tick
    (`entity`/grid: for charts, not over filled cells)."""
    (x0, x1), (y0, y1) = frame.x_range, frame.y_range
    border = frame.scene([x0, x1, x1, x0, x0], [y0, y0, y1, y1, y0], layer=1)
    rec.log(f"{entity}/border", rr.LineStrips3D([border], colors=[FRAME_RGB],
                                                 radii=rr.Radius.ui_points(1.0)), static=True)
    xt, yt = _ticks(x0, x1), _ticks(y0, y1)
    u = frame.unit()
    below, left = np.array([0.0, -0.035 * u, 0.0]), np.array([-0.06 * u, 0.0, 0.0])
    # y tick labels lifted so that they sit level with their tick (`_text`).
    lift = np.array([0.0, LABEL_LIFT * u, 0.0])
    pos = np.vstack([frame.scene(xt, np.full(xt.size, y0)) + below,
                     frame.scene(np.full(yt.size, x0), yt) + left + lift,
                     frame.scene([0.5 * (x0 + x1)], [y0]) + 2.6 * below,
                     frame.scene([x0], [y1]) - 2.0 * below])  # above the top tick
    _text(rec, f"{entity}/ticks", pos, [f"{v:.4g}" for v in xt] + [f"{v:.4g}" for v in yt]
          + [f"{frame.x_name} →", f"↑ {frame.y_name}"])
    # Tick marks outside the border: where a value lies, whatever the labels' placement.
    mark = 0.015 * u
    xs = frame.scene(xt, np.full(xt.size, y0), layer=1)
    ys = frame.scene(np.full(yt.size, x0), yt, layer=1)
    marks = ([np.stack([p, p - [0.0, mark, 0.0]]) for p in xs]
             + [np.stack([p, p - [mark, 0.0, 0.0]]) for p in ys])
    rec.log(f"{entity}/tick_marks", rr.LineStrips3D(marks, colors=[FRAME_RGB],
                                                     radii=rr.Radius.ui_points(1.0)),
            static=True)
    if grid:
        lines = ([frame.scene([x, x], [y0, y1], layer=0.5) for x in xt]
                 + [frame.scene([x0, x1], [y, y], layer=0.5) for y in yt])
        rec.log(f"{entity}/grid", rr.LineStrips3D(lines, colors=[GRID_RGB],
                                                   radii=rr.Radius.ui_points(0.5)),
                static=True)


def send_legend(rec: rr.RecordingStream, entity: str, frame: Frame, labels: Sequence[str],
                colors: Sequence[tuple[int, int, int]] | None = None,
                class_ids: Sequence[int] | None = None, title: str = "") -> None:
    """Swatches with their names in a column right of the frame (first at the top)."""
    left, top = frame.corner()
    w, h, u = frame.width(), frame.height(), frame.unit()
    n = len(labels)
    step = min(0.075 * u, h / max(n + 1, 1))
    cy = top - step * (np.arange(n) + (1.5 if title else 0.5))
    cx = np.full(n, left + w + 0.08 * u)
    half = 0.42 * step
    rec.log(entity, rr.Boxes3D(centers=np.c_[cx, cy, np.zeros(n)],
                               half_sizes=np.tile([half, half, 0.0], (n, 1)),
                               fill_mode="solid", colors=colors, class_ids=class_ids,
                               labels=list(labels), show_labels=False), static=True)
    # Names right of the swatches by about half a label's width (labels are centred), lifted
    # by about half a row so that each hangs level with its swatch (`_text`).
    pos = np.c_[cx + 0.16 * u, cy + 0.45 * step, np.zeros(n)]
    texts = list(labels)
    if title:
        pos = np.vstack([[[left + w + 0.24 * u, top - 0.05 * step, 0.0]], pos])
        texts = [title] + texts
    _text(rec, f"{entity}/names", pos, texts)


def send_colour_scale(rec: rr.RecordingStream, entity: str, frame: Frame, cmap: str,
                      vrange: tuple[float, float], title: str, steps: int = 6) -> None:
    """A colour scale right of the frame: `steps` swatches, high at the top."""
    from matplotlib import colormaps

    lo, hi = vrange
    v = np.linspace(hi, lo, steps)
    u = np.linspace(1.0, 0.0, steps)
    rgba = (colormaps[cmap](u) * 255).astype(np.uint8)
    send_legend(rec, entity, frame, [f"{x:.4g}" for x in v], colors=rgba, title=title)


def send_lines(rec: rr.RecordingStream, entity: str, frame: Frame,
               lines: Sequence[np.ndarray], label: str, rgb=BOUNDARY_RGB,
               width_pt: float = 1.2) -> None:
    """Data polylines (N, 2) as thin lines in a white halo (legible on any colour map)."""
    strips = [frame.scene(line[:, 0], line[:, 1], layer=1) for line in lines if len(line) >= 2]
    if not strips:
        return
    rec.log(f"{entity}/halo", rr.LineStrips3D(strips, colors=[HALO_RGB],
                                              radii=rr.Radius.ui_points(width_pt + 1.2)),
            static=True)
    rec.log(entity, rr.LineStrips3D([s + [0.0, 0.0, 1e-3 * frame.unit()] for s in strips],
                                    colors=[rgb], radii=rr.Radius.ui_points(width_pt),
                                    labels=[label] * len(strips), show_labels=False),
            static=True)


def send_labelled_points(rec: rr.RecordingStream, entity: str, frame: Frame, x, y,
                         labels: Sequence[str], colors=None, class_ids=None,
                         radius_pt: float = 4.0) -> None:
    """Points (their label on hover/selection) and, at `entity`/labels, their labels shown
    beside them: each label is moved away from its nearest neighbour by 0.03 of the frame,
    so that labels of close points (H3 and N1) do not overlap."""
    pos = frame.scene(x, y, layer=3)
    rec.log(entity, rr.Points3D(pos, labels=list(labels), colors=colors,
                                class_ids=class_ids, radii=rr.Radius.ui_points(radius_pt),
                                show_labels=False), static=True)
    anchor = pos.copy()
    if len(pos) > 1:
        d = pos[:, None, :2] - pos[None, :, :2]
        dist = np.hypot(d[..., 0], d[..., 1])
        np.fill_diagonal(dist, np.inf)
        away = pos[:, :2] - pos[np.argmin(dist, axis=1), :2]
        norm = np.hypot(away[:, 0], away[:, 1])[:, None]
        away = np.where(norm > 0, away / np.where(norm > 0, norm, 1.0), [0.0, 1.0])
        anchor[:, :2] += 0.03 * frame.unit() * away
    _text(rec, f"{entity}/labels", anchor, labels)


def view_coordinates(rec: rr.RecordingStream, origin: str) -> None:
    """x right, y up, z towards the eye at a view's origin."""
    rec.log(origin, rr.ViewCoordinates.RUB, static=True)


def annotation(rec: rr.RecordingStream, entity: str, names: Sequence[str],
               colors: Sequence[tuple[int, int, int]]) -> None:
    """An AnnotationContext (id i: names[i], colors[i]) at `entity`, for its subtree."""
    rec.log(entity, rr.AnnotationContext(
        [(i, n, tuple(c)) for i, (n, c) in enumerate(zip(names, colors, strict=True))]),
        static=True)


def cell_half_sizes(edges: np.ndarray) -> np.ndarray:
    return 0.5 * np.diff(np.asarray(edges, dtype=np.float64))
