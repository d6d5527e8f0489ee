"""The search space of the tuning: bounded coordinates around a base parameter set, each
scaled to [0, 1] with the base at the centre (0.5).

`DIMENSIONS`: cover mass m, body-cover stiffness k, chain stiffness κ (anchors included)
and collision stiffness c per fold and segment (shared by both layers, as in Appendix A) as
log-factors in [1/2, 2] (c, κ_s in [1/3, 3]); coupling κ_s per fold and segment; a shift of
the rest positions d per fold and segment (±0.02 cm); Ps as a log-factor in [1/2, 2].
`WIDE_DIMENSIONS`: the same with d per fold, layer and segment (±0.06 cm) and the damping
ratios ζ_open in [1/2, 2] and ζ_closed in [0.4, 2.5] (factors shared by all cover masses,
as in Appendix A): the Appendix A sets differ from nominal there (P1: d_R_up,3 is 0.053 cm
past nominal, ζ_closed 0.7 against 0.4; with nominal ζ the P1 set does not vibrate).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.ensemble import Ensemble
from ..model.params import ParameterSet, column_names

# (field, kind, low, high): "log" factors on the base value, "add" shifts in cm.
DIMENSIONS = (("m", "log", 0.5, 2.0), ("k", "log", 0.5, 2.0), ("kappa", "log", 0.5, 2.0),
              ("kappa_s", "log", 1 / 3, 3.0), ("c", "log", 1 / 3, 3.0),
              ("d", "add", -0.02, 0.02), ("Ps", "log", 0.5, 2.0))
WIDE_DIMENSIONS = DIMENSIONS[:5] + (("d_layer", "add", -0.06, 0.06), ("Ps", "log", 0.5, 2.0),
                                    ("zeta_open", "log", 0.5, 2.0),
                                    ("zeta_closed", "log", 0.4, 2.5))


@dataclass(frozen=True)
class Space:
    """The bounded coordinates of the search around `base`: names (D,), bounds (D, 2)."""

    base: ParameterSet
    names: list[str]
    fields: list[str]
    kinds: list[str]
    index: list[tuple]
    lo: np.ndarray
    hi: np.ndarray

    @property
    def dim(self) -> int:
        return len(self.names)

    def ensemble(self, x: np.ndarray) -> Ensemble:
        """Members for points x (N, D) in [0, 1]^D."""
        x = np.asarray(x, dtype=np.float64)
        n_mem = x.shape[0]
        val = self.lo + (self.hi - self.lo) * x  # log-factor or shift
        fields = {f: np.repeat(np.asarray(getattr(self.base, f), dtype=np.float64)[None],
                               n_mem, axis=0) for f in set(self.fields)}
        for j, (f, kind, idx) in enumerate(zip(self.fields, self.kinds, self.index,
                                               strict=True)):
            sel = (slice(None),) + idx
            if kind == "log":
                fields[f][sel] = fields[f][sel] * np.exp(val[:, j]).reshape(
                    (-1,) + (1,) * (fields[f][sel].ndim - 1))
            else:
                fields[f][sel] = fields[f][sel] + val[:, j].reshape(
                    (-1,) + (1,) * (fields[f][sel].ndim - 1))
        b = self.base
        return Ensemble.from_arrays(b.n, b.body, b.aero, base=b, size=n_mem, **fields)


def space(base: ParameterSet, dims: tuple = DIMENSIONS) -> Space:
    """Per fold and segment coordinates of `dims` (both layers share a coordinate, except
    "d_layer": d per fold, layer and segment)."""
    n = base.n
    names, fields, kinds, index, lo, hi = [], [], [], [], [], []
    for f, kind, a, b in dims:
        # The base is the centre (0.5) of every coordinate: callers start there.
        if not np.isclose(np.log(a) + np.log(b) if kind == "log" else a + b, 0.0):
            raise ValueError(f"space: bounds of {f} ({a:g}, {b:g}) do not centre the base")
        if f in ("Ps", "zeta_open", "zeta_closed"):
            entries = [(f, ())]
        elif f == "d_layer":
            f = "d"
            entries = [(f"d_{'LR'[fo]}_{lay}_{i + 1}", (fo, li, i)) for fo in range(2)
                       for li, lay in enumerate(("lo", "up")) for i in range(n)]
        elif f == "kappa_s":
            cols = column_names("kappa_s", n)
            entries = [(cols[fo * n + i], (fo, i)) for fo in range(2) for i in range(n)]
        else:
            size = n + 1 if f == "kappa" else n
            if f == "kappa" and not np.any(np.asarray(base.kappa) > 0):
                continue  # no longitudinal chain (the n = 1 models)
            entries = [(f"{f}_{'LR'[fo]}_{i + 1}", (fo, slice(None), i))
                       for fo in range(2) for i in range(size)]
        for name, idx in entries:
            names.append(name)
            fields.append(f)
            kinds.append(kind)
            index.append(idx)
            lo.append(np.log(a) if kind == "log" else a)
            hi.append(np.log(b) if kind == "log" else b)
    return Space(base, names, fields, kinds, index, np.array(lo), np.array(hi))


def reflect(x: np.ndarray) -> np.ndarray:
    """Mirror points into [0, 1] (period 2)."""
    y = np.mod(x, 2.0)
    return np.where(y > 1.0, 2.0 - y, y)


def point_of(sp: Space, ps: ParameterSet) -> np.ndarray:
    """The coordinates (D,) of `ps` in `sp` (clipped to [0, 1]): the inverse of
    `Space.ensemble` for a set that differs from the base only along the space's
    coordinates (the first entry of a shared coordinate is read)."""
    x = np.full(sp.dim, 0.5)
    for j, (f, kind, idx) in enumerate(zip(sp.fields, sp.kinds, sp.index, strict=True)):
        b = np.asarray(getattr(sp.base, f), dtype=np.float64)[idx]
        v = np.asarray(getattr(ps, f), dtype=np.float64)[idx]
        b, v = float(np.ravel(b)[0]), float(np.ravel(v)[0])
        val = np.log(v / b) if kind == "log" else v - b
        x[j] = (val - sp.lo[j]) / (sp.hi[j] - sp.lo[j])
    return np.clip(x, 0.0, 1.0)
