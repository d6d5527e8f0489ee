"""Ensembles: a struct of arrays over members (N × parameters with a named column map).

All members of an ensemble share n, the body option and the aero option: together they
select one compiled kernel. Columns are those of `params.layout(n)` (`m_L_lo_1`, ...).
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ParameterError
from ..io import write_atomic
from .params import (
    FIELD_NAMES,
    Aero,
    Body,
    BodyDamping,
    CollisionReading,
    ParameterSet,
    factor_fields,
    field_shape,
    layout,
    validate_values,
)


class Ensemble:
    """N parameter sets of one model (same n, body, aero) as one (N, P) float64 array.

    Column j of `values` is `layout(n).columns[j]` (`m_L_lo_1`, ..., `Ps`); `ens["m"]` is
    an (N, 2, 2, n) view of the masses, and likewise for every field of `ParameterSet`
    (units as there: g, cm, ms). This is what `simulate` integrates in one launch.

    Args:
        values: (N, P) absolute values, P = `layout(n).size`.
        n: Segments per fold.
        body: "moving" or "fixed".
        aero: "global" or "segment".
        names: One name per member (default `member0`, `member1`, ...).
        validate: Check every value's range (False for values already checked).

    Raises:
        ParameterError: `values` of the wrong shape, an unknown `body` or `aero`, a name
            count that differs from N, or (with `validate`) a value out of range.
    """

    def __init__(self, values: np.ndarray, n: int, body: Body = "moving",
                 aero: Aero = "global", names: Sequence[str] | None = None,
                 validate: bool = True) -> None:
        lay = layout(n)
        values = np.ascontiguousarray(values, dtype=np.float64)
        if values.ndim != 2 or values.shape[1] != lay.size:
            raise ParameterError(
                f"ensemble: expected values of shape (N, {lay.size}) for n={n}, "
                f"got {values.shape}")
        if body not in ("moving", "fixed"):
            raise ParameterError(f"body: expected 'moving' or 'fixed', got {body!r}")
        if aero not in ("global", "segment"):
            raise ParameterError(f"aero: expected 'global' or 'segment', got {aero!r}")
        self.values = values
        self.n = n
        self.body: Body = body
        self.aero: Aero = aero
        self.layout = lay
        self.names = list(names) if names is not None else [f"member{i}" for i in
                                                            range(len(values))]
        if len(self.names) != len(values):
            raise ParameterError(f"ensemble: {len(self.names)} names for {len(values)} members")
        if validate:
            self.validate()

    def __len__(self) -> int:
        return self.values.shape[0]

    def __getitem__(self, name: str) -> np.ndarray:
        """The field `name` over members, shape (N, *field_shape) (a view)."""
        if name not in self.layout.slices:
            raise KeyError(name)
        return self.values[:, self.layout.slices[name]].reshape(
            (len(self),) + field_shape(name, self.n))

    @property
    def columns(self) -> list[str]:
        """The column names of `values`, in order."""
        return self.layout.columns

    def validate(self) -> None:
        """Raise `ParameterError` naming the first value outside its range."""
        validate_values({k: self[k] for k in FIELD_NAMES}, self.n, "ensemble")

    def member(self, i: int) -> ParameterSet:
        """Member `i` as a `ParameterSet`."""
        return ParameterSet.from_vector(self.values[i], self.n, self.body, self.aero,
                                        name=self.names[i])

    def subset(self, index: Any) -> Ensemble:
        """The members selected by `index` (an int, slice, index array or boolean mask)."""
        idx = np.arange(len(self))[index]
        return Ensemble(self.values[idx], self.n, self.body, self.aero,
                        [self.names[i] for i in np.atleast_1d(idx)], validate=False)

    def with_fields(self, **fields: np.ndarray) -> Ensemble:
        """A copy with whole fields replaced (arrays broadcast to (N, *field_shape))."""
        values = self.values.copy()
        for name, arr in fields.items():
            shape = (len(self),) + field_shape(name, self.n)
            values[:, self.layout.slices[name]] = np.broadcast_to(
                np.asarray(arr, dtype=np.float64), shape).reshape(len(self), -1)
        return Ensemble(values, self.n, self.body, self.aero, self.names)

    # -- constructors -----------------------------------------------------------------

    @classmethod
    def from_sets(cls, sets: ParameterSet | Iterable[ParameterSet]) -> Ensemble:
        """The ensemble of one or more sets, named by their names.

        Raises:
            ParameterError: No set, or sets that differ in (n, body, aero).
        """
        sets = [sets] if isinstance(sets, ParameterSet) else list(sets)
        if not sets:
            raise ParameterError("ensemble: no parameter sets given")
        first = sets[0]
        for i, s in enumerate(sets):
            if (s.n, s.body, s.aero) != (first.n, first.body, first.aero):
                raise ParameterError(
                    f"ensemble: member {i} has (n, body, aero) = {(s.n, s.body, s.aero)}, "
                    f"member 0 has {(first.n, first.body, first.aero)}")
        values = np.stack([s.to_vector() for s in sets])
        return cls(values, first.n, first.body, first.aero,
                   [s.name or f"member{i}" for i, s in enumerate(sets)], validate=False)

    @classmethod
    def from_arrays(cls, n: int, body: Body = "moving", aero: Aero = "global",
                    base: ParameterSet | None = None, size: int | None = None,
                    **fields: np.ndarray) -> Ensemble:
        """From per-field arrays of shape (N, *field shape); missing fields from `base`.

        Example: `Ensemble.from_arrays(3, base=nominal(), Ps=np.linspace(0.004, 0.012, 9))`
        gives 9 members that differ only in Ps.

        Raises:
            ParameterError: A missing field without `base`, an unknown field, or fields
                that disagree on N (give `size` when every field is a scalar).
        """
        if base is None and set(fields) != set(FIELD_NAMES):
            missing = sorted(set(FIELD_NAMES) - set(fields))
            raise ParameterError(f"ensemble: missing field {missing[0]!r} and no base set")
        sizes = {np.shape(v)[0] for v in fields.values() if np.ndim(v) > 0}
        if size is None:
            if len(sizes) != 1:
                raise ParameterError(f"ensemble: fields disagree on the member count {sizes}")
            size = sizes.pop()
        unknown = set(fields) - set(FIELD_NAMES)
        if unknown:
            raise ParameterError(f"ensemble: unknown field {sorted(unknown)[0]!r}")
        if base is not None:
            values = np.tile(base.to_vector(), (size, 1))
        else:
            values = np.zeros((size, layout(n).size))
        ens = cls(values, n, body, aero, validate=False)
        return ens.with_fields(**fields)

    @classmethod
    def from_frame(cls, df, n: int = 3, body: Body = "moving", aero: Aero = "global",
                   base: ParameterSet | None = None) -> Ensemble:
        """From a DataFrame with one column per parameter (`layout(n).columns` names:
        `m_L_lo_1`, ..., `Ps`); absent columns come from `base`. An optional `name` column
        names the members. Factor tables like subjects.csv go through `from_factors`.

        Raises:
            ParameterError: An unknown column, or a missing one without `base`.
        """
        lay = layout(n)
        cols = [c for c in df.columns if c not in ("name", "subject", "group")]
        unknown = [c for c in cols if c not in lay.columns]
        if unknown:
            raise ParameterError(f"ensemble: unknown column {unknown[0]!r}")
        if base is None:
            missing = [c for c in lay.columns if c not in df.columns]
            if missing:
                raise ParameterError(f"ensemble: missing column {missing[0]!r} and no base set")
            values = np.zeros((len(df), lay.size))
        else:
            values = np.tile(base.to_vector(), (len(df), 1))
        for c in cols:
            col = df[c].to_numpy(dtype=np.float64)
            values[:, lay.columns.index(c)] = col
        names = (df["name"].astype(str).tolist() if "name" in df.columns else None)
        return cls(values, n, body, aero, names)

    @classmethod
    def from_factors(cls, df, *, collision: CollisionReading = "k",
                     body_damping: BodyDamping = "nominal", aero: Aero = "global",
                     where: str = "factors") -> Ensemble:
        """The members of subjects.csv-style rows (`params.factor_fields`: the reading of
        docs/model.md §1, Appendix A), named by the rows' index."""
        nom, fields = factor_fields(df, collision=collision, body_damping=body_damping,
                                    aero=aero, where=where)
        n, size = 3, len(df)
        names = [str(x) for x in df.index]
        try:
            ens = cls.from_arrays(n, "moving", aero, base=nom, size=size, **fields)
        except ParameterError as exc:
            raise ParameterError(f"{where}: {exc}") from None
        ens.names = names
        return ens

    # -- tables and Parquet ---------------------------------------------------------------

    def to_frame(self):
        """A DataFrame: a `name` column, then one column per parameter."""
        import pandas as pd

        df = pd.DataFrame(self.values, columns=self.columns)
        df.insert(0, "name", self.names)
        return df

    def to_parquet(self, path: str | Path) -> Path:
        """Write atomically; n, body and aero travel in the file's schema metadata."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        table = pa.Table.from_pandas(self.to_frame(), preserve_index=False)
        meta = {**(table.schema.metadata or {}),
                b"vfensemble": json.dumps({"n": self.n, "body": self.body,
                                           "aero": self.aero}).encode()}
        table = table.replace_schema_metadata(meta)
        return write_atomic(path, lambda p: pq.write_table(table, p))

    @classmethod
    def read_parquet(cls, path: str | Path) -> Ensemble:
        """An ensemble written by `to_parquet`.

        Raises:
            ParameterError: A missing or unreadable file, or columns that are not a
                parameter table, naming the file.
        """
        import pyarrow.parquet as pq

        path = Path(path)
        try:
            table = pq.read_table(path)
        except FileNotFoundError:
            raise ParameterError(f"{path}: no such file") from None
        except Exception as exc:
            raise ParameterError(f"{path}: not a Parquet file ({exc})") from None
        raw = (table.schema.metadata or {}).get(b"vfensemble")
        opts = json.loads(raw) if raw else {"n": 3, "body": "moving", "aero": "global"}
        try:
            return cls.from_frame(table.to_pandas(), n=opts["n"], body=opts["body"],
                                  aero=opts["aero"])
        except ParameterError as exc:
            raise ParameterError(f"{path}: {exc}") from None
