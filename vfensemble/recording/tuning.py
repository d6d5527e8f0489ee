"""tuning.rrd: objective per iteration, the final model traces aligned over the experiment
per channel, their amplitude spectra overlaid, the parameter trajectories, the report, and
(when computed) the region.

The region's panels are drawn in their own coordinates (3-D views looking straight down,
`_plane` module docstring), each with a border, ticks and axis names; the view names say
what the colours mean:

- `region/plane`: every grid point at its (Q_lr, Q_ap) (`grid`: inside the region green,
  outside grey, Δχ² on hover), and `fits`: the best fit and the point reported, labelled;
- `region/profile_Q_lr`, `region/profile_Q_ap`: Δχ² against that factor; `points` every grid
  point (each is an upper bound of both profiles at its own Q), `profile` the line through
  that profile's own grid points and the optimum, and `threshold` the line a value is judged
  against (the 1-D threshold plus the optimizer's shortfall), labelled with its value. The
  Δχ² axis stops at `PROFILE_TOP` times that line; points above it sit on the top edge and
  keep their value in their hover label.

- `posterior/plane` (when the posterior answered, docs/posterior.md): the posterior draws at
  their (Q_lr, Q_ap), dark green inside the 50 % highest-density region, light green inside
  the 95 % one, grey outside (log density on hover), and the densest draw, labelled. Where
  the plane cannot be read from the waveform (`posterior.unread`), the same for the
  population prior's draws, the view's name saying so.

Colours are chosen for the viewer's dark theme: no series or mark is black.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from ._core import PALETTE, recording_file, send_markdown
from ._plane import Frame, send_frame, send_labelled_points, send_lines, view_coordinates

EXP_RGB = (86, 180, 233)  # sky blue: the experiment
MODEL_RGB = (213, 94, 0)  # vermillion: the model

INSIDE_RGB = (0, 158, 115)
OUTSIDE_RGB = (170, 170, 170)
INSIDE_50_RGB = (0, 120, 90)
INSIDE_95_RGB = (120, 210, 170)
POINT_RGB = (204, 121, 167)
BEST_RGB = (240, 228, 66)
PROFILE_RGB = PALETTE[0]
THRESHOLD_RGB = PALETTE[1]
PROFILE_TOP = 4.0  # the Δχ² axis ends at this many times the threshold line


def _pad(lo: float, hi: float, frac: float = 0.05, least: float = 0.01) -> tuple[float, float]:
    """A range around [lo, hi] with a margin, never of zero width."""
    span = max(hi - lo, least)
    return lo - frac * span, hi + frac * span


def region_frames(reg) -> dict[str, Frame]:
    """The frames of the region's three panels: the plane in Q units, each profile in a unit
    square (Q against Δχ²)."""
    p = reg.points
    ql, qa, dchi = (np.asarray(p[k], dtype=np.float64) for k in ("Q_lr", "Q_ap", "delta_chi2"))
    ok = np.isfinite(ql) & np.isfinite(qa) & np.isfinite(dchi)
    thr = reg.threshold_1d + reg.shortfall_chi2
    frames = {"plane": Frame(_pad(*_span(ql[ok])), _pad(*_span(qa[ok])), "Q_lr", "Q_ap")}
    top = min(float(dchi[ok].max()) if ok.any() else thr, PROFILE_TOP * thr)
    for axis, x in (("Q_lr", ql), ("Q_ap", qa)):
        frames[axis] = Frame(_pad(*_span(x[ok])), (0.0, max(top, 1.25 * thr)), axis,
                             "Δχ²", unit_square=True)
    return frames


def _span(x: np.ndarray) -> tuple[float, float]:
    return (float(x.min()), float(x.max())) if x.size else (1.0, 1.0)


def posterior_frame(posterior: dict) -> Frame:
    """The plane's frame of the posterior panel: the draws' range with a margin."""
    q = np.asarray(posterior["samples"], dtype=np.float64)
    return Frame(_pad(*_span(q[:, 0])), _pad(*_span(q[:, 1])), "Q_lr", "Q_ap")


POSTERIOR_VIEW = ("posterior (Q_lr, Q_ap): dark green 50 %, light green 95 % region, grey "
                  "outside")


def tuning_blueprint(channels: list[str], frames: dict[str, Frame] | None = None,
                     posterior_view: str = POSTERIOR_VIEW) -> rrb.Blueprint:
    traces = rrb.Vertical(*[rrb.TimeSeriesView(origin=f"/traces/{c}", name=f"{c} (cm)")
                            for c in channels])
    spectra = rrb.Vertical(*[rrb.TimeSeriesView(origin=f"/spectra/{c}",
                                                name=f"{c} spectrum (cm, by bin)")
                             for c in channels])
    side = rrb.Vertical(rrb.TimeSeriesView(origin="/objective", name="objective"),
                        rrb.TimeSeriesView(origin="/parameters", name="parameters"),
                        rrb.TextDocumentView(origin="/report", name="report"))
    views = [traces, spectra, side]
    if frames is not None and "plane" in frames:
        top = frames["Q_lr"].y_range[1]
        views.append(rrb.Vertical(
            frames["plane"].view("/region/plane",
                                 "region (Q_lr, Q_ap): green inside, grey outside",
                                 "$origin/**"),
            *[frames[a].view(f"/region/profile_{a}",
                             f"profile of {a}: Δχ² (axis to {top:.4g}), green inside",
                             "$origin/**") for a in ("Q_lr", "Q_ap")]))
    if frames is not None and "posterior" in frames:
        views.append(frames["posterior"].view("/posterior/plane", posterior_view,
                                              "$origin/**"))
    # The region's column is the tune's result: a little wider than the others.
    shares = [1.0, 1.0, 1.0, 1.4, 1.4][:len(views)]
    return rrb.Blueprint(rrb.Horizontal(*views, column_shares=shares), collapse_panels=True)


def _marks(rec: rr.RecordingStream, entity: str, frame: Frame, x, y, colors,
           labels: list[str], radius_pt: float) -> None:
    """Points at data (x, y) above the frame's lines, their labels on hover."""
    rec.log(entity, rr.Points3D(frame.scene(x, y, layer=3), colors=colors, labels=labels,
                                radii=rr.Radius.ui_points(radius_pt), show_labels=False),
            static=True)


def _log_region(rec: rr.RecordingStream, reg, frames: dict[str, Frame]) -> None:
    """The region's grid points on the plane and its two profiles (module docstring)."""
    p = reg.points
    kinds = np.asarray(p["profile"])
    inside = np.asarray(p["inside"], dtype=bool)
    ql, qa, dchi = (np.asarray(p[k], dtype=np.float64) for k in ("Q_lr", "Q_ap", "delta_chi2"))
    ok = np.isfinite(ql) & np.isfinite(qa) & np.isfinite(dchi)
    colors = np.where(inside[:, None], INSIDE_RGB, OUTSIDE_RGB).astype(np.uint8)
    hover = [f"{k}: Q_lr {a:.4g}, Q_ap {b:.4g}, delta chi2 {d:.4g}"
             for k, a, b, d in zip(kinds, ql, qa, dchi, strict=True)]

    plane = frames["plane"]
    view_coordinates(rec, "region/plane")
    send_frame(rec, "region/plane/frame", plane, grid=True)
    _marks(rec, "region/plane/grid", plane, ql[ok], qa[ok], colors[ok],
           [h for h, o in zip(hover, ok, strict=True) if o], 3.0)
    best = ok & (kinds == "optimum")
    fits = [("best fit", float(ql[i]), float(qa[i]), BEST_RGB) for i in np.flatnonzero(best)]
    if reg.parsimonious_q:
        q = reg.parsimonious_q
        fits.append(("point reported", q["Q_lr"], q["Q_ap"], POINT_RGB))
    if fits:
        names, x, y, rgb = zip(*fits, strict=True)
        send_labelled_points(rec, "region/plane/fits", plane, x, y, list(names),
                             colors=list(rgb), radius_pt=5.0)

    # The line a profile value is judged against: the threshold plus the optimizer's
    # shortfall (region module docstring).
    thr = reg.threshold_1d + reg.shortfall_chi2
    thr_label = (f"threshold {thr:.4g} = {reg.threshold_1d:.3g} + shortfall "
                 f"{reg.shortfall_chi2:.3g}")
    for axis, x in (("Q_lr", ql), ("Q_ap", qa)):
        frame, root = frames[axis], f"region/profile_{axis}"
        top = frame.y_range[1]
        view_coordinates(rec, root)
        send_frame(rec, f"{root}/frame", frame, grid=True)
        shown = np.minimum(dchi, top)  # above the axis: on its top edge
        _marks(rec, f"{root}/points", frame, x[ok], shown[ok], colors[ok],
               [h for h, o in zip(hover, ok, strict=True) if o], 2.5)
        sel = ok & ((kinds == axis) | (kinds == "optimum"))  # the optimum is on both
        if sel.sum() >= 2:
            order = np.argsort(x[sel])
            send_lines(rec, f"{root}/profile", frame,
                       [np.stack([x[sel][order], shown[sel][order]], axis=1)],
                       f"profile of {axis}", rgb=PROFILE_RGB)
        x0, x1 = frame.x_range
        send_lines(rec, f"{root}/threshold", frame, [np.array([[x0, thr], [x1, thr]])],
                   thr_label, rgb=THRESHOLD_RGB)
        # Its label right of the frame at the line's height, where the view leaves room
        # (a point's label is drawn below the point, hence the lift).
        rec.log(f"{root}/threshold/label", rr.Points3D(
            frame.scene([x1], [thr], layer=4) + [0.27 * frame.unit(), 0.04 * frame.unit(), 0.0],
            labels=[f"threshold {thr:.4g}"], colors=[THRESHOLD_RGB],
            radii=rr.Radius.ui_points(0.5), show_labels=True), static=True)


def _series(rec: rr.RecordingStream, entity: str, timeline: str, index: np.ndarray,
            values: np.ndarray, names: list[str], colors: list) -> None:
    values = np.asarray(values, dtype=np.float64)
    if values.ndim == 1:
        values = values[:, None]
    rec.log(entity, rr.SeriesLines(names=names, colors=colors), static=True)
    # A `sample` timeline beside the named one, so read_scalars indexes every series alike.
    rec.send_columns(entity, indexes=[rr.TimeColumn(timeline, sequence=np.asarray(index)),
                                      rr.TimeColumn("sample", sequence=np.arange(len(index)))],
                     columns=rr.Scalars.columns(scalars=values))


def _log_posterior(rec: rr.RecordingStream, posterior: dict, frame: Frame) -> None:
    """The posterior draws on the plane (module docstring)."""
    q = np.asarray(posterior["samples"], dtype=np.float64)
    ld = np.asarray(posterior["log_density"], dtype=np.float64)
    thr = posterior["thresholds"]
    colors = np.where((ld >= thr[0.5])[:, None], INSIDE_50_RGB,
                      np.where((ld >= thr[0.95])[:, None], INSIDE_95_RGB, OUTSIDE_RGB))
    view_coordinates(rec, "posterior/plane")
    send_frame(rec, "posterior/plane/frame", frame, grid=True)
    _marks(rec, "posterior/plane/draws", frame, q[:, 0], q[:, 1], colors.astype(np.uint8),
           [f"Q_lr {a:.4g}, Q_ap {b:.4g}, log density {d:.3g}"
            for a, b, d in zip(q[:, 0], q[:, 1], ld, strict=True)], 1.5)
    i = int(np.argmax(ld))
    send_labelled_points(rec, "posterior/plane/mode", frame, [q[i, 0]], [q[i, 1]],
                         ["densest draw"], colors=[BEST_RGB], radius_pt=5.0)


def write_tuning(path: str | Path, *, history: list[dict], exp: np.ndarray,
                 model: np.ndarray, fs_hz: float, channels: list[str],
                 trajectory: list[dict], columns: list[str], report_md: str,
                 title: str = "tuning", region=None, posterior: dict | None = None) -> Path:
    """Write the recording atomically. `exp`, `model` (L, C) are the aligned final pair;
    `history` the per-call records of the tracker; `trajectory` the best sets in order;
    `posterior`: {"samples" (S, 2), "log_density" (S,), "thresholds" {0.5: .., 0.95: ..}}
    of the posterior draws, drawn on their own plane (the view named by its optional
    "view": the population's draws where the plane cannot be read from the waveform)."""
    from ..analysis import amplitude_spectrum
    from ._core import send_series

    frames = region_frames(region) if region is not None else None
    if posterior is not None:
        frames = {**(frames or {}), "posterior": posterior_frame(posterior)}
    view = (posterior or {}).get("view") or POSTERIOR_VIEW
    with recording_file(path, tuning_blueprint(channels, frames, view),
                        recording_name=title) as rec:
        calls = np.array([h["call"] for h in history], dtype=np.int64)
        if calls.size:
            best = np.minimum.accumulate(np.array([h["best_objective"] for h in history]))
            per_call = np.array([h["best_objective"] for h in history])
            _series(rec, "objective", "iteration", calls,
                    np.log10(np.stack([per_call, best], axis=1)),
                    ["log10 J best of call", "log10 J best so far"],
                    [PALETTE[0], PALETTE[1]])
        t_ms = np.arange(exp.shape[0]) * 1000.0 / fs_hz
        for i, c in enumerate(channels):
            send_series(rec, f"traces/{c}", t_ms, np.stack([exp[:, i], model[:, i]], axis=1),
                        ["experiment", "model"], [EXP_RGB, MODEL_RGB])
        f, se, _ = amplitude_spectrum(exp, fs_hz, axis=0)
        _, sm, _ = amplitude_spectrum(model, fs_hz, axis=0)
        for i, c in enumerate(channels):
            _series(rec, f"spectra/{c}", "bin", np.arange(f.size),
                    np.stack([se[:, i], sm[:, i]], axis=1), ["experiment", "model"],
                    [EXP_RGB, MODEL_RGB])
        if trajectory:
            vals = np.stack([t["values"] for t in trajectory])
            base = np.where(vals[0] != 0, vals[0], 1.0)
            varying = np.flatnonzero(np.ptp(vals, axis=0) > 0)
            if varying.size:
                _series(rec, "parameters", "improvement", np.arange(len(trajectory)),
                        vals[:, varying] / base[varying],
                        [f"{columns[j]} / start" for j in varying],
                        [PALETTE[k % len(PALETTE)] for k in range(varying.size)])
        send_markdown(rec, "report", report_md)
        if region is not None:
            _log_region(rec, region, frames)
        if posterior is not None:
            _log_posterior(rec, posterior, frames["posterior"])
    return Path(path)


__all__ = ["write_tuning", "tuning_blueprint"]
