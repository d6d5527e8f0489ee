"""map.rrd: the maps of a sweep in their own coordinates, on a blueprint.

The plane is drawn in Q coordinates (x = Q_lr, y = Q_ap, in a 3-D view looking straight
down: `_plane` module docstring), every cell a filled box at its (Q_lr, Q_ap) whose label
and values show on selection. Entity layout:

- `plane` ViewCoordinates (y up); `plane/classifier` AnnotationContext of the classes;
  `plane/classifier/regions` the classifier's class on a grid (Boxes3D, class ids),
  `plane/classifier/legend`;
- `plane/regime` AnnotationContext of the regimes; `plane/regime/cells`, `.../legend`;
- `plane/<quantity>/cells` colour-mapped cells (Boxes3D, plus AnyValues `Q_lr`, `Q_ap`,
  `n_members` and the quantity) and `plane/<quantity>/scale` (colour scale), for
  sustained_fraction, f0_hz, amplitude_cm;
- `plane/overlay/boundaries` the classifier boundaries, `plane/overlay/subjects` the 14
  thesis subjects, `plane/overlay/frame` border and ticks: shown on every plane view;
  with `map --overlay`, `plane/overlay/tuned/<i>/inside` the grid points inside tune
  folder i's region, `.../hull` the hull [lo, hi]² of the region and the boxes of its joint
  pieces, `.../point` the point reported, labelled by the folder;
- `axes/...` the same over the spec's two map axes (a unit square; ticks in axis units);
- `members` the member table (one row per member on the `member` sequence timeline, at most
  `MAX_TABLE_ROWS`), `subjects` the subjects' table, `summary` Markdown.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from ._core import markdown_table, recording_file, send_markdown
from ._plane import (
    Frame,
    annotation,
    cell_half_sizes,
    send_cells,
    send_colour_scale,
    send_frame,
    send_labelled_points,
    send_legend,
    send_lines,
    view_coordinates,
)

MAX_TABLE_ROWS = 200_000
REGION_CELLS = 120  # classifier regions: at most this many cells per side in the recording
AXES_MAPS = ("sustained_fraction", "f0_hz")  # the colour maps shown over the spec's axes


def _is_text(col) -> bool:
    import pandas as pd

    return col.dtype == object or pd.api.types.is_string_dtype(col.dtype)


def _colormap(values: np.ndarray, cmap: str, vrange: tuple[float, float]) -> np.ndarray:
    from matplotlib import colormaps

    lo, hi = vrange
    u = np.clip((np.asarray(values, dtype=np.float64) - lo) / (hi - lo if hi > lo else 1.0),
                0.0, 1.0)
    return (colormaps[cmap](u) * 255).astype(np.uint8)


def _value_range(values: np.ndarray, vrange: tuple[float, float] | None) -> tuple[float, float]:
    if vrange is not None:
        return vrange
    ok = np.isfinite(values)
    return (float(values[ok].min()), float(values[ok].max())) if ok.any() else (0.0, 1.0)


def _fmt(v: float) -> str:
    return "-" if not np.isfinite(v) else f"{v:.4g}"


def _send_maps(rec: rr.RecordingStream, root: str, cm, frame: Frame,
               regimes: tuple[str, ...], regime_colors: dict, continuous) -> None:
    """The regime map and the colour-mapped maps of `cm` (sweep.maps.CellMaps)."""
    gx, gy = np.meshgrid(np.arange(len(cm.x_centres)), np.arange(len(cm.y_centres)))
    filled = (cm.n_members > 0).ravel()
    ix, iy = gx.ravel()[filled], gy.ravel()[filled]
    x, y = cm.x_centres[ix], cm.y_centres[iy]
    hw, hh = cell_half_sizes(cm.x_edges)[ix], cell_half_sizes(cm.y_edges)[iy]
    n = cm.n_members.ravel()[filled]
    where = [f"{cm.x_name} {a:.4g}, {cm.y_name} {b:.4g}" for a, b in zip(x, y, strict=True)]
    coords = {cm.x_name: x, cm.y_name: y, "n_members": n}

    annotation(rec, f"{root}/regime", regimes, [regime_colors[r] for r in regimes])
    reg = cm.regime_index.ravel()[filled]
    send_cells(rec, f"{root}/regime/cells", frame, x, y, hw, hh, class_ids=reg,
               hover=[f"{w}: {regimes[r]} ({k} members)" for w, r, k in
                      zip(where, reg, n, strict=True)],
               values={**coords, "regime": np.asarray([regimes[r] for r in reg], dtype=str)})
    present = sorted(set(int(r) for r in reg))
    send_legend(rec, f"{root}/regime/legend", frame, [regimes[i] for i in present],
                class_ids=present, title="dominant regime")
    for name, label, cmap, vrange in continuous:
        values = getattr(cm, name).ravel()[filled]
        vr = _value_range(values, vrange)
        rgba = _colormap(values, cmap, vr)
        rgba[~np.isfinite(values)] = (255, 255, 255, 255)  # no sustained member: blank
        send_cells(rec, f"{root}/{name}/cells", frame, x, y, hw, hh, colors=rgba,
                   hover=[f"{w}: {label} {_fmt(v)} ({k} members)" for w, v, k in
                          zip(where, values, n, strict=True)],
                   values={**coords, name: values})
        send_colour_scale(rec, f"{root}/{name}/scale", frame, cmap, vr, label)
    send_frame(rec, f"{root}/overlay/frame", frame)


def plane_frame(maps) -> Frame:
    return Frame(maps.q_lr_range, maps.q_ap_range, "Q_lr", "Q_ap")


def _view(frame: Frame, root: str, layer: str, name: str):
    return frame.view(f"/{root}", name, [f"+ /{root}/{layer}/**", f"+ /{root}/overlay/**"])


def maps_blueprint(maps, continuous) -> rrb.Blueprint:
    frame = plane_frame(maps)
    plane = rrb.Vertical(
        _view(frame, "plane", "classifier", "classifier regions + subjects"),
        _view(frame, "plane", "regime", "dominant regime over (Q_lr, Q_ap)"))
    cont = rrb.Vertical(*[_view(frame, "plane", name, f"{label} over (Q_lr, Q_ap)")
                          for name, label, _, _ in continuous])
    cols = [plane, cont]
    if maps.axes is not None:
        m = maps.axes
        af = _axes_frame(m)
        over = f"over ({m.x_name}, {m.y_name})"
        cols.append(rrb.Vertical(*[
            _view(af, "axes", layer, f"{title} {over}")
            for layer, title in (("sustained_fraction", "sustained fraction"),
                                 ("regime", "dominant regime"), ("f0_hz", "f0 (Hz)"))]))
    cols.append(rrb.Vertical(rrb.TextDocumentView(origin="/summary", name="summary"),
                             rrb.DataframeView(origin="/members", name="members")))
    shares = [1.0] * (len(cols) - 1) + [0.75]
    return rrb.Blueprint(rrb.Horizontal(*cols, column_shares=shares), collapse_panels=True)


def _axes_frame(m) -> Frame:
    return Frame((float(m.x_edges[0]), float(m.x_edges[-1])),
                 (float(m.y_edges[0]), float(m.y_edges[-1])), m.x_name, m.y_name,
                 unit_square=True)


SUBJECT_RGB = (255, 255, 255)  # the thesis subjects: white, seen on the dark viewer and on cells
TUNED_RGB = [(0, 114, 178), (213, 94, 0), (0, 158, 115), (204, 121, 167), (230, 159, 0)]


def _box(q_lr: list[float], q_ap: list[float]) -> np.ndarray:
    (x0, x1), (y0, y1) = q_lr, q_ap
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]], dtype=np.float64)


def _send_tuned(rec: rr.RecordingStream, frame: Frame, tuned: list[dict]) -> None:
    """Tune folders' regions (`tuning.region.read_tuned`) over the plane (module
    docstring)."""
    for i, t in enumerate(tuned):
        rgb = TUNED_RGB[i % len(TUNED_RGB)]
        root = f"plane/overlay/tuned/{i}"
        name = Path(t["folder"]).name
        pts = t["points"]
        inside = pts[pts["inside"].astype(bool)]
        if len(inside):
            send_labelled_points(rec, f"{root}/inside", frame, inside["Q_lr"].to_numpy(),
                                 inside["Q_ap"].to_numpy(), [""] * len(inside),
                                 colors=[rgb], radius_pt=2.5)
        reg = t["region"]
        boxes = [_box(p["Q_lr"], p["Q_ap"]) for p in reg.get("pieces", [])
                 if p.get("axis") == "joint"]
        if reg.get("Q_lr") and reg.get("Q_ap"):
            boxes.append(_box(reg["Q_lr"], reg["Q_ap"]))
        if boxes:
            send_lines(rec, f"{root}/hull", frame, boxes, f"{name}: region", rgb=rgb)
        q = t.get("point") or {}
        if "Q_lr" in q and "Q_ap" in q:
            send_labelled_points(rec, f"{root}/point", frame, [q["Q_lr"]], [q["Q_ap"]],
                                 [name], colors=[rgb], radius_pt=5.0)


def write_maps_recording(path: str | Path, maps, members, *, regime_names: tuple[str, ...],
                         regime_colors: dict, continuous, summary_md: str = "",
                         tuned: list[dict] | None = None) -> Path:
    """Write `maps` (sweep.maps.Maps) and the member table (pandas) to `path` atomically.
    `continuous`: (quantity, label with unit, matplotlib colormap, value range or None);
    `tuned`: tune folders' regions to draw (`map --overlay`)."""
    frame = plane_frame(maps)
    with recording_file(path, maps_blueprint(maps, continuous),
                        recording_name=f"map {maps.spec_name}") as rec:
        view_coordinates(rec, "plane")
        annotation(rec, "plane/classifier", maps.classes, maps.class_colors)
        step = max(1, -(-len(maps.region_q_lr) // REGION_CELLS))
        qx, qy = maps.region_q_lr[::step], maps.region_q_ap[::step]
        gx, gy = np.meshgrid(qx, qy)
        idx = maps.region_index[::step, ::step].ravel()
        send_cells(rec, "plane/classifier/regions", frame, gx.ravel(), gy.ravel(),
                   0.5 * (qx[1] - qx[0]) if len(qx) > 1 else 0.5,
                   0.5 * (qy[1] - qy[0]) if len(qy) > 1 else 0.5, class_ids=idx,
                   hover=[f"Q_lr {a:.4g}, Q_ap {b:.4g}: {maps.classes[i]}" for a, b, i in
                          zip(gx.ravel(), gy.ravel(), idx, strict=True)])
        send_legend(rec, "plane/classifier/legend", frame, list(maps.classes),
                    class_ids=list(range(len(maps.classes))), title="classifier region")
        _send_maps(rec, "plane", maps.plane, frame, regime_names, regime_colors, continuous)
        send_lines(rec, "plane/overlay/boundaries", frame, maps.boundaries,
                   "classifier boundary")
        s = maps.subjects_inside()
        send_labelled_points(rec, "plane/overlay/subjects", frame, s["Q_lr"], s["Q_ap"],
                             list(s["name"]), colors=[SUBJECT_RGB])
        _send_tuned(rec, frame, tuned or [])
        if maps.axes is not None:
            view_coordinates(rec, "axes")
            _send_maps(rec, "axes", maps.axes, _axes_frame(maps.axes), regime_names,
                       regime_colors, [c for c in continuous if c[0] in AXES_MAPS])
        s = maps.subjects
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
                             ["regime", "members"]), "",
              f"Plane window: Q_lr {maps.q_lr_range[0]:.4g}-{maps.q_lr_range[1]:.4g}, "
              f"Q_ap {maps.q_ap_range[0]:.4g}-{maps.q_ap_range[1]:.4g} "
              f"({maps.members_in_window} members inside). Hover a cell for its "
              f"(Q_lr, Q_ap); select it for its values."]
        if len(members) > MAX_TABLE_ROWS:
            md += ["", f"member table: first {MAX_TABLE_ROWS} of {len(members)} rows"]
        if summary_md:
            md += ["", summary_md]
        send_markdown(rec, "summary", "\n".join(md))
    return Path(path)


__all__ = ["maps_blueprint", "write_maps_recording"]
