"""The project's waveform format: what `simulate` writes and `analyze`, `tune` read.

A table with `time_ms` and one column per fold and segment: for the seven-mass model
(n = 3) `left_ventral, left_medial, left_dorsal, right_ventral, right_medial, right_dorsal`;
for other n `left_seg1..left_segN, right_seg1..right_segN`. Values are signed lateral edge
positions (MODEL.md section 2: right fold positive), in cm or px, written as CSV and/or
Parquet, with an optional JSON sidecar `{"fs_hz", "units", "source", ...}`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .io import write_atomic, write_json_atomic

FOLDS = ("left", "right")
SEGMENTS_3 = ("ventral", "medial", "dorsal")


def segment_names(n: int) -> tuple[str, ...]:
    """Segment names for an n-segment model (ventral/medial/dorsal when n = 3)."""
    if n == 3:
        return SEGMENTS_3
    return tuple(f"seg{i + 1}" for i in range(n))


def channel_names(n: int) -> list[str]:
    """Column names of the observed edges: left fold first, then right, each by segment."""
    return [f"{fold}_{seg}" for fold in FOLDS for seg in segment_names(n)]


@dataclass
class Waveform:
    """Edge waveforms of both folds: `data` is (samples, channels), `time_ms` (samples,)."""

    time_ms: np.ndarray
    data: np.ndarray
    channels: list[str]
    fs_hz: float
    units: str = "cm"
    source: str = ""
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def n_segments(self) -> int:
        return len(self.channels) // 2

    def channel(self, name: str) -> np.ndarray:
        return self.data[:, self.channels.index(name)]

    def to_frame(self):
        import pandas as pd

        df = pd.DataFrame(self.data, columns=self.channels)
        df.insert(0, "time_ms", self.time_ms)
        return df

    def sidecar(self) -> dict[str, Any]:
        return {"fs_hz": self.fs_hz, "units": self.units, "source": self.source, **self.meta}


def write_waveform(wf: Waveform, out_dir: str | Path, stem: str = "signals", *,
                   csv: bool = True, parquet: bool = True, sidecar: bool = True) -> list[Path]:
    """Write `stem.csv`, `stem.parquet` and `stem.json` into `out_dir`, each atomically."""
    out_dir = Path(out_dir)
    df = wf.to_frame()
    written = []
    if csv:
        written.append(write_atomic(out_dir / f"{stem}.csv",
                                    lambda p: df.to_csv(p, index=False, float_format="%.10g")))
    if parquet:
        written.append(write_atomic(out_dir / f"{stem}.parquet",
                                    lambda p: df.to_parquet(p, index=False)))
    if sidecar:
        written.append(write_json_atomic(out_dir / f"{stem}.json", wf.sidecar()))
    return written
