"""One swept quantity of a sweep (`Axis`: a parameter key, a frequency scaling Q of one fold
or an anterior/posterior gradient, with its values or range) and what its values do to the
members' parameters (`apply_axes`). `spec.py` reads axes from a spec file, `members.py`
builds a shard's members with them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.params import parse_key

Q_KEYS = {"Q_L": 0, "Q_R": 1}
AP_KEYS = {"ap": (0, 1), "ap_L": (0,), "ap_R": (1,)}


@dataclass(frozen=True)
class Axis:
    """One swept quantity: `key` (a parameter key or Q_R/Q_L/ap...), its values or range."""

    key: str
    name: str
    mode: str = "factor"  # factor | absolute | q | ap
    lo: float | None = None
    hi: float | None = None
    count: int | None = None
    values: tuple[float, ...] | None = None
    spacing: str = "linear"
    fields: tuple[str, ...] = ()

    @property
    def size(self) -> int:
        """Number of grid values (explicit values, or count), known without building them."""
        return len(self.values) if self.values is not None else int(self.count)

    def grid_value_at(self, i: np.ndarray) -> np.ndarray:
        """Grid values number `i` (0..size-1) alone: a shard of a huge axis never builds
        the whole axis. Linear: lo + i (hi - lo)/(count - 1); log: lo (hi/lo)^(i/(count - 1));
        both end exactly on hi."""
        i = np.asarray(i, dtype=np.int64)
        if self.values is not None:
            return np.asarray(self.values, dtype=np.float64)[i]
        if self.count == 1:
            return np.full(i.shape, float(self.lo))
        frac = i / (self.count - 1)
        if self.spacing == "log":
            v = self.lo * (self.hi / self.lo) ** frac
        else:
            v = self.lo + i * ((self.hi - self.lo) / (self.count - 1))
        return np.where(i == self.count - 1, float(self.hi), v)

    def grid_values(self) -> np.ndarray:
        """The values of a grid axis (explicit values, or count points in [lo, hi])."""
        return self.grid_value_at(np.arange(self.size))

    def from_unit(self, u: np.ndarray) -> np.ndarray:
        """Map quasi-random points u in [0, 1) onto the axis (a value list: pick one)."""
        u = np.asarray(u, dtype=np.float64)
        if self.values is not None:
            vals = np.asarray(self.values, dtype=np.float64)
            return vals[np.minimum((u * len(vals)).astype(np.int64), len(vals) - 1)]
        if self.spacing == "log":
            return self.lo * (self.hi / self.lo) ** u
        return self.lo + u * (self.hi - self.lo)

    def extremes(self, sampling: str) -> np.ndarray:
        """[min, max] of the axis values (lo and hi of a range: both spacings are monotone)."""
        if self.values is not None:
            return np.array([min(self.values), max(self.values)])
        if sampling == "grid" and self.count == 1:
            return np.array([self.lo, self.lo])
        return np.array([self.lo, self.hi])


def apply_axes(values: dict[str, np.ndarray], axes: tuple[Axis, ...] | list[Axis],
               points: np.ndarray, n: int) -> None:
    """Apply axis values `points` (N, len(axes)) in place to per-field arrays (N, *shape)."""
    for a, axis in enumerate(axes):
        v = np.asarray(points[:, a], dtype=np.float64)
        if axis.mode == "q":
            _apply_q(values, Q_KEYS[axis.key], v)
        elif axis.mode == "ap":
            _apply_ap(values, AP_KEYS[axis.key], axis.fields, v, n)
        else:
            name, idx = parse_key(axis.key, n, axis.name)
            sel = (slice(None),) + idx
            target = values[name][sel]
            col = v.reshape((-1,) + (1,) * (np.ndim(target) - 1))
            if axis.mode == "factor":
                values[name][sel] = target * col
            else:
                values[name][sel] = np.broadcast_to(col, np.shape(target))


def _apply_q(values: dict[str, np.ndarray], fold: int, q: np.ndarray) -> None:
    """Thesis eq. 2.18 on one fold, vectorized `params.apply_q`: masses / Q, every
    stiffness × Q, damping ratios kept (so b = 2ζ√(mk) is unchanged)."""
    q3 = q[:, None, None]
    values["m"][:, fold] /= q3
    for name in ("k", "c", "kappa"):
        values[name][:, fold] *= q3
    values["kappa_s"][:, fold] *= q[:, None]
    values["m_body"][:, fold] /= q
    values["k_body"][:, fold] *= q


def _apply_ap(values: dict[str, np.ndarray], folds: tuple[int, ...], fields: tuple[str, ...],
              g: np.ndarray, n: int) -> None:
    """Anterior/posterior gradient: segment i × g^(i/(n-1) - 1/2), dorsal/ventral = g
    (docs/model.md §5: Q^m_ap = Q^k_ap = max(g, 1/g) on a symmetric base)."""
    expo = np.arange(n) / (n - 1) - 0.5
    fac = g[:, None] ** expo[None, :]  # (N, n)
    for name in fields:
        for f in folds:
            if values[name].ndim == 4:  # (N, fold, layer, segment)
                values[name][:, f] *= fac[:, None, :]
            else:  # (N, fold, segment)
                values[name][:, f] *= fac
