"""Shard files: what identifies a shard, writing it, and verifying it against the spec.

A shard is `shards/shard-NNNNNN.parquet`, one row per member. Its Parquet schema metadata
holds, under `vfensemble.shard`, a JSON record of what it must be:

- `fingerprint`: the spec's (`SweepSpec.fingerprint`);
- `index` and `members` = [start, stop): the shard number and its member range;
- `rows`: stop - start;
- `content_sha256`: a checksum of the table (`content_checksum`: column names, types and
  values, independent of how Parquet encodes them).

`check_shard` accepts a file only when it reads as Parquet, carries this record, the record
matches the spec and the file name, the columns and member ids are the expected ones and
the checksum of what it holds equals the recorded one. Anything else is a `ShardDamage`
with the reason: an empty, truncated or random file, a copy of another shard, a shard of
another sweep, rows dropped, values altered after writing, or a file written without the
record.
"""

from __future__ import annotations

import hashlib
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..io import write_atomic
from .spec import SweepSpec

SHARD_DIR = "shards"
SHARD_COLUMNS = ("member", "Q_lr", "Q_ap", "Qm_lr", "Qk_lr", "Qm_ap", "Qk_ap", "label",
                 "confidence", "regime", "sustained", "f0_hz", "amplitude_cm", "f0_left_hz",
                 "f0_right_hz", "lr_ratio", "period", "diverged")
META_KEY = b"vfensemble.shard"
META_FORMAT = 1
SHARD_NAME = re.compile(r"shard-(\d{6})\.parquet")
SHARD_GLOB = "shard-*.parquet"
# atomic_path's temporary names: `.NAME.RANDOM.tmp` beside the file it writes.
TEMP_NAME = re.compile(r"\..+\.tmp")


class ShardDamage(Exception):
    """A shard file that is not the shard the spec expects (the message says why)."""


def shard_path(out: str | Path, index: int) -> Path:
    return Path(out) / SHARD_DIR / f"shard-{index:06d}.parquet"


def shard_columns(spec: SweepSpec) -> list[str]:
    """Columns of a shard, in order: member, the sweep's axes (a prior sweep: its drawn
    values), then the features (a prior sweep: then the camera observation's features)."""
    if spec.sampling == "prior":
        from ..posterior.observe import FEATURES
        from .members import PRIOR_COLUMNS

        return ["member", *PRIOR_COLUMNS, *SHARD_COLUMNS[1:], *FEATURES]
    return ["member", *(a.name for a in spec.axes), *SHARD_COLUMNS[1:]]


def content_checksum(table: Any) -> str:
    """sha256 of a pyarrow Table's column names, types and values (schema metadata and
    Parquet encoding left out, so a file and its re-encoding agree)."""
    h = hashlib.sha256()
    for name, col in zip(table.column_names, table.columns, strict=True):
        h.update(f"{name}\0{col.type}\0".encode())
        values = col.to_numpy()
        if values.dtype == object:  # strings: one separator no label contains
            h.update("\0".join(map(str, values.tolist())).encode() + b"\1")
        else:
            h.update(np.ascontiguousarray(values, values.dtype.newbyteorder("<")).tobytes())
    return h.hexdigest()


def encode_shard(spec: SweepSpec, index: int, df: Any) -> bytes:
    """The Parquet file of shard `index`'s member table `df` with its identity record, as
    bytes: made where the shard is analysed (an analysis thread, a Dask worker), so the
    process that writes the folder only writes."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.Table.from_pandas(df, preserve_index=False)
    start, stop = spec.shard_range(index)
    record = {"format": META_FORMAT, "fingerprint": spec.fingerprint, "index": index,
              "members": [start, stop], "rows": table.num_rows,
              "content_sha256": content_checksum(table)}
    meta = dict(table.schema.metadata or {})
    meta[META_KEY] = json.dumps(record).encode()
    sink = pa.BufferOutputStream()
    pq.write_table(table.replace_schema_metadata(meta), sink)
    return sink.getvalue().to_pybytes()


def write_shard(out: str | Path, index: int, parquet: bytes) -> Path:
    """Write shard `index`'s file (`encode_shard`'s bytes) atomically."""
    return write_atomic(shard_path(out, index), lambda p: p.write_bytes(parquet))


def check_shard(path: Path, spec: SweepSpec, index: int) -> Any:
    """The pyarrow Table of shard `index` read from `path`, or ShardDamage saying why it
    is not that shard of `spec`."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    if not path.is_file():
        raise ShardDamage("is not a file")
    try:
        table = pq.read_table(path)
    except (pa.ArrowException, OSError, ValueError) as exc:
        size = path.stat().st_size if path.exists() else 0
        what = "empty" if size == 0 else f"{size} bytes"
        # pyarrow's first sentence, without the path it repeats.
        cause = str(exc).splitlines()[0].split("': ", 1)[-1].split(". ", 1)[0]
        raise ShardDamage(f"not a readable Parquet file ({what}: {cause})") from None
    raw = (table.schema.metadata or {}).get(META_KEY)
    if raw is None:
        raise ShardDamage("carries no shard record (written by another tool or an older "
                          "vfensemble)")
    try:
        rec = json.loads(raw)
        fingerprint, got, members, rows, checksum = (
            rec["fingerprint"], rec["index"], rec["members"], rec["rows"], rec["content_sha256"])
    except (ValueError, KeyError, TypeError):
        raise ShardDamage("its shard record is unreadable") from None
    start, stop = spec.shard_range(index)
    if fingerprint != spec.fingerprint:
        raise ShardDamage(f"belongs to another sweep (fingerprint {str(fingerprint)[:12]}, this "
                          f"sweep is {spec.fingerprint[:12]})")
    if got != index or members != [start, stop]:
        raise ShardDamage(f"holds shard {got} (members {members}), not shard {index} "
                          f"(members [{start}, {stop}])")
    if table.num_rows != stop - start or rows != stop - start:
        raise ShardDamage(f"has {table.num_rows} rows, shard {index} has {stop - start} "
                          f"members")
    if table.column_names != shard_columns(spec):
        raise ShardDamage(f"columns {table.column_names} differ from the sweep's")
    ids = table.column("member").to_numpy()
    if not np.array_equal(ids, np.arange(start, stop)):
        raise ShardDamage(f"member ids differ from {start}..{stop - 1}")
    if content_checksum(table) != checksum:
        raise ShardDamage("its content differs from its checksum (altered after writing)")
    return table


@dataclass
class Survey:
    """What a sweep folder's files are, against its spec."""

    n_shards: int
    good: list[int] = field(default_factory=list)
    missing: list[int] = field(default_factory=list)
    damaged: list[tuple[Path, str]] = field(default_factory=list)  # including extra files
    temps: list[Path] = field(default_factory=list)

    @property
    def pending(self) -> list[int]:
        """Shards to (re)compute: missing or damaged."""
        return sorted(set(range(self.n_shards)) - set(self.good))


def extra_shard_files(out: Path, spec: SweepSpec) -> list[tuple[Path, str]]:
    """Files named like shards that are no shard of `spec`."""
    extra = []
    for p in sorted((Path(out) / SHARD_DIR).glob(SHARD_GLOB)):
        m = SHARD_NAME.fullmatch(p.name)
        if m is None:
            extra.append((p, "not a shard name (shard-NNNNNN.parquet)"))
        elif int(m.group(1)) >= spec.n_shards:
            extra.append((p, f"no shard {int(m.group(1))} in this sweep of {spec.n_shards} "
                             f"shards (0..{spec.n_shards - 1})"))
    return extra


def survey(out: str | Path, spec: SweepSpec) -> Survey:
    """Verify every shard file of the folder `out` (reads each one whole)."""
    out = Path(out)
    res = Survey(spec.n_shards)
    for i in range(spec.n_shards):
        path = shard_path(out, i)
        if not path.exists():
            res.missing.append(i)
            continue
        try:
            check_shard(path, spec, i)
            res.good.append(i)
        except ShardDamage as exc:
            res.damaged.append((path, str(exc)))
    res.damaged += extra_shard_files(out, spec)
    for folder in (out, out / SHARD_DIR):
        if folder.is_dir():
            res.temps += sorted(p for p in folder.iterdir()
                                if p.is_file() and TEMP_NAME.fullmatch(p.name))
    return res
