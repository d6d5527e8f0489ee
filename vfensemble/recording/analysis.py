"""analysis.rrd: the analysed signals with cycle boundaries, the spectra with the
interpolated first-harmonic peaks marked, and the feature table, on a blueprint.

The spectra are drawn in their own frame (a 3-D view looking straight down, `_plane`
module docstring): x frequency in Hz, y amplitude in the waveform's units, with border,
ticks and axis names (`spectra/frame`); each channel's spectrum at `spectra/<channel>`, its
interpolated peak at `spectra/<channel>/peak`. Colours are for the viewer's dark theme.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from ._core import LEFT_RGB, RIGHT_RGB, markdown_table, recording_file, send_markdown, send_series
from ._plane import Frame, send_frame, view_coordinates

CYCLE_RGB = (235, 235, 235)  # the cycle starts: light on the dark viewer


def spectrum_frame(features: dict[str, Any], units: str) -> Frame:
    """Frequency (Hz) against amplitude (waveform units), in a unit square."""
    freq = np.asarray(features["_freq_hz"], dtype=np.float64)
    amp = np.asarray(features["_amplitude"], dtype=np.float64)
    # The interpolated peaks (A_k πδ/sin πδ) stand above their bins: the frame holds both.
    peaks = [ch.get(f"amplitude_{units}") for ch in features["channels"].values()]
    values = np.r_[amp.ravel(), [p for p in peaks if p is not None]]
    top = float(np.nanmax(values)) if np.isfinite(values).any() else 1.0
    return Frame((0.0, float(freq.max()) if freq.size else 1.0), (0.0, 1.05 * max(top, 1e-12)),
                 "Hz", f"amplitude ({units})", unit_square=True)


def analysis_blueprint(segments: list[str], frame: Frame) -> rrb.Blueprint:
    signals = rrb.Vertical(*[rrb.TimeSeriesView(origin=f"/signals/{s}", name=f"{s} edges")
                             for s in segments])
    side = rrb.Vertical(
        frame.view("/spectra", "amplitude spectra: left blue, right orange", "$origin/**"),
        rrb.TextDocumentView(origin="/features", name="features"))
    return rrb.Blueprint(rrb.Horizontal(signals, side, column_shares=[3, 2]),
                         collapse_panels=True)


def write_analysis(path: str | Path, wf: Any, features: dict[str, Any],
                   header: list[str], rows: list[list[Any]]) -> Path:
    """Write analysis.rrd for waveform `wf` and the output of `analysis.analyze`."""
    sl = features["_slice"]
    t = wf.time_ms[sl]
    x = wf.data[sl]
    n = len(wf.channels) // 2
    segs = [c.split("_", 1)[1] for c in wf.channels[:n]]
    b = np.asarray(features["_boundaries"], dtype=np.int64)
    frame = spectrum_frame(features, wf.units)
    with recording_file(path, analysis_blueprint(segs, frame), recording_name="analysis") as rec:
        for i, s in enumerate(segs):
            ent = f"signals/{s}"
            send_series(rec, ent, t, x[:, [i, n + i]], ["left", "right"], [LEFT_RGB, RIGHT_RGB])
            if b.size:
                # Cycle boundaries (glottal closures) as points on the right edge.
                rec.log(f"{ent}/cycles", rr.SeriesPoints(names=["cycle start"],
                                                          colors=[CYCLE_RGB],
                                                          marker_sizes=[4.0]), static=True)
                rec.send_columns(f"{ent}/cycles",
                                 indexes=[rr.TimeColumn("time", duration=t[b] * 1e-3),
                                          rr.TimeColumn("sample", sequence=b)],
                                 columns=rr.Scalars.columns(scalars=x[b, n + i]))
        freq = np.asarray(features["_freq_hz"])
        amp = np.asarray(features["_amplitude"])
        view_coordinates(rec, "spectra")
        send_frame(rec, "spectra/frame", frame, grid=True)
        for i, name in enumerate(wf.channels):
            color = LEFT_RGB if i < n else RIGHT_RGB
            rec.log(f"spectra/{name}", rr.LineStrips3D(
                [frame.scene(freq, amp[:, i], layer=1)], colors=[color], labels=[name],
                radii=rr.Radius.ui_points(1.0), show_labels=False), static=True)
            ch = features["channels"][name]
            f0 = ch["f0_hz"]
            a0 = ch[f"amplitude_{wf.units}"]
            if f0 is None or a0 is None:  # a short clip has no FFT peak to mark
                continue
            rec.log(f"spectra/{name}/peak",
                    rr.Points3D(frame.scene([f0], [a0], layer=3), colors=[color],
                                radii=rr.Radius.ui_points(4.0), show_labels=False,
                                labels=[f"{name}: {f0:.2f} Hz, {a0:.4g} {wf.units}"]),
                    static=True)
        f0 = features["f0_hz"]
        regime = (f"regime **{features['regime']}** (period {features['period']}), "
                  f"left:right {features['lr_ratio']}" if features["regime"] is not None
                  else "regime unavailable")
        gone = "".join(f"- {k}: {why}\n" for k, why in features["unavailable"].items())
        md = (f"# Features of {features['source']}\n\n"
              f"{regime}, f0 {'-' if f0 is None else format(f0, '.4f')} Hz "
              f"({features['f0_method']}), {features['cycles']} cycles in "
              f"{features['window']['duration_ms']:.6g} ms\n\n"
              + (f"Unavailable:\n\n{gone}\n" if gone else "")
              + markdown_table(rows, header))
        send_markdown(rec, "features", md)
    return Path(path)
