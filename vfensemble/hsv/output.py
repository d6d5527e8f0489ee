"""Writing an `Extraction`'s files: waveforms.csv + waveforms.json, area.csv and masks.npy
(optional), each atomically. All or nothing is the caller's: the CLI writes them into the
staging folder of `io.staged_outputs`; the recording is `recording.extraction`'s.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..io import write_atomic
from ..waveform import write_waveform
from .extract import Extraction


def write_extraction(ex: Extraction, out_dir: str | os.PathLike, *,
                     save_masks: bool = False) -> list[Path]:
    """Write the files of `ex` into `out_dir` (the CLI's staging folder, `io.staged_outputs`,
    which moves them into place together): waveforms.csv + waveforms.json, area.csv and,
    with `save_masks`, masks.npy, each written atomically; returns their paths. The
    recording (extraction.rrd) is the recording room's (`recording.extraction`)."""
    out_dir = Path(out_dir)
    paths = list(write_waveform(ex.waveform, out_dir, stem="waveforms", parquet=False))
    paths.append(write_area(ex, out_dir / "area.csv"))
    if save_masks:
        paths.append(write_atomic(out_dir / "masks.npy",
                                  lambda p: _save_npy(p, ex.masks.astype(bool))))
    return paths


def _save_npy(path: Path, array: np.ndarray) -> None:
    with open(path, "wb") as fh:  # a file object: np.save would append .npy to a bare name
        np.save(fh, array)


def write_area(ex: Extraction, path: Path) -> Path:
    """`area.csv`: time_ms and the glottal area (px² or cm²)."""
    column = "area_cm2" if ex.area_units == "cm^2" else "area_px2"
    table = np.column_stack([ex.waveform.time_ms, ex.area])
    return write_atomic(path, lambda p: np.savetxt(p, table, fmt="%.10g", delimiter=",",
                                                   header=f"time_ms,{column}", comments=""))
