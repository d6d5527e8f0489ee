"""tuning.rrd: objective per iteration, the final model traces aligned over the experiment
per channel, their amplitude spectra overlaid, the parameter trajectories, the report."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from ._core import PALETTE, recording_file, send_markdown

EXP_RGB = (0, 0, 0)
MODEL_RGB = (213, 94, 0)


def tuning_blueprint(channels: list[str]) -> rrb.Blueprint:
    traces = rrb.Vertical(*[rrb.TimeSeriesView(origin=f"/traces/{c}", name=f"{c} (cm)")
                            for c in channels])
    spectra = rrb.Vertical(*[rrb.TimeSeriesView(origin=f"/spectra/{c}",
                                                name=f"{c} spectrum (cm, by bin)")
                             for c in channels])
    side = rrb.Vertical(rrb.TimeSeriesView(origin="/objective", name="objective"),
                        rrb.TimeSeriesView(origin="/parameters", name="parameters"),
                        rrb.TextDocumentView(origin="/report", name="report"))
    return rrb.Blueprint(rrb.Horizontal(traces, spectra, side), collapse_panels=True)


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
                 title: str = "tuning") -> Path:
    """Write the recording atomically. `exp`, `model` (L, C) are the aligned final pair;
    `history` the per-call records of the tracker; `trajectory` the best sets in order."""
    from ..analysis import amplitude_spectrum
    from ._core import send_series

    with recording_file(path, tuning_blueprint(channels), recording_name=title) as rec:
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
    return Path(path)


__all__ = ["write_tuning", "tuning_blueprint"]
