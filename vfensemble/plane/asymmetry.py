"""Asymmetry factors of the (Q_lr, Q_ap) plane (docs/model.md, eqs. 5.11-5.14).

Computed on absolute cover masses m and body-cover stiffnesses k, indexed
[..., fold α, layer β, segment i] (fold 0 left, 1 right; segment 0 ventral):

    Q^m_lr = max_α Σ_{β,i} m^α_βi / min_α Σ_{β,i} m^α_βi          (eq. 5.11; k: eq. 5.12)
    Q^m_ap = max_{α,β} [ max_i m^α_βi / min_i m^α_βi ]             (eq. 5.13; k likewise)
    Q_lr = max(Q^m_lr, Q^k_lr),  Q_ap = max(Q^m_ap, Q^k_ap)        (eq. 5.14; both >= 1)

Every function broadcasts over leading axes, so one call handles a single set (2, 2, n),
an ensemble (N, 2, 2, n) or any stack of them; it is pure numpy on arrays.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import ParameterError

#: Keys of `asymmetry_factors`, the column names of vfensemble/data/wei2012/table_5_1.csv.
FACTOR_NAMES = ("Qm_lr", "Qk_lr", "Q_lr", "Qm_ap", "Qk_ap", "Q_ap")


def lr_factor(x: np.ndarray) -> np.ndarray:
    """Left/right factor of eq. 5.11/5.12: ratio of the folds' sums over layers and segments.

    `x` has shape (..., 2, 2, n), positive; returns shape (...), >= 1.
    """
    x = np.asarray(x, dtype=np.float64)
    per_fold = _reduce_small_axes(np.add, x.reshape(x.shape[:-2] + (-1,)))  # (..., 2)
    return np.maximum(per_fold[..., 0], per_fold[..., 1]) / np.minimum(
        per_fold[..., 0], per_fold[..., 1])


def right_over_left(x: np.ndarray) -> np.ndarray:
    """Σ x^R / Σ x^L over layers and segments, (..., 2, 2, n) → (...): the side that Q_lr's
    max/min (eqs. 5.11-5.12) hides; above 1 where the right fold has more."""
    x = np.asarray(x, dtype=np.float64)
    per_fold = _reduce_small_axes(np.add, x.reshape(x.shape[:-2] + (-1,)))  # (..., 2)
    return per_fold[..., 1] / per_fold[..., 0]


def fold_sides(m: np.ndarray, k: np.ndarray) -> dict[str, np.ndarray]:
    """Signed left/right ratios: `m_right_over_left`, `k_right_over_left` (masses in g,
    stiffnesses in g/ms²; shapes (..., 2, 2, n) → (...))."""
    return {"m_right_over_left": right_over_left(_check("m", m)),
            "k_right_over_left": right_over_left(_check("k", k))}


def ap_factor(x: np.ndarray) -> np.ndarray:
    """Anterior/posterior factor of eq. 5.13: the largest max_i/min_i over folds and layers.

    `x` has shape (..., 2, 2, n), positive; returns shape (...), >= 1 (1 when n = 1).
    """
    x = np.asarray(x, dtype=np.float64)
    per_layer = _reduce_small_axes(np.maximum, x) / _reduce_small_axes(np.minimum, x)
    return _reduce_small_axes(np.maximum, per_layer.reshape(per_layer.shape[:-2] + (-1,)))


def factors_from_arrays(m: np.ndarray, k: np.ndarray) -> dict[str, np.ndarray]:
    """All six factors (FACTOR_NAMES) from masses m (g) and stiffnesses k (g/ms²).

    Both of shape (..., 2, 2, n); the result values have shape (...).
    """
    m = _check("m", m)
    k = _check("k", k)
    if m.shape != k.shape:
        raise ParameterError(f"asymmetry: m has shape {m.shape} but k has {k.shape}")
    out = {"Qm_lr": lr_factor(m), "Qk_lr": lr_factor(k)}
    out["Q_lr"] = np.maximum(out["Qm_lr"], out["Qk_lr"])
    out["Qm_ap"] = ap_factor(m)
    out["Qk_ap"] = ap_factor(k)
    out["Q_ap"] = np.maximum(out["Qm_ap"], out["Qk_ap"])
    return {name: out[name] for name in FACTOR_NAMES}


def asymmetry_factors(source: Any) -> dict[str, np.ndarray]:
    """The six asymmetry factors of docs/model.md, eqs. 5.11-5.14.

    Args:
        source: A `ParameterSet`, an `Ensemble`, or anything with `m` and `k` items or
            attributes of shape (..., 2, 2, n) (absolute cover masses and body-cover
            stiffnesses, indexed fold, layer, segment).

    Returns:
        `Qm_lr`, `Qk_lr`, `Q_lr`, `Qm_ap`, `Qk_ap`, `Q_ap` (dimensionless, >= 1): 0-d
        arrays for a `ParameterSet` (use float()), (N,) for an `Ensemble` of N members,
        the leading shape of `m` otherwise.

    Raises:
        ParameterError: A source without `m` and `k`, or values that are not positive.
    """
    if hasattr(source, "m") and hasattr(source, "k") and not isinstance(source, dict):
        return factors_from_arrays(source.m, source.k)
    try:
        m, k = source["m"], source["k"]
    except (KeyError, TypeError, IndexError):
        raise ParameterError(
            f"asymmetry: expected a ParameterSet, an Ensemble or a mapping with 'm' and "
            f"'k', got {type(source).__name__}") from None
    return factors_from_arrays(m, k)


def factor_rows(sets: Any, names: list[str] | None = None) -> list[dict[str, Any]]:
    """One dict per set: `name` plus the six factors as floats (for tables and JSON)."""
    from ..model.params import ParameterSet, as_list

    if isinstance(sets, ParameterSet) or isinstance(sets, list | tuple):
        sets = as_list(sets)
        names = names or [s.name for s in sets]
        rows = [{k: float(v) for k, v in asymmetry_factors(s).items()} for s in sets]
    else:  # an Ensemble: vectorized
        q = asymmetry_factors(sets)
        names = names or list(sets.names)
        rows = [{k: float(q[k][i]) for k in FACTOR_NAMES} for i in range(len(names))]
    return [{"name": name, **row} for name, row in zip(names, rows, strict=True)]


def _reduce_small_axes(ufunc: np.ufunc, x: np.ndarray) -> np.ndarray:
    """`ufunc.reduce` over the last axis, as a loop over its few entries: numpy's reductions
    over a short, strided last axis are 3-5x slower for 10^6 ensemble members."""
    out = x[..., 0].copy()
    for i in range(1, x.shape[-1]):
        ufunc(out, x[..., i], out=out)
    return out


def _check(name: str, x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    if x.ndim < 3 or x.shape[-3:-1] != (2, 2) or x.shape[-1] < 1:
        raise ParameterError(f"asymmetry: {name} must have shape (..., 2, 2, n), "
                             f"got {x.shape}")
    bad = ~(np.isfinite(x) & (x > 0))
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ParameterError(f"asymmetry: {name}{list(idx)} = {x[idx]!r} must be a positive "
                             f"finite number")
    return x
