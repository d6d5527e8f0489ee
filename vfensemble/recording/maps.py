"""map.rrd: the maps of a sweep as images on a blueprint (issue 6 section 4).

Entity layout (y grows upward on the plane, so image rows are flipped: row 0 is the top):

- `plane/classifier` AnnotationContext of the classes; `plane/classifier/regions`
  SegmentationImage (fine grid), `plane/classifier/subjects` Points2D of the 14 thesis
  subjects (labels, class ids);
- `plane/regime` AnnotationContext of the regimes (id 0: no members); `plane/regime/cells`;
- `plane/<quantity>/image` colour-mapped RGBA (transparent where empty) and
  `plane/<quantity>/values` the raw Tensor, for sustained_fraction, f0_hz, amplitude_cm;
  the subjects again on `plane/sustained_fraction/subjects`;
- `axes/...` the same over the spec's two map axes;
- `members` the member table (one row per member on the `member` sequence timeline, at most
  `MAX_TABLE_ROWS`), `subjects` the subjects' table, `summary` Markdown.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from ._core import markdown_table, recording_file, send_markdown

MAX_TABLE_ROWS = 200_000
CONTINUOUS = (("sustained_fraction", "viridis", (0.0, 1.0)), ("f0_hz", "magma", None),
              ("amplitude_cm", "cividis", None))


def _is_text(col) -> bool:
    import pandas as pd

    return col.dtype == object or pd.api.types.is_string_dtype(col.dtype)


def _flip(img: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(img[::-1])


def _pixels(x: np.ndarray, y: np.ndarray, x_edges: np.ndarray, y_edges: np.ndarray,
            shape: tuple[int, int]) -> np.ndarray:
    """Plane coordinates -> image pixel positions (x right, y down) of an (ny, nx) image."""
    ny, nx = shape
    px = (np.asarray(x) - x_edges[0]) / (x_edges[-1] - x_edges[0]) * nx
    py = (y_edges[-1] - np.asarray(y)) / (y_edges[-1] - y_edges[0]) * ny
    return np.stack([px, py], axis=1)


def _colormap(values: np.ndarray, cmap: str, vrange: tuple[float, float] | None) -> np.ndarray:
    from matplotlib import colormaps

    v = np.asarray(values, dtype=np.float64)
    ok = np.isfinite(v)
    lo, hi = vrange if vrange is not None else (
        (float(v[ok].min()), float(v[ok].max())) if ok.any() else (0.0, 1.0))
    u = np.clip((v - lo) / (hi - lo if hi > lo else 1.0), 0.0, 1.0)
    rgba = (colormaps[cmap](np.where(ok, u, 0.0)) * 255).astype(np.uint8)
    rgba[..., 3] = np.where(ok, 255, 0)
    return rgba


def _send_cells(rec: rr.RecordingStream, root: str, cm, regimes: tuple[str, ...],
                regime_colors: dict) -> None:
    context = [(0, "no members", (255, 255, 255))] + [
        (i + 1, r, regime_colors[r]) for i, r in enumerate(regimes)]
    rec.log(f"{root}/regime", rr.AnnotationContext(context), static=True)
    rec.log(f"{root}/regime/cells",
            rr.SegmentationImage(_flip((cm.regime_index + 1).astype(np.uint8))), static=True)
    for name, cmap, vrange in CONTINUOUS:
        values = getattr(cm, name)
        rec.log(f"{root}/{name}/image", rr.Image(_flip(_colormap(values, cmap, vrange))),
                static=True)
        rec.log(f"{root}/{name}/values",
                rr.Tensor(_flip(values).astype(np.float32), dim_names=[cm.y_name, cm.x_name]),
                static=True)
    rec.log(f"{root}/n_members",
            rr.Tensor(_flip(cm.n_members).astype(np.int32), dim_names=[cm.y_name, cm.x_name]),
            static=True)


def maps_blueprint(with_axes: bool) -> rrb.Blueprint:
    plane = rrb.Vertical(
        rrb.Spatial2DView(origin="/plane/classifier", name="classifier regions + subjects"),
        rrb.Spatial2DView(origin="/plane/regime", name="dominant regime (Q_lr, Q_ap)"))
    cont = rrb.Vertical(
        rrb.Spatial2DView(origin="/plane/sustained_fraction", name="sustained fraction"),
        rrb.Spatial2DView(origin="/plane/f0_hz", name="f0 (Hz)"),
        rrb.Spatial2DView(origin="/plane/amplitude_cm", name="amplitude (cm)"))
    cols = [plane, cont]
    if with_axes:
        cols.append(rrb.Vertical(
            rrb.Spatial2DView(origin="/axes/sustained_fraction", name="sustained (axes)"),
            rrb.Spatial2DView(origin="/axes/regime", name="regime (axes)"),
            rrb.Spatial2DView(origin="/axes/f0_hz", name="f0 (axes)")))
    cols.append(rrb.Vertical(rrb.TextDocumentView(origin="/summary", name="summary"),
                             rrb.DataframeView(origin="/members", name="members")))
    return rrb.Blueprint(rrb.Horizontal(*cols), collapse_panels=True)


def write_maps_recording(path: str | Path, maps, members, *, regime_names: tuple[str, ...],
                         regime_colors: dict, summary_md: str = "") -> Path:
    """Write `maps` (sweep.maps.Maps) and the member table (pandas) to `path` atomically."""
    p = maps.plane
    with recording_file(path, maps_blueprint(maps.axes is not None),
                        recording_name=f"map {maps.spec_name}") as rec:
        rec.log("plane/classifier", rr.AnnotationContext(
            [(i, c, col) for i, (c, col) in enumerate(zip(maps.classes, maps.class_colors,
                                                          strict=True))]), static=True)
        rec.log("plane/classifier/regions",
                rr.SegmentationImage(_flip(maps.region_index.astype(np.uint8))), static=True)
        s = maps.subjects
        ids = [maps.classes.index(g) if g in maps.classes else 0 for g in s["group"]]
        edges = (p.x_edges, p.y_edges)
        rec.log("plane/classifier/subjects", rr.Points2D(
            _pixels(s["Q_lr"], s["Q_ap"], *edges, maps.region_index.shape),
            labels=list(s["name"]), class_ids=ids, radii=3.0, show_labels=True), static=True)
        _send_cells(rec, "plane", p, regime_names, regime_colors)
        rec.log("plane/sustained_fraction/subjects", rr.Points2D(
            _pixels(s["Q_lr"], s["Q_ap"], *edges, p.n_members.shape),
            labels=list(s["name"]), radii=0.25, colors=(255, 255, 255), show_labels=True),
            static=True)
        if maps.axes is not None:
            _send_cells(rec, "axes", maps.axes, regime_names, regime_colors)
        rec.log("subjects", rr.AnyValues(name=list(s["name"]), group=list(s["group"]),
                                         Q_lr=s["Q_lr"].to_numpy(), Q_ap=s["Q_ap"].to_numpy()),
                static=True)
        table = members.iloc[:MAX_TABLE_ROWS]
        # Text columns as fixed-width numpy strings: an object array of Python strings
        # (pandas' `str` dtype) would be sent as lists of characters.
        cols = {c: (np.asarray(table[c], dtype=str) if _is_text(table[c])
                    else table[c].to_numpy()) for c in table.columns if c != "member"}
        rec.send_columns("members", indexes=[rr.TimeColumn(
            "member", sequence=table["member"].to_numpy())],
            columns=rr.AnyValues.columns(**cols))
        counts = members["regime"].value_counts()
        md = [f"# sweep {maps.spec_name}", "", f"{maps.members} members; sustained fraction "
              f"{members['sustained'].mean():.3f}", "",
              markdown_table([(r, int(counts.get(r, 0))) for r in regime_names],
                             ["regime", "members"])]
        if len(members) > MAX_TABLE_ROWS:
            md += ["", f"member table: first {MAX_TABLE_ROWS} of {len(members)} rows"]
        if summary_md:
            md += ["", summary_md]
        send_markdown(rec, "summary", "\n".join(md))
    return Path(path)


__all__ = ["maps_blueprint", "write_maps_recording"]
