"""`vfensemble analyze`: the feature table of a waveform file."""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer

from ._app import app, bounded, default_out, echo, guarded, out_help

MAX_FFT_POINTS = 1 << 20
OUTPUTS = ("features.json", "features.csv", "analysis.rrd")


class WindowKind(StrEnum):
    rect = "rect"
    hann = "hann"


@app.command()
def analyze(
    waveform: Annotated[Path, typer.Argument(
        help="Waveform file (.csv or .parquet) in the simulate signals format, optional "
             ".json sidecar (fs_hz, units, source).")],
    window_ms: Annotated[float | None, typer.Option(
        "--window-ms", callback=bounded(0, 1e7, lo_open=True),
        help="Analyse the last WINDOW_MS (ms) (default: the last --fft-points samples, else "
             "the whole file).")] = None,
    fft_points: Annotated[int | None, typer.Option(
        "--fft-points", callback=bounded(8, MAX_FFT_POINTS),
        help="FFT length in samples (the thesis: 128 or 512); a shorter window is "
             "zero-padded.")] = None,
    window: Annotated[WindowKind, typer.Option(
        "--window", help="rect (the thesis) or hann.")] = WindowKind.rect,
    out: Annotated[Path | None, typer.Option("--out", help=out_help("analyze", "waveform stem"))]
        = None,
) -> None:
    """Spectra, cycle metrics and regime: prints the table, writes features.json,
    features.csv and analysis.rrd."""
    with guarded():
        import pandas as pd

        from ..analysis.features import analyze as run_analysis
        from ..analysis.features import feature_rows, public, summary_line
        from ..io import staged_outputs, write_atomic, write_json_atomic
        from ..recording.analysis import write_analysis
        from ..waveform import read_waveform

        out = default_out(out, "analyze", waveform.stem)
        with staged_outputs(out, OUTPUTS) as stage:
            # A real 30-frame clip holds 0.4-3 cycles: what too few cycles cannot give is
            # marked unavailable by the analysis, not refused (analysis/features.py).
            wf = read_waveform(waveform, constant_ok=True)
            feats = run_analysis(wf, window_ms=window_ms, n_fft=fft_points,
                                 window=window.value)
            header, rows = feature_rows(feats)
            df = pd.DataFrame(rows, columns=header)
            write_json_atomic(stage / "features.json", public(feats))
            write_atomic(stage / "features.csv",
                         lambda p: df.to_csv(p, index=False, float_format="%.10g"))
            write_analysis(stage / "analysis.rrd", wf, feats, header, rows)
        echo(summary_line(feats, str(waveform)))
        echo(df.to_string(index=False, float_format=lambda v: f"{v:.6g}"))
