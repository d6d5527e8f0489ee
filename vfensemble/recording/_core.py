"""Shared Rerun helpers: atomic `.rrd` files, bulk time series, tables, read-back."""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr

from ..errors import OutputError
from ..io import atomic_path

APP_ID = "vfensemble"

# Okabe-Ito colours: distinguishable for colour-blind readers. Left fold blue, right orange.
LEFT_RGB = (0, 114, 178)
RIGHT_RGB = (230, 159, 0)
PALETTE = [(0, 114, 178), (230, 159, 0), (0, 158, 115), (204, 121, 167), (86, 180, 233),
           (213, 94, 0), (240, 228, 66), (200, 200, 200)]  # no black: the viewer is dark


@contextmanager
def recording_file(path: str | Path, blueprint: Any = None,
                   recording_name: str | None = None) -> Iterator[rr.RecordingStream]:
    """A RecordingStream that writes `path` atomically, with `blueprint` stored in the file.

    The stream is closed (file footer written) and the file read back before the
    temporary file is moved into place, so a reader never sees a truncated recording: Rerun
    writes on its own thread and only logs a failure (a full disk), so reading back is how
    it is noticed.
    """
    with atomic_path(path) as tmp:
        rec = rr.RecordingStream(APP_ID, recording_id=str(uuid.uuid4()))
        rec.save(str(tmp), default_blueprint=blueprint)
        if recording_name:
            rec.send_recording_name(recording_name)
        try:
            yield rec
        finally:
            rec.disconnect()
        _check_written(tmp, Path(path))


def _check_written(tmp: Path, path: Path) -> None:
    """Raise unless `tmp` reads back as a whole recording (cheap: 0.04 s for 3 MB)."""
    import errno
    import warnings

    from rerun.chunk import RrdReader

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "no footer": the truncation reported below
            for _ in RrdReader(str(tmp)).stream():
                pass
    except (RuntimeError, OSError, ValueError) as exc:
        st = os.statvfs(tmp.parent)
        if st.f_bavail * st.f_frsize < FULL_DISK_BYTES:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path)) from None
        raise OutputError(f"{path}: the recording could not be written completely "
                          f"({exc})") from None


FULL_DISK_BYTES = 16 << 20  # less free space than this after a failed write: a full disk


def time_indexes(time_ms: np.ndarray) -> list[rr.TimeColumn]:
    """The two timelines of every time series: `time` (duration, s) and `sample` (index)."""
    time_ms = np.asarray(time_ms, dtype=np.float64)
    return [rr.TimeColumn("time", duration=time_ms * 1e-3),
            rr.TimeColumn("sample", sequence=np.arange(time_ms.size))]


def send_series(rec: rr.RecordingStream, entity: str, time_ms: np.ndarray,
                values: np.ndarray, names: Sequence[str],
                colors: Sequence[tuple[int, int, int]] | None = None) -> None:
    """Send `values` (samples, series) as one entity of several scalar series."""
    values = np.asarray(values, dtype=np.float64)
    if values.ndim == 1:
        values = values[:, None]
    if colors is None:
        colors = [PALETTE[i % len(PALETTE)] for i in range(values.shape[1])]
    rec.log(entity, rr.SeriesLines(names=list(names), colors=list(colors)), static=True)
    rec.send_columns(entity, indexes=time_indexes(time_ms),
                     columns=rr.Scalars.columns(scalars=values))


def markdown_table(rows: Sequence[Sequence[Any]], header: Sequence[str]) -> str:
    """A Markdown table (numbers formatted with 6 significant digits)."""
    def fmt(v: Any) -> str:
        if isinstance(v, float | np.floating):
            return f"{float(v):.6g}"
        return str(v)

    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(fmt(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)


def send_markdown(rec: rr.RecordingStream, entity: str, text: str) -> None:
    rec.log(entity, rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN), static=True)


def read_recording(path: str | Path) -> dict[str, list[Any]]:
    """Read a `.rrd` back: entity path -> list of pyarrow RecordBatches (for tests, inspect)."""
    from rerun.chunk import RrdReader

    out: dict[str, list[Any]] = {}
    for chunk in RrdReader(str(path)).stream():
        out.setdefault(str(chunk.entity_path), []).append(chunk.to_record_batch())
    return out


def inspect_recording(path: str | Path) -> dict[str, dict[str, Any]]:
    """Per entity: row count, component columns and the range of every timeline."""
    info: dict[str, dict[str, Any]] = {}
    for entity, batches in read_recording(path).items():
        if entity.startswith("/__"):
            continue
        e = info.setdefault(entity, {"rows": 0, "components": set(), "timelines": {}})
        for b in batches:
            e["rows"] += b.num_rows
            for name in b.schema.names:
                index_col = name in ("time", "sample", "log_time", "log_tick")
                if index_col or name.startswith("rerun.controls"):
                    if name in ("time", "sample") and b.num_rows:
                        col = b.column(name)
                        vals = col.cast("int64").to_numpy(zero_copy_only=False)
                        lo, hi = int(vals.min()), int(vals.max())
                        old = e["timelines"].get(name)
                        span = (min(lo, old[0]), max(hi, old[1])) if old else (lo, hi)
                        e["timelines"][name] = span
                    continue
                e["components"].add(name)
    for e in info.values():
        e["components"] = sorted(e["components"])
    return info


def read_scalars(path: str | Path, entity: str) -> tuple[np.ndarray, np.ndarray]:
    """Read a scalar series entity back: (sample index, values (samples, series))."""
    entity = entity if entity.startswith("/") else "/" + entity
    samples, values = [], []
    for b in read_recording(path).get(entity, []):
        if "Scalars:scalars" not in b.schema.names:
            continue
        samples.append(b.column("sample").to_numpy())
        col = b.column("Scalars:scalars").to_pylist()
        values.append(np.asarray(col, dtype=np.float64))
    if not samples:
        raise KeyError(f"{path}: no scalar series at {entity}")
    s = np.concatenate(samples)
    v = np.concatenate(values)
    order = np.argsort(s, kind="stable")
    return s[order], v[order]
