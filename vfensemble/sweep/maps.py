"""Maps of a sweep: member table -> cells on the (Q_lr, Q_ap) plane and on the sweep's axes.

Per cell: `n_members`, `sustained_fraction` (members that neither diverge nor damp out),
the dominant `regime` (most members; ties to the first in analysis.REGIMES order), the
mean `f0_hz` and `amplitude_cm` over the cell's sustained members, and on the plane the
classifier's `label` and `confidence` at the cell centre (docs/model.md §5; classify.py).
Empty cells keep their row with n_members = 0 and NaN / "" values.

The plane's window defaults to the range the members span (for a grid spec, the spec's own
range), starting at the symmetric corner (1, 1); `q_lr_range` / `q_ap_range` choose another.
Members outside the window are left out of the plane cells (not piled into the edge cells).

`figure(maps)` draws map.png / map.svg with matplotlib: classifier regions with the 14 thesis
subjects, the sustained fraction with its 0.5 contour (the boundary of the sustained-
oscillation region), the regime map and the f0 and amplitude maps, each with the classifier
boundaries as thin lines, then the same over the two map axes of the spec; every axis name is
defined in the figure's footnote.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..analysis.regimes import REGIMES
from ..errors import SpecError
from ..io import write_atomic
from .spec import Axis, SweepSpec

# Okabe-Ito based, colour-blind friendly (class colours: classify.class_colors).
REGIME_COLORS = {"diverged": (40, 40, 40), "damped": (200, 200, 200),
                 "periodic": (0, 158, 115), "subharmonic": (230, 159, 0),
                 "quasiperiodic": (86, 180, 233), "irregular": (213, 94, 0)}
SUSTAINED_LEVEL = 0.5  # the sustained-region boundary: half of a cell's members sustain
# The plane's axis names, defined once for the figure, the recording and the CLI (eq. 5.14).
Q_LR_LABEL = "Q_lr (left/right asymmetry, eq. 5.14)"
Q_AP_LABEL = "Q_ap (anterior/posterior asymmetry, eq. 5.14)"
Q_DEFINITION = ("Q_lr = max(Q^m_lr, Q^k_lr): larger / smaller fold's total cover mass m and "
                "stiffness k;  Q_ap = max(Q^m_ap, Q^k_ap): largest / smallest segment m and k "
                "along a fold layer (docs/model.md, eqs. 5.11-5.14; both >= 1)")
# Regime and class maps keep their own legends; these are the colour-mapped quantities.
CONTINUOUS = (("sustained_fraction", "sustained fraction", "viridis", (0.0, 1.0)),
              ("f0_hz", "f0 (Hz)", "magma", None),
              ("amplitude_cm", "first-harmonic amplitude (cm)", "cividis", None))


@dataclass(frozen=True)
class CellMaps:
    """Cells on two axes. `cells` (pandas, one row per cell, row-major over (iy, ix)),
    plus the 2-D arrays (ny, nx) of each quantity for images and contours."""

    x_name: str
    y_name: str
    x_centres: np.ndarray
    y_centres: np.ndarray
    x_edges: np.ndarray
    y_edges: np.ndarray
    n_members: np.ndarray
    sustained_fraction: np.ndarray
    regime_index: np.ndarray  # (ny, nx) into REGIMES; -1 empty
    f0_hz: np.ndarray
    amplitude_cm: np.ndarray
    cells: Any


@dataclass(frozen=True)
class Maps:
    plane: CellMaps  # x = Q_lr, y = Q_ap; cells carry label/confidence
    axes: CellMaps | None  # over the spec's map axes (None for a one-axis sweep)
    classes: tuple[str, ...]
    class_colors: tuple[tuple[int, int, int], ...]
    label_index: np.ndarray  # (ny, nx) classifier class at the plane cell centres
    region_q_lr: np.ndarray  # fine classifier grid for smooth regions and boundaries
    region_q_ap: np.ndarray
    region_index: np.ndarray
    region_margin: np.ndarray
    boundaries: tuple[np.ndarray, ...]  # classifier boundaries: polylines (N, 2) of (Q_lr, Q_ap)
    span: np.ndarray  # closed polygon (N, 2): the region the training points span
    subjects: Any  # pandas: name, group, Q_lr, Q_ap (all 14; see `subjects_inside`)
    members: int
    members_in_window: int
    spec_name: str
    axis_labels: tuple[str, str] = ("", "")  # the map axes' names with their definitions

    @property
    def q_lr_range(self) -> tuple[float, float]:
        return float(self.plane.x_edges[0]), float(self.plane.x_edges[-1])

    @property
    def q_ap_range(self) -> tuple[float, float]:
        return float(self.plane.y_edges[0]), float(self.plane.y_edges[-1])

    def subjects_inside(self) -> Any:
        """The subjects inside the plane's window (the others are named in the figure)."""
        s = self.subjects
        (x0, x1), (y0, y1) = self.q_lr_range, self.q_ap_range
        return s[(s["Q_lr"] >= x0) & (s["Q_lr"] <= x1) & (s["Q_ap"] >= y0) & (s["Q_ap"] <= y1)]


def bin_cells(x: np.ndarray, y: np.ndarray, regime: np.ndarray, sustained: np.ndarray,
              f0: np.ndarray, amp: np.ndarray, x_edges: np.ndarray, y_edges: np.ndarray,
              x_name: str, y_name: str, x_centres: np.ndarray | None = None,
              y_centres: np.ndarray | None = None) -> CellMaps:
    """Vectorized binning of members (arrays of equal length) into (ny, nx) cells."""
    import pandas as pd

    nx, ny = len(x_edges) - 1, len(y_edges) - 1
    ix = np.clip(np.searchsorted(x_edges, x, side="right") - 1, 0, nx - 1)
    iy = np.clip(np.searchsorted(y_edges, y, side="right") - 1, 0, ny - 1)
    cell = iy * nx + ix
    size = nx * ny
    n = np.bincount(cell, minlength=size)
    sus = np.asarray(sustained, dtype=bool)
    n_sus = np.bincount(cell, weights=sus, minlength=size)
    code = pd.Categorical(regime, categories=REGIMES).codes.astype(np.int64)
    # `unavailable` (a tail window too short to judge, analysis.regimes) votes for no regime.
    known = code >= 0
    if not np.all(known | (np.asarray(regime) == "unavailable")):
        bad = np.asarray(regime)[~known & (np.asarray(regime) != "unavailable")][0]
        raise ValueError(f"unknown regime {bad!r}")
    counts = np.bincount(cell[known] * len(REGIMES) + code[known],
                         minlength=size * len(REGIMES))
    counts = counts.reshape(size, len(REGIMES))
    dominant = np.where(counts.sum(axis=1) > 0, np.argmax(counts, axis=1), -1)
    ok_f = sus & np.isfinite(f0)
    ok_a = sus & np.isfinite(amp)
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = np.where(n > 0, n_sus / n, np.nan)
        f0_mean = np.bincount(cell[ok_f], weights=f0[ok_f], minlength=size) / \
            np.bincount(cell[ok_f], minlength=size)
        a_mean = np.bincount(cell[ok_a], weights=amp[ok_a], minlength=size) / \
            np.bincount(cell[ok_a], minlength=size)
    xc = 0.5 * (x_edges[:-1] + x_edges[1:]) if x_centres is None else x_centres
    yc = 0.5 * (y_edges[:-1] + y_edges[1:]) if y_centres is None else y_centres
    gy, gx = np.divmod(np.arange(size), nx)
    names = np.asarray(REGIMES + ("",), dtype=object)
    cells = pd.DataFrame({
        x_name: xc[gx], y_name: yc[gy], "ix": gx, "iy": gy, "n_members": n,
        "sustained_fraction": frac, "regime": names[dominant].astype(str),
        "f0_hz": f0_mean, "amplitude_cm": a_mean,
    })
    shape = (ny, nx)
    return CellMaps(x_name, y_name, xc, yc, x_edges, y_edges, n.reshape(shape),
                    frac.reshape(shape), dominant.reshape(shape), f0_mean.reshape(shape),
                    a_mean.reshape(shape), cells)


def _axis_binning(spec: SweepSpec, name: str, values: np.ndarray, bins: int
                  ) -> tuple[np.ndarray, np.ndarray]:
    """(edges, centres) of a sweep axis: its own grid values, else `bins` over [lo, hi]."""
    axis = next(a for a in spec.axes if a.name == name)
    if spec.sampling == "grid" or axis.values is not None:
        c = np.unique(axis.grid_values())
        if len(c) == 1:
            return np.array([c[0] - 0.5, c[0] + 0.5]), c
        mid = 0.5 * (c[:-1] + c[1:])
        return np.concatenate([[c[0] - (mid[0] - c[0])], mid, [c[-1] + (c[-1] - mid[-1])]]), c
    if axis.spacing == "log":
        edges = np.geomspace(axis.lo, axis.hi, bins + 1)
        return edges, np.sqrt(edges[:-1] * edges[1:])
    edges = np.linspace(axis.lo, axis.hi, bins + 1)
    return edges, 0.5 * (edges[:-1] + edges[1:])


def axis_label(axis: Axis) -> str:
    """A sweep axis' name with what it does (spec module docstring), for axis titles."""
    from ..model.params import FIELDS

    if axis.mode == "q":
        fold = "right" if axis.key.endswith("R") else "left"
        return (f"{axis.name}: {fold} fold m ÷ Q, k × Q (thesis eq. 2.18); "
                f"Q_lr = max(Q, 1/Q)")
    if axis.mode == "ap":
        return (f"{axis.name}: dorsal/ventral ratio g of {' and '.join(axis.fields)} "
                f"(segment i × g^(i/(n-1) - 1/2)); Q_ap = max(g, 1/g) (eq. 5.13)")
    field = max((f for f in FIELDS if axis.key == f or axis.key.startswith(f + "_")),
                key=len, default=None)
    what = FIELDS[field][2] if field else axis.key
    return (f"{axis.name}: {what}" if axis.mode == "absolute" else
            f"{axis.name}: factor on the base set's {what}")


def _window(name: str, given: tuple[float, float] | None, members: np.ndarray,
            subjects: np.ndarray) -> tuple[float, float]:
    """The plane's range on one axis: `given`, else 1 to the members' largest value (the
    spec's range), else (members all at 1 on this axis) to just beyond the subjects."""
    if given is not None:
        lo, hi = float(given[0]), float(given[1])
        if not (1.0 <= lo < hi and np.isfinite(hi)):
            raise SpecError(f"{name} = {given}: expected 1 <= low < high")
        return lo, hi
    hi = float(members.max()) if members.size else 1.0
    if hi <= 1.0 + 1e-9:
        hi = 1.0 + 1.04 * (float(subjects.max()) - 1.0)
    return 1.0, hi


def build_maps(df, spec: SweepSpec, classifier=None, region_shape: tuple[int, int] = (240, 240),
               q_lr_range: tuple[float, float] | None = None,
               q_ap_range: tuple[float, float] | None = None) -> Maps:
    """Maps of a member table (`run.read_members`) of the sweep `spec`; the plane's window
    (Q_lr, Q_ap ranges) defaults to the members' range (module docstring)."""
    import pandas as pd

    from ..plane.classify import class_colors, default_classifier, subject_points

    clf = classifier if classifier is not None else default_classifier()
    s_lr, s_ap, s_groups, s_names = subject_points()
    subjects = pd.DataFrame({"name": s_names, "group": s_groups, "Q_lr": s_lr, "Q_ap": s_ap})
    q_lr = df["Q_lr"].to_numpy(np.float64)
    q_ap = df["Q_ap"].to_numpy(np.float64)
    lr = _window("q_lr_range", q_lr_range, q_lr, s_lr)
    ap = _window("q_ap_range", q_ap_range, q_ap, s_ap)
    bx, by = spec.map_bins
    x_edges = np.linspace(*lr, bx + 1)
    y_edges = np.linspace(*ap, by + 1)
    regime = df["regime"].to_numpy().astype(str)
    sustained = df["sustained"].to_numpy(bool)
    f0 = df["f0_hz"].to_numpy(np.float64)
    amp = df["amplitude_cm"].to_numpy(np.float64)
    inside = (q_lr >= lr[0]) & (q_lr <= lr[1]) & (q_ap >= ap[0]) & (q_ap <= ap[1])
    plane = bin_cells(q_lr[inside], q_ap[inside], regime[inside], sustained[inside],
                      f0[inside], amp[inside], x_edges, y_edges, "Q_lr", "Q_ap")
    cx, cy = np.meshgrid(plane.x_centres, plane.y_centres)
    pred = clf.predict(cx, cy)
    plane.cells["label"] = np.asarray(pred.labels).ravel().astype(str)
    plane.cells["confidence"] = np.asarray(pred.confidence).ravel()
    region = clf.grid(lr, ap, region_shape)
    span = clf.span().hull
    axes_maps = None
    labels = ("", "")
    if len(spec.map_axes) >= 1:
        xn = spec.map_axes[0]
        yn = spec.map_axes[1] if len(spec.map_axes) > 1 else None
        by_name = {a.name: a for a in spec.axes}
        xv = df[xn].to_numpy(np.float64)
        xe, xc = _axis_binning(spec, xn, xv, bx)
        if yn is None:
            yv, ye, yc, yn_name = np.zeros(len(df)), np.array([-0.5, 0.5]), np.zeros(1), "-"
        else:
            yv = df[yn].to_numpy(np.float64)
            ye, yc = _axis_binning(spec, yn, yv, by)
            yn_name = yn
        axes_maps = bin_cells(xv, yv, regime, sustained, f0, amp, xe, ye, xn, yn_name, xc, yc)
        labels = (axis_label(by_name[xn]), axis_label(by_name[yn]) if yn else "")
    colors = class_colors(clf.classes)
    return Maps(plane=plane, axes=axes_maps, classes=tuple(clf.classes), class_colors=colors,
                label_index=np.asarray(pred.index).reshape(cy.shape),
                region_q_lr=region.q_lr, region_q_ap=region.q_ap, region_index=region.index,
                region_margin=region.margin,
                boundaries=clf.boundaries(lr, ap, region_shape),
                span=np.vstack([span, span[:1]]), subjects=subjects, members=len(df),
                members_in_window=int(inside.sum()), spec_name=spec.name, axis_labels=labels)


# -- figure -------------------------------------------------------------------------------

BOUNDARY_GID = "classifier-boundary"  # gid of the boundary lines (tests find them by it)
SUBJECT_GID = "subject-label"


def _rgb(c: tuple[int, int, int]) -> tuple[float, float, float]:
    return (c[0] / 255.0, c[1] / 255.0, c[2] / 255.0)


def _overlap(a, b) -> float:
    w = min(a.x1, b.x1) - max(a.x0, b.x0)
    h = min(a.y1, b.y1) - max(a.y0, b.y0)
    return max(w, 0.0) * max(h, 0.0)


# Label offsets (points) from the marker, tried in this order; (ha, va) follow the side.
_OFFSETS = ((4, 3), (4, -3), (-4, 3), (-4, -3), (0, 6), (0, -6), (8, 0), (-8, 0),
            (4, 10), (-4, 10), (4, -10), (-4, -10))


def _place_labels(fig, a, names, xs, ys) -> None:
    """Annotate each point with its name at the first offset that overlaps no label already
    placed and stays inside the panel (else the least overlapping one), with a white halo so
    it reads on any map."""
    from matplotlib import patheffects

    renderer = fig.canvas.get_renderer()
    frame = a.get_window_extent(renderer)
    halo = [patheffects.withStroke(linewidth=2.4, foreground="w")]
    placed = []
    for name, x, y in zip(names, xs, ys, strict=True):
        best = None
        for dx, dy in _OFFSETS:
            t = a.annotate(name, (x, y), xytext=(dx, dy), textcoords="offset points",
                           fontsize=8, zorder=7, path_effects=halo, gid=SUBJECT_GID,
                           ha="left" if dx > 0 else "right" if dx < 0 else "center",
                           va="bottom" if dy > 0 else "top" if dy < 0 else "center")
            box = t.get_window_extent(renderer)
            # Overlapping another label, or sticking out of the panel (clipped there).
            cost = sum(_overlap(box, b) for b in placed) + \
                (box.width * box.height - _overlap(box, frame))
            if best is None or cost < best[0]:
                if best is not None:
                    best[1].remove()
                best = (cost, t, box)
            else:
                t.remove()
            if cost == 0.0:
                break
        placed.append(best[2])


def draw_tuned_regions(a, tuned: list[dict]) -> None:
    """Tuned regions (`tuning.region.read_tuned`) on a plane axes: each grid point inside
    its region as a dot, the hull of each piece of the joint grid as a box, and the point
    reported, labelled by the folder."""
    from matplotlib.patches import Rectangle

    for i, t in enumerate(tuned):
        color = f"C{i % 10}"
        pts = t["points"]
        inside = pts[pts["inside"].astype(bool)]
        a.scatter(inside["Q_lr"], inside["Q_ap"], s=10, c=color, alpha=0.6, zorder=7)
        for piece in t["region"]["pieces"]:
            if piece["axis"] == "joint":
                (x0, x1), (y0, y1) = piece["Q_lr"], piece["Q_ap"]
                a.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ec=color,
                                      lw=1.5, zorder=7))
        r = t["region"]
        if r["Q_lr"] and r["Q_ap"]:
            a.add_patch(Rectangle((r["Q_lr"][0], r["Q_ap"][0]), r["Q_lr"][1] - r["Q_lr"][0],
                                  r["Q_ap"][1] - r["Q_ap"][0], fill=False, ec=color, lw=1.0,
                                  ls="--", zorder=7))
        q = t["point"]
        if q:
            a.scatter([q["Q_lr"]], [q["Q_ap"]], marker="*", s=120, c=color, edgecolors="k",
                      zorder=8)
            a.annotate(Path(t["folder"]).name, (q["Q_lr"], q["Q_ap"]), xytext=(4, -10),
                       textcoords="offset points", fontsize=8, color=color, zorder=8)


def figure(maps: Maps, tuned: list[dict] | None = None):
    """The matplotlib figure of map.png / map.svg (module docstring); `tuned` regions
    (`map --overlay`) are drawn on the classifier panel."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import patheffects
    from matplotlib import pyplot as plt
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    p = maps.plane
    fig, ax = plt.subplots(2, 4, figsize=(22, 10.6), constrained_layout=True)
    ext = [p.x_edges[0], p.x_edges[-1], p.y_edges[0], p.y_edges[-1]]
    k = len(maps.classes)
    class_cmap = ListedColormap([_rgb(c) for c in maps.class_colors])
    reg_cmap = ListedColormap([_rgb(REGIME_COLORS[r]) for r in REGIMES])
    reg_norm = BoundaryNorm(np.arange(-0.5, len(REGIMES)), len(REGIMES))
    inside = maps.subjects_inside()
    plane_panels = []

    # Thin black lines in a white halo: legible on every colour map and on empty cells.
    edge = [patheffects.withStroke(linewidth=2.2, foreground="w")]

    def plane_axes(a, title):
        for line in maps.boundaries:
            a.plot(line[:, 0], line[:, 1], color="k", lw=0.9, zorder=4, gid=BOUNDARY_GID,
                   path_effects=edge)
        a.scatter(inside["Q_lr"], inside["Q_ap"], s=22, c="k", edgecolors="w",
                  linewidths=0.8, zorder=6)
        a.set_xlim(ext[0], ext[1])
        a.set_ylim(ext[2], ext[3])
        a.set_xlabel(Q_LR_LABEL)
        a.set_ylabel(Q_AP_LABEL)
        a.set_title(title)
        plane_panels.append(a)

    def sustained_contour(a, cm: CellMaps, **kw):
        fr = np.ma.masked_invalid(cm.sustained_fraction)
        if fr.count() > 3 and fr.min() < SUSTAINED_LEVEL < fr.max():
            a.contour(cm.x_centres, cm.y_centres, fr, levels=[SUSTAINED_LEVEL], **kw)

    # (a) classifier regions and boundaries, the training span, the sustained region
    a = ax[0, 0]
    a.imshow(maps.region_index, origin="lower", extent=ext, aspect="auto", cmap=class_cmap,
             vmin=-0.5, vmax=k - 0.5, alpha=0.55, interpolation="nearest")
    a.plot(maps.span[:, 0], maps.span[:, 1], color="0.3", lw=1.0, ls=":", zorder=3)
    sustained_contour(a, p, colors="k", linewidths=1.4, linestyles="--")
    draw_tuned_regions(a, tuned or [])
    plane_axes(a, "classifier regions, thesis subjects")
    a.legend(handles=[Patch(color=_rgb(c), label=n) for n, c in
                      zip(maps.classes, maps.class_colors, strict=True)] + [
        Line2D([], [], color="k", lw=0.9, label="class boundary"),
        Line2D([], [], color="k", lw=1.4, ls="--", label="sustained fraction 0.5"),
        Line2D([], [], color="0.3", lw=1.0, ls=":", label="training points' span")],
        loc="upper right", fontsize=8, framealpha=0.9)

    def colour_map(a, values, extent, label, cmap, vrange=None):
        lo, hi = vrange if vrange is not None else (None, None)
        im = a.imshow(np.ma.masked_invalid(values), origin="lower", extent=extent,
                      aspect="auto", cmap=cmap, vmin=lo, vmax=hi, interpolation="nearest")
        fig.colorbar(im, ax=a, label=label)

    def regimes(a, cm: CellMaps, extent):
        a.imshow(np.ma.masked_less(cm.regime_index, 0), origin="lower", extent=extent,
                 aspect="auto", cmap=reg_cmap, norm=reg_norm, interpolation="nearest")
        present = sorted(set(int(i) for i in cm.regime_index.ravel() if i >= 0))
        a.legend(handles=[Patch(color=_rgb(REGIME_COLORS[REGIMES[i]]), label=REGIMES[i])
                          for i in present], loc="upper right", fontsize=8, framealpha=0.9)

    style = {name: (label, cmap, vrange) for name, label, cmap, vrange in CONTINUOUS}
    (sus_label, sus_cmap, sus_range), (f0_label, f0_cmap, _), (amp_label, amp_cmap, _) = (
        style["sustained_fraction"], style["f0_hz"], style["amplitude_cm"])
    colour_map(ax[0, 1], p.sustained_fraction, ext, sus_label, sus_cmap, sus_range)
    sustained_contour(ax[0, 1], p, colors="w", linewidths=1.6)
    plane_axes(ax[0, 1], "sustained fraction (white: 0.5 contour)")
    regimes(ax[0, 2], p, ext)
    plane_axes(ax[0, 2], "dominant regime")
    colour_map(ax[0, 3], p.f0_hz, ext, f0_label, f0_cmap)
    plane_axes(ax[0, 3], "fundamental frequency (sustained members)")
    colour_map(ax[1, 0], p.amplitude_cm, ext, amp_label, amp_cmap)
    plane_axes(ax[1, 0], "amplitude (sustained members)")
    if maps.axes is not None:
        m = maps.axes
        aext = [m.x_edges[0], m.x_edges[-1], m.y_edges[0], m.y_edges[-1]]
        over = f"over {m.x_name} × {m.y_name}"
        colour_map(ax[1, 1], m.sustained_fraction, aext, sus_label, sus_cmap, sus_range)
        sustained_contour(ax[1, 1], m, colors="w", linewidths=1.6)
        ax[1, 1].set_title(f"sustained fraction {over}")
        regimes(ax[1, 2], m, aext)
        ax[1, 2].set_title(f"dominant regime {over}")
        colour_map(ax[1, 3], m.f0_hz, aext, f0_label, f0_cmap)
        ax[1, 3].set_title(f"f0 {over}")
        for a in ax[1, 1:]:
            a.set_xlabel(m.x_name)
            a.set_ylabel(m.y_name)
    else:
        for a in ax[1, 1:]:
            a.set_axis_off()
    notes = [Q_DEFINITION] + [t for t in maps.axis_labels if t]
    outside = maps.subjects[~maps.subjects["name"].isin(inside["name"])]
    if len(outside):
        notes.append("outside the plane's window: " + ", ".join(
            f"{r.name} ({r.Q_lr:.3f}, {r.Q_ap:.3f})" for r in outside.itertuples()))
    fig.get_layout_engine().set(h_pad=0.06)
    fig.text(0.005, 0.002, "\n".join(notes), fontsize=9, va="bottom", ha="left")
    window = "" if maps.members_in_window == maps.members else \
        f" ({maps.members_in_window} inside the window)"
    fig.suptitle(f"sweep {maps.spec_name}: {maps.members} members{window} on the asymmetry "
                 f"plane; thin lines: classifier boundaries")
    # Labels are placed on the final layout (their offsets are in points, so the check for
    # overlaps holds at any dpi); the layout is then frozen so it cannot move them again.
    fig.get_layout_engine().set(rect=(0, 0.055, 1, 0.945))
    fig.draw_without_rendering()
    fig.set_layout_engine("none")
    for a in plane_panels:
        _place_labels(fig, a, list(inside["name"]), inside["Q_lr"], inside["Q_ap"])
    return fig


def write_maps(maps: Maps, out: str | Path, tuned: list[dict] | None = None) -> list[Path]:
    """cells.parquet (plane), axis_cells.parquet, map.png, map.svg, each atomically."""
    from matplotlib import pyplot as plt

    out = Path(out)
    paths = [write_atomic(out / "cells.parquet",
                          lambda p: maps.plane.cells.to_parquet(p, index=False))]
    if maps.axes is not None:
        paths.append(write_atomic(out / "axis_cells.parquet",
                                  lambda p: maps.axes.cells.to_parquet(p, index=False)))
    fig = figure(maps, tuned)
    try:
        for ext in ("png", "svg"):
            paths.append(write_atomic(out / f"map.{ext}",
                                      lambda p, e=ext: fig.savefig(p, format=e, dpi=110)))
    finally:
        plt.close(fig)
    return paths
