"""tuning.rrd: objective per iteration, the final model traces aligned over the experiment
per channel, their amplitude spectra overlaid, the parameter trajectories, the report, and
(when computed) the region: the profiles Δχ² against Q_lr and Q_ap with their threshold, and
the grid points on the (Q_lr, Q_ap) plane (inside the region green, outside grey; the point
reported and the best fit marked), as points in Q coordinates that show them on hover."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from ._core import PALETTE, recording_file, send_markdown

EXP_RGB = (0, 0, 0)
MODEL_RGB = (213, 94, 0)


INSIDE_RGB = (0, 158, 115)
OUTSIDE_RGB = (170, 170, 170)
POINT_RGB = (204, 121, 167)


def tuning_blueprint(channels: list[str], region: bool = False) -> rrb.Blueprint:
    traces = rrb.Vertical(*[rrb.TimeSeriesView(origin=f"/traces/{c}", name=f"{c} (cm)")
                            for c in channels])
    spectra = rrb.Vertical(*[rrb.TimeSeriesView(origin=f"/spectra/{c}",
                                                name=f"{c} spectrum (cm, by bin)")
                             for c in channels])
    side = rrb.Vertical(rrb.TimeSeriesView(origin="/objective", name="objective"),
                        rrb.TimeSeriesView(origin="/parameters", name="parameters"),
                        rrb.TextDocumentView(origin="/report", name="report"))
    views = [traces, spectra, side]
    if region:
        views.append(rrb.Vertical(
            rrb.Spatial2DView(origin="/region/plane", name="region (Q_lr, Q_ap)"),
            rrb.Spatial2DView(origin="/region/profile_Q_lr", name="profile: Q_lr, delta chi2"),
            rrb.Spatial2DView(origin="/region/profile_Q_ap", name="profile: Q_ap, delta chi2")))
    return rrb.Blueprint(rrb.Horizontal(*views), collapse_panels=True)


def _log_region(rec: rr.RecordingStream, reg) -> None:
    """The region's grid points on the plane and its two profiles (module docstring)."""
    p = reg.points
    ok = np.asarray(p["reached"], dtype=bool)
    inside = np.asarray(p["inside"], dtype=bool)
    ql, qa, dchi = (np.asarray(p[k], dtype=np.float64) for k in ("Q_lr", "Q_ap", "delta_chi2"))
    colors = np.where(inside[ok, None], INSIDE_RGB, OUTSIDE_RGB).astype(np.uint8)
    rec.log("region/plane/grid", rr.Points2D(np.stack([ql[ok], qa[ok]], axis=1),
                                             colors=colors, radii=0.01,
                                             labels=[f"delta chi2 {v:.2f}" for v in dchi[ok]]),
            static=True)
    if reg.parsimonious_q:
        q = reg.parsimonious_q
        rec.log("region/plane/point", rr.Points2D([[q["Q_lr"], q["Q_ap"]]], colors=[POINT_RGB],
                                                  radii=0.02, labels=["point reported"]),
                static=True)
    # The line a profile value is judged against: the threshold plus the optimizer's
    # shortfall (region module docstring).
    thr = reg.threshold_1d + reg.shortfall_chi2
    for axis, x in (("Q_lr", ql), ("Q_ap", qa)):
        kinds = np.asarray(p["profile"])
        sel = ok & ((kinds == axis) | (kinds == "optimum"))  # the optimum is on both
        if not sel.any():
            continue
        order = np.argsort(x[sel])
        xy = np.stack([x[sel][order], dchi[sel][order]], axis=1)
        rec.log(f"region/profile_{axis}/profile", rr.LineStrips2D([xy], colors=[PALETTE[0]]),
                static=True)
        rec.log(f"region/profile_{axis}/points", rr.Points2D(xy, colors=np.where(
            inside[sel][order, None], INSIDE_RGB, OUTSIDE_RGB).astype(np.uint8), radii=0.01),
            static=True)
        rec.log(f"region/profile_{axis}/threshold",
                rr.LineStrips2D([[[xy[0, 0], thr], [xy[-1, 0], thr]]], colors=[PALETTE[1]]),
                static=True)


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


def write_tuning(path: str | Path, *, history: list[dict], exp: np.ndarray,
                 model: np.ndarray, fs_hz: float, channels: list[str],
                 trajectory: list[dict], columns: list[str], report_md: str,
                 title: str = "tuning", region=None) -> Path:
    """Write the recording atomically. `exp`, `model` (L, C) are the aligned final pair;
    `history` the per-call records of the tracker; `trajectory` the best sets in order."""
    from ..analysis import amplitude_spectrum
    from ._core import send_series

    with recording_file(path, tuning_blueprint(channels, region is not None),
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
            _log_region(rec, region)
    return Path(path)


__all__ = ["write_tuning", "tuning_blueprint"]
