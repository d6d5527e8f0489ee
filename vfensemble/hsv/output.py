"""Writing an `Extraction`: waveforms.csv + waveforms.json, area.csv, masks.npy (optional) and
extraction.rrd, all or nothing.

Every file is first written into a temporary folder inside the output folder and moved into
place only after all of them succeeded: nothing is left half-written.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from ..io import write_atomic
from ..waveform import write_waveform
from .extract import Extraction


def write_extraction(ex: Extraction, out_dir: str | os.PathLike, *, save_masks: bool = False,
                     recording: bool = True) -> list[Path]:
    """Write the outputs of `ex` into `out_dir`; returns the final paths."""
    out_dir = Path(out_dir)
    created = not out_dir.exists()
    out_dir.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=".extract-", dir=out_dir))
    done = False
    try:
        names = [p.name for p in write_waveform(ex.waveform, staging, stem="waveforms",
                                                parquet=False)]
        names.append(write_area(ex, staging / "area.csv").name)
        if save_masks:
            names.append(write_atomic(staging / "masks.npy",
                                      lambda p: _save_npy(p, ex.masks.astype(bool))).name)
        if recording:
            from ..recording.extraction import write_extraction_recording

            rrd = write_extraction_recording(staging / "extraction.rrd", **_recording_args(ex))
            names.append(rrd.name)
        final = []
        for name in names:
            os.replace(staging / name, out_dir / name)
            final.append(out_dir / name)
        done = True
        return final
    finally:
        shutil.rmtree(staging, ignore_errors=True)
        if created and not done and not any(out_dir.iterdir()):
            out_dir.rmdir()  # a folder made for a failed run is not left behind


def _save_npy(path: Path, array: np.ndarray) -> None:
    with open(path, "wb") as fh:  # a file object: np.save would append .npy to a bare name
        np.save(fh, array)


def write_area(ex: Extraction, path: Path) -> Path:
    """`area.csv`: time_ms and the glottal area (px² or cm²)."""
    column = "area_cm2" if ex.area_units == "cm^2" else "area_px2"
    table = np.column_stack([ex.waveform.time_ms, ex.area])
    return write_atomic(path, lambda p: np.savetxt(p, table, fmt="%.10g", delimiter=",",
                                                   header=f"time_ms,{column}", comments=""))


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
