"""The project's waveform format: what `simulate` writes and `analyze`, `tune` read.

A table with `time_ms` and one column per fold and segment: for the seven-mass model
(n = 3) `left_ventral, left_medial, left_dorsal, right_ventral, right_medial, right_dorsal`;
for other n `left_seg1..left_segN, right_seg1..right_segN`. Values are signed lateral edge
positions (docs/model.md §2: right fold positive), in cm or px, written as CSV and/or
Parquet, with an optional JSON sidecar `{"fs_hz", "units", "source", ...}`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import WaveformError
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
    """Edge waveforms of both folds, as `simulate` and `extract` produce them.

    Attributes:
        time_ms: Sample times (ms), (samples,), evenly spaced at 1000 / fs_hz.
        data: Signed lateral edge positions, (samples, channels), in `units`: right fold
            positive, left fold negative (docs/model.md §2).
        channels: Column names, left fold first then right, each ventral to dorsal
            (`channel_names(n)`).
        fs_hz: Sample rate (Hz).
        units: "cm", "mm" or "px".
        source: Provenance (which simulation, video or file).
        meta: Further sidecar entries (e.g. `pixel_cm`, `dt_ms`).
        path: The file it was read from, if any (errors name it).
    """

    time_ms: np.ndarray
    data: np.ndarray
    channels: list[str]
    fs_hz: float
    units: str = "cm"
    source: str = ""
    meta: dict[str, Any] = field(default_factory=dict)
    path: str = ""  # the file it was read from (errors name it; `source` is provenance)

    @property
    def n_segments(self) -> int:
        """Segments per fold (channels / 2)."""
        return len(self.channels) // 2

    def channel(self, name: str) -> np.ndarray:
        """The samples of channel `name`, (samples,)."""
        return self.data[:, self.channels.index(name)]

    def to_frame(self):
        """A DataFrame: `time_ms`, then one column per channel."""
        import pandas as pd

        df = pd.DataFrame(self.data, columns=self.channels)
        df.insert(0, "time_ms", self.time_ms)
        return df

    def sidecar(self) -> dict[str, Any]:
        """The JSON sidecar's mapping: `fs_hz`, `units`, `source` and `meta`."""
        return {"fs_hz": self.fs_hz, "units": self.units, "source": self.source, **self.meta}


def write_waveform(wf: Waveform, out_dir: str | Path, stem: str = "signals", *,
                   csv: bool = True, parquet: bool = True, sidecar: bool = True) -> list[Path]:
    """Write `stem.csv`, `stem.parquet` and `stem.json` into `out_dir`, each atomically.

    Args:
        wf: The waveform.
        out_dir: An existing folder.
        stem: File name without suffix.
        csv: Write the CSV (10 significant digits).
        parquet: Write the Parquet file.
        sidecar: Write the JSON sidecar (`Waveform.sidecar()`).

    Returns:
        The paths written, in that order.
    """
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


UNITS = ("cm", "mm", "px")
# Allowed ranges: the sample rate (Hz) a time column or sidecar may state, and the largest
# |edge position| per unit (a glottis is at most a few cm wide; a frame a few 10^4 px).
FS_RANGE_HZ = (100.0, 1e7)
EDGE_LIMIT = {"cm": 10.0, "mm": 100.0, "px": 1e5}
MIN_ROWS = 8
# Relative tolerance on the time step: CSV stores time_ms with 10 significant digits.
_DT_RTOL = 1e-4


def _fail(path: Path, msg: str) -> WaveformError:
    return WaveformError(f"{path}: {msg}")


def _expected_channels(path: Path, columns: list[str]) -> list[str]:
    """The channel list implied by the header, or a WaveformError naming the bad column."""
    data_cols = [c for c in columns if c != "time_ms"]
    if "time_ms" not in columns:
        raise _fail(path, "column time_ms, row header: missing column 'time_ms'")
    dup = sorted({c for c in columns if columns.count(c) > 1})
    if dup:
        raise _fail(path, f"column {dup[0]}, row header: duplicated column")
    if not data_cols:
        raise _fail(path, "column left_ventral, row header: no signal columns "
                          "(expected left_*/right_* per segment)")
    named = any(c.split("_", 1)[-1] in SEGMENTS_3 for c in data_cols)
    if named:
        n = 3
    else:
        segs = [c.split("_seg", 1)[-1] for c in data_cols if "_seg" in c]
        n = max((int(s) for s in segs if s.isdigit()), default=0)
        if n == 3:  # three segments are called ventral/medial/dorsal
            bad = next(c for c in data_cols if "_seg" in c)
            raise _fail(path, f"column {bad}, row header: unknown column (three segments "
                              "are named left_ventral..right_dorsal)")
    expected = channel_names(n) if n > 0 else []
    for c in data_cols:
        if c not in expected:
            raise _fail(path, f"column {c}, row header: unknown column (expected time_ms and "
                              f"{', '.join(expected) or 'left_*/right_* channels'})")
    for c in expected:
        if c not in data_cols:
            raise _fail(path, f"column {c}, row header: missing column")
    return expected


def _read_sidecar(path: Path) -> dict[str, Any]:
    """The sidecar beside `path`, its `fs_hz` (a number in FS_RANGE_HZ) and `units` (one of
    UNITS) checked; every error names the waveform file and the sidecar."""
    import json

    side = path.with_suffix(".json")
    if not side.exists():
        return {}

    def bad(msg: str) -> WaveformError:
        return WaveformError(f"{path}: sidecar {side}: {msg}")

    try:
        meta = json.loads(side.read_text())
    except (OSError, ValueError) as exc:
        raise bad(f"not readable JSON ({' '.join(str(exc).split())})") from None
    if not isinstance(meta, dict):
        raise bad("must be a JSON object")
    if "fs_hz" in meta:
        fs = meta["fs_hz"]
        lo, hi = FS_RANGE_HZ
        if isinstance(fs, bool) or not isinstance(fs, int | float):
            raise bad(f"fs_hz = {json.dumps(fs)} must be a number (Hz)")
        if not (np.isfinite(fs) and lo <= fs <= hi):
            raise bad(f"fs_hz = {fs:g} is outside the allowed range {lo:g}..{hi:g} Hz")
    if "units" in meta and meta["units"] not in UNITS:
        raise bad(f"units = {json.dumps(meta['units'])} (expected one of {', '.join(UNITS)})")
    if "source" in meta and not isinstance(meta["source"], str):
        raise bad(f"source = {json.dumps(meta['source'])[:40]} must be a string")
    return meta


def read_waveform(path: str | Path, *, constant_ok: bool = False) -> Waveform:
    """Read and validate a waveform file (`.csv` or `.parquet`, plus an optional `.json`
    sidecar beside it with `fs_hz`, `units` (cm, mm or px) and `source`).

    Validation, each failure a `WaveformError` naming file, column and
    row (rows count data rows from 1, the header excluded): missing or unknown columns,
    non-numeric, NaN or infinite values, non-monotonic or uneven time (relative tolerance
    1e-4 on the step), a sidecar `fs_hz` that disagrees with the time column, a constant
    signal (with `constant_ok`, only when every channel is constant: a real clip's edge may
    not move), fewer than MIN_ROWS rows, a sample rate outside FS_RANGE_HZ, an edge beyond
    EDGE_LIMIT, a sidecar `fs_hz` that is not a number. How many cycles the file holds is
    the caller's question (`analysis.f0.require_cycles`): a format does not analyse.

    Args:
        path: A `.csv` or `.parquet` file with `time_ms` and the channel columns.
        constant_ok: Accept constant channels as long as one channel moves.

    Returns:
        The waveform, with `path` set.

    Raises:
        WaveformError: Any of the failures above, in one line naming file, column and row.
    """
    import pandas as pd

    path = Path(path)
    if not path.exists():
        raise WaveformError(f"{path}: no such file")
    suffix = path.suffix.lower()
    try:
        if suffix == ".csv":
            df = pd.read_csv(path)
        elif suffix == ".parquet":
            df = pd.read_parquet(path)
        else:
            raise WaveformError(f"{path}: unknown waveform format '{suffix}' "
                                "(expected .csv or .parquet)")
    except WaveformError:
        raise
    except Exception as exc:  # pandas/pyarrow raise many types for unreadable files
        raise WaveformError(f"{path}: cannot read ({type(exc).__name__}: {exc})") from None
    columns = [str(c) for c in df.columns]
    channels = _expected_channels(path, columns)
    if len(df) < MIN_ROWS:
        raise _fail(path, f"column time_ms, row {len(df)}: only {len(df)} rows (need at least "
                          f"{MIN_ROWS})")
    arrays = {}
    for c in ["time_ms"] + channels:
        raw = df[c]
        vals = pd.to_numeric(raw, errors="coerce").to_numpy(dtype=np.float64)
        bad = np.flatnonzero(~np.isfinite(vals))
        if bad.size:
            i = int(bad[0])
            what = raw.iloc[i]
            kind = ("not a number" if pd.isna(vals[i]) and not _is_nan_literal(what)
                    else "NaN" if np.isnan(vals[i]) else "infinite")
            shown = what if isinstance(what, str) else f"{float(what):g}"
            raise _fail(path, f"column {c}, row {i + 1}: {kind} value {shown!r}")
        arrays[c] = vals
    t = arrays["time_ms"]
    dt = np.diff(t)
    nonmono = np.flatnonzero(dt <= 0)
    if nonmono.size:
        i = int(nonmono[0]) + 1
        raise _fail(path, f"column time_ms, row {i + 1}: time not increasing "
                          f"({t[i - 1]:g} then {t[i]:g})")
    step = float(np.median(dt))
    uneven = np.flatnonzero(np.abs(dt - step) > _DT_RTOL * step)
    if uneven.size:
        i = int(uneven[0]) + 1
        raise _fail(path, f"column time_ms, row {i + 1}: uneven time step {dt[i - 1]:g} ms "
                          f"(median {step:g} ms)")
    meta = _read_sidecar(path)
    fs_time = 1000.0 / step
    if not FS_RANGE_HZ[0] <= fs_time <= FS_RANGE_HZ[1]:
        raise _fail(path, f"column time_ms: time step {step:g} ms is a sample rate of "
                          f"{fs_time:.4g} Hz, outside the allowed range {FS_RANGE_HZ[0]:g}.."
                          f"{FS_RANGE_HZ[1]:g} Hz")
    fs_hz = float(meta.get("fs_hz", fs_time))
    if abs(fs_hz - fs_time) > 1e-3 * fs_time:
        raise WaveformError(f"{path}: sidecar {path.with_suffix('.json')}: fs_hz = {fs_hz:g} "
                            f"disagrees with the time column ({fs_time:.6g} Hz)")
    units = str(meta.get("units", "cm"))
    data = np.stack([arrays[c] for c in channels], axis=1)
    limit = EDGE_LIMIT[units]
    big = np.argwhere(np.abs(data) > limit)
    if big.size:
        r, c = (int(v) for v in big[0])
        raise _fail(path, f"column {channels[c]}, row {r + 1}: edge position {data[r, c]:g} "
                          f"{units} is outside the allowed range |x| <= {limit:g} {units}")
    ptp = np.ptp(data, axis=0)
    scale = np.maximum(np.abs(data).max(axis=0), 1e-300)
    flat = np.flatnonzero(ptp <= 1e-12 * scale)
    if flat.size and not (constant_ok and flat.size < len(channels)):
        c = channels[int(flat[0])]
        value = float(data[0, flat[0]])
        raise _fail(path, f"column {c}, rows 1-{len(t)}: constant signal ({value:g})")
    extra = {k: v for k, v in meta.items() if k not in ("fs_hz", "units", "source")}
    return Waveform(time_ms=t, data=data, channels=channels, fs_hz=fs_hz, units=units,
                    source=str(meta.get("source", str(path))), meta=extra, path=str(path))


def _is_nan_literal(v: Any) -> bool:
    return isinstance(v, float) or (isinstance(v, str) and v.strip().lower() == "nan")
