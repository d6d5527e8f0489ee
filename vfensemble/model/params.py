"""Parameter sets of the segmented body-cover family (docs/model.md §1).

A `ParameterSet` holds absolute values per fold (0 = left, 1 = right) × layer (0 = lower,
1 = upper) × segment (0 = ventral/anterior ... n-1 = dorsal/posterior), in g, cm, ms.
Damping is stored as damping ratios (docs/model.md, eqs. 4.2-4.4): b = 2 ζ √(m k), with ζ_open while
the segment's gap is open and ζ_closed while it is closed. A set given with explicit damping
coefficients b is converted to the equivalent ratios (ζ_open = ζ_closed, no switching); when
such a set's m or k is scaled later, b follows as √(m k).

Constructors: `nominal()` (thesis eq. 3.10), `subject(id)` (Appendix A, `vfensemble/data/wei2012`),
`preset(name)` (the classic models), `load_toml(path)`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from ..data import DATA
from ..errors import ParameterError

Body = Literal["moving", "fixed"]
Aero = Literal["global", "segment"]

FOLD_KEYS = ("L", "R")
LAYER_KEYS = ("lo", "up")
DATASETS = DATA  # shipped data (vfensemble/data), read through importlib.resources
SUBJECTS_CSV = DATASETS / "wei2012" / "subjects.csv"

# Field name -> (axes, constraint). Axes: "f" fold, "l" layer, "s" segment, "j" chain spring
# (n + 1 of them, anchors included). Constraint: "pos" > 0, "nonneg" >= 0, "any" finite.
FIELDS: dict[str, tuple[str, str, str]] = {
    "m": ("fls", "pos", "cover mass (g)"),
    "k": ("fls", "pos", "body-cover stiffness (g/ms^2)"),
    "kappa_s": ("fs", "nonneg", "lower-upper coupling stiffness (g/ms^2)"),
    "kappa": ("flj", "nonneg", "longitudinal chain stiffness, anchors included (g/ms^2)"),
    "c": ("fls", "nonneg", "collision stiffness (g/ms^2)"),
    "d": ("fls", "any", "rest position from the glottal axis (cm)"),
    "zeta_open": ("fls", "nonneg", "cover damping ratio while open"),
    "zeta_closed": ("fls", "nonneg", "cover damping ratio while closed"),
    "m_body": ("f", "pos", "body mass (g)"),
    "k_body": ("f", "pos", "body stiffness (g/ms^2)"),
    "zeta_body": ("f", "nonneg", "body damping ratio"),
    "L": ("s", "pos", "segment length along the glottis (cm)"),
    "w": ("s", "pos", "lower-mass depth in the flow direction (cm)"),
    "Ps": ("", "nonneg", "subglottal pressure (g/(cm ms^2))"),
}
FIELD_NAMES = tuple(FIELDS)

# Physical ranges of what a user writes (g, cm, ms): field -> (refused beyond, unusual beyond),
# each a bound on |value|. The refusal bounds lie far outside every shipped set (presets and
# the 14 Wei subjects: m <= 0.125 g, k <= 0.08, c <= 0.24 g/ms^2, |d| <= 0.104 cm,
# zeta <= 2.2, L <= 1.4 cm, Ps <= 0.015 g/(cm ms^2)); the warning bounds a few times outside.
PLAUSIBLE: dict[str, tuple[float, float]] = {
    "m": (10.0, 0.5),
    "k": (10.0, 0.5),
    "kappa_s": (10.0, 0.5),
    "kappa": (10.0, 0.5),
    "c": (100.0, 2.0),
    "d": (1.0, 0.3),            # a rest half-opening of 1 cm is wider than any larynx
    "zeta_open": (20.0, 5.0),
    "zeta_closed": (20.0, 5.0),
    "m_body": (100.0, 5.0),
    "k_body": (1000.0, 10.0),
    "zeta_body": (20.0, 5.0),
    "L": (5.0, 2.5),            # segment length; an adult glottis is 1-2.5 cm long
    "w": (2.0, 0.6),
    "Ps": (0.2, 0.05),          # 0.2 g/(cm ms^2) = 20 kPa, beyond any expiratory effort
}
MAX_SEGMENTS = 64  # n: the kernel unrolls 4(2n + 1) states; beyond this it compiles for minutes


def field_shape(name: str, n: int) -> tuple[int, ...]:
    sizes = {"f": 2, "l": 2, "s": n, "j": n + 1}
    return tuple(sizes[a] for a in FIELDS[name][0])


def column_names(name: str, n: int) -> list[str]:
    """Flat column names of a field, e.g. `m_L_lo_1`, `kappa_R_up_4`, `L_2`, `Ps`."""
    axes = FIELDS[name][0]
    labels: list[list[str]] = []
    for a in axes:
        if a == "f":
            labels.append(list(FOLD_KEYS))
        elif a == "l":
            labels.append(list(LAYER_KEYS))
        elif a == "s":
            labels.append([str(i + 1) for i in range(n)])
        else:
            labels.append([str(j + 1) for j in range(n + 1)])
    if not labels:
        return [name]
    names = [name]
    for lab in labels:
        names = [f"{p}_{x}" for p in names for x in lab]
    return names


@dataclass(frozen=True, eq=False)
class ParameterSet:
    """One parameter set of the n-segment body-cover family (docs/model.md, eqs. 3.1-3.5).

    Absolute values in g, cm and ms; arrays are indexed [fold, layer, segment] with fold 0
    left, 1 right, layer 0 lower, 1 upper, segment 0 ventral (anterior) ... n-1 dorsal.
    The instance is frozen and every array read-only; `replace`, `scaled` and `mirrored`
    return validated copies. Build one with `nominal`, `subject`, `preset` or `load_toml`.

    Attributes:
        m: Cover masses (g), shape (2, 2, n).
        k: Body-cover stiffnesses (g/ms²), (2, 2, n).
        kappa_s: Lower-upper coupling stiffnesses κ_s (g/ms²), (2, n).
        kappa: Longitudinal chain stiffnesses κ (g/ms²), (2, 2, n + 1): index 0 ties
            segment 1 to the anterior cartilage, index n segment n to the posterior one.
        c: Collision stiffnesses (g/ms²), (2, 2, n).
        d: Rest positions from the glottal axis (cm), (2, 2, n); negative rests across it.
        zeta_open: Cover damping ratios while the segment is open (eqs. 4.2-4.3), (2, 2, n).
        zeta_closed: Cover damping ratios while it is closed (eqs. 4.2-4.3), (2, 2, n).
        m_body: Body masses (g), (2,).
        k_body: Body stiffnesses (g/ms²), (2,).
        zeta_body: Body damping ratios ζ2 (eq. 4.4), (2,).
        L: Segment lengths along the glottis (cm), (n,).
        w: Lower-mass depths in the flow direction (cm), (n,).
        Ps: Subglottal pressure (g/(cm·ms²); 0.008 = 800 Pa).
        body: "moving" (body-cover) or "fixed" (x_B ≡ 0: two-mass, multi-mass).
        aero: "global" (one pressure, eqs. 3.6-3.8) or "segment" (one per segment).
        name: A label carried into outputs.
        meta: Provenance (subject id, reading options); not part of the model.

    Raises:
        ParameterError: A field of the wrong shape, a non-finite or out-of-range value, or
            an unknown `body` or `aero`, named with its value.
    """

    m: np.ndarray
    k: np.ndarray
    kappa_s: np.ndarray
    kappa: np.ndarray
    c: np.ndarray
    d: np.ndarray
    zeta_open: np.ndarray
    zeta_closed: np.ndarray
    m_body: np.ndarray
    k_body: np.ndarray
    zeta_body: np.ndarray
    L: np.ndarray
    w: np.ndarray
    Ps: float
    body: Body = "moving"
    aero: Aero = "global"
    name: str = ""
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = np.asarray(self.m).shape[-1] if np.ndim(self.m) == 3 else 0
        if n < 1:
            raise ParameterError(
                f"m: expected shape (2, 2, n) with n >= 1 segments, got {np.shape(self.m)}")
        for name in FIELD_NAMES:
            value = getattr(self, name)
            arr = np.array(value, dtype=np.float64)
            want = field_shape(name, n)
            if arr.shape != want:
                raise ParameterError(f"{name}: expected shape {want} for n={n}, got {arr.shape}")
            arr.setflags(write=False)
            object.__setattr__(self, name, float(arr) if name == "Ps" else arr)
        if self.body not in ("moving", "fixed"):
            raise ParameterError(f"body: expected 'moving' or 'fixed', got {self.body!r}")
        if self.aero not in ("global", "segment"):
            raise ParameterError(f"aero: expected 'global' or 'segment', got {self.aero!r}")
        validate_values({k: np.asarray(getattr(self, k)) for k in FIELD_NAMES}, n, self.name)

    @property
    def n(self) -> int:
        """Number of longitudinal segments (3 for the seven-mass model)."""
        return self.m.shape[-1]

    @property
    def b_open(self) -> np.ndarray:
        """Cover damping (g/ms) while open, b = 2 ζ_open √(m k) (docs/model.md, eq. 4.2)."""
        return 2.0 * self.zeta_open * np.sqrt(self.m * self.k)

    @property
    def b_closed(self) -> np.ndarray:
        """Cover damping (g/ms) while closed, b = 2 ζ_closed √(m k) (docs/model.md, eq. 4.3)."""
        return 2.0 * self.zeta_closed * np.sqrt(self.m * self.k)

    @property
    def b_body(self) -> np.ndarray:
        """Body damping (g/ms), b_B = 2 ζ2 √(m_B k_B) (docs/model.md, eq. 4.4)."""
        return 2.0 * self.zeta_body * np.sqrt(self.m_body * self.k_body)

    def replace(self, **changes: Any) -> ParameterSet:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def scaled(self, **factors: Any) -> ParameterSet:
        """A copy with fields multiplied by factors (broadcast over the field's shape)."""
        changes = {k: np.asarray(getattr(self, k)) * np.asarray(v, dtype=np.float64)
                   for k, v in factors.items()}
        return self.replace(**changes)

    def mirrored(self) -> ParameterSet:
        """Left and right folds swapped."""
        changes = {k: np.asarray(getattr(self, k))[::-1].copy()
                   for k in FIELD_NAMES if FIELDS[k][0].startswith("f")}
        return self.replace(**changes)

    def to_vector(self) -> np.ndarray:
        """The flat float64 vector in the column order of `layout(n)`."""
        return np.concatenate([np.ravel(getattr(self, k)) for k in FIELD_NAMES])

    @classmethod
    def from_vector(cls, vec: np.ndarray, n: int, body: Body = "moving",
                    aero: Aero = "global", name: str = "") -> ParameterSet:
        """The set whose `to_vector()` is `vec` (column order of `layout(n)`).

        Raises:
            ParameterError: `vec` does not hold `layout(n).size` values.
        """
        lay = layout(n)
        vec = np.asarray(vec, dtype=np.float64)
        if vec.shape != (lay.size,):
            raise ParameterError(f"vector: expected {lay.size} values for n={n}, got {vec.shape}")
        kw = {k: vec[lay.slices[k]].reshape(field_shape(k, n)) for k in FIELD_NAMES}
        kw["Ps"] = float(kw["Ps"])
        return cls(**kw, body=body, aero=aero, name=name)

    def to_dict(self) -> dict[str, Any]:
        """Nested lists per field plus options: JSON- and TOML-friendly."""
        d: dict[str, Any] = {k: np.asarray(getattr(self, k)).tolist() for k in FIELD_NAMES}
        d["Ps"] = self.Ps
        return {"name": self.name, "n": self.n, "body": self.body, "aero": self.aero, **d}

    def flat(self) -> dict[str, float]:
        """Flat column -> value mapping (`m_L_lo_1`, ..., `Ps`)."""
        return dict(zip(layout(self.n).columns, self.to_vector().tolist(), strict=True))


@dataclass(frozen=True)
class Layout:
    """Column map of the flat parameter vector for n segments."""

    n: int
    slices: dict[str, slice]
    columns: list[str]

    @property
    def size(self) -> int:
        return len(self.columns)


_LAYOUTS: dict[int, Layout] = {}


def check_plausible(ps: ParameterSet, where: str = "") -> None:
    """Refuse a set that cannot be a larynx (a value beyond `PLAUSIBLE`'s first bound, a
    ParameterError naming field, column and value) and warn (`VfWarning`) on the first value
    that is merely unusual (beyond the second bound)."""
    import warnings

    from ..errors import VfWarning

    prefix = f"{where}: " if where else ""
    unusual = None
    for name, (hard, usual) in PLAUSIBLE.items():
        arr = np.abs(np.atleast_1d(np.asarray(getattr(ps, name), dtype=np.float64)))
        flat = arr.ravel()
        i = int(np.argmax(flat))
        if flat[i] > hard:
            col = column_names(name, ps.n)[i]
            value = float(np.ravel(getattr(ps, name))[i])
            raise ParameterError(f"{prefix}{col} = {value:g} is outside the physical range "
                                 f"|{name}| <= {hard:g} ({FIELDS[name][2]})")
        if unusual is None and flat[i] > usual:
            unusual = (column_names(name, ps.n)[i], float(np.ravel(getattr(ps, name))[i]),
                       name, usual)
    if unusual is not None:
        col, value, name, usual = unusual
        warnings.warn(f"{prefix}{col} = {value:g} is unusual (|{name}| > {usual:g}, "
                      f"{FIELDS[name][2]})", VfWarning, stacklevel=2)


def layout(n: int) -> Layout:
    if n < 1:
        raise ParameterError(f"n: the number of segments must be >= 1, got {n}")
    if n not in _LAYOUTS:
        slices, columns, start = {}, [], 0
        for name in FIELD_NAMES:
            size = int(np.prod(field_shape(name, n), dtype=int))
            slices[name] = slice(start, start + size)
            columns += column_names(name, n)
            start += size
        _LAYOUTS[n] = Layout(n, slices, columns)
    return _LAYOUTS[n]


def validate_values(values: dict[str, np.ndarray], n: int, where: str = "") -> None:
    """Raise ParameterError naming the first bad field, column and value.

    `values[field]` has shape `(..., *field_shape)`: a leading member axis is allowed.
    """
    prefix = f"{where}: " if where else ""
    for name in FIELD_NAMES:
        arr = np.asarray(values[name], dtype=np.float64)
        constraint = FIELDS[name][1]
        bad = ~np.isfinite(arr)
        what = "must be finite"
        if not bad.any():
            if constraint == "pos":
                bad, what = arr <= 0, "must be > 0"
            elif constraint == "nonneg":
                bad, what = arr < 0, "must be >= 0"
        if bad.any():
            idx = np.argwhere(np.atleast_1d(bad))[0]
            shape = field_shape(name, n)
            lead = idx[: len(idx) - len(shape)] if len(idx) > len(shape) else ()
            inner = idx[len(idx) - len(shape):] if shape else ()
            flat_i = int(np.ravel_multi_index(tuple(inner), shape)) if shape else 0
            col = column_names(name, n)[flat_i]
            member = f"member {int(lead[0])}: " if len(lead) else ""
            val = float(np.atleast_1d(arr)[tuple(idx)])
            raise ParameterError(f"{prefix}{member}{col} = {val:g} {what} ({FIELDS[name][2]})")


# --------------------------------------------------------------------------------------
# Nominal set (thesis eq. 3.10) and presets
# --------------------------------------------------------------------------------------

NOMINAL_M = 0.0033
NOMINAL_K = (0.0017, 0.0012)  # lower, upper (g/ms^2)
NOMINAL_B = (1.9e-3, 1.6e-3)  # lower, upper (g/ms)
NOMINAL_KAPPA_S = 0.00067
NOMINAL_KAPPA = (0.0083, 0.0058)
NOMINAL_D = ((0.0045, 0.018, 0.032), (0.00447, 0.0179, 0.0313))
NOMINAL_M_BODY, NOMINAL_K_BODY, NOMINAL_B_BODY = 0.05, 0.1, 0.0283
NOMINAL_PS = 0.008


def _per_layer(lo: float, up: float, n: int) -> np.ndarray:
    """(2 folds, 2 layers, n) array with one value per layer."""
    return np.broadcast_to(np.array([lo, up])[None, :, None], (2, 2, n)).copy()


def zeta_from_b(b: np.ndarray, m: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Damping ratio equivalent to a damping coefficient: ζ = b / (2 √(m k))."""
    return np.asarray(b) / (2.0 * np.sqrt(np.asarray(m) * np.asarray(k)))


def nominal(aero: Aero = "global", body: Body = "moving") -> ParameterSet:
    """Wei's seven-mass nominal set (docs/model.md, eq. 3.10, after Story & Titze 1995).

    Damping is given there as coefficients (b_lo 1.9e-3, b_up 1.6e-3, b_B 0.0283 g/ms),
    i.e. ζ ≈ 0.4 for the cover and ζ2 ≈ 0.2 for the body, without open/closed switching.
    Collision stiffness c = 3 k of each layer.

    Args:
        aero: The pressure model, "global" or "segment" (docs/model.md, eqs. 3.6-3.8).
        body: "moving" (the seven-mass model) or "fixed" (the multi-mass model).

    Returns:
        The set, n = 3 segments, named "nominal".
    """
    n = 3
    m = np.full((2, 2, n), NOMINAL_M)
    k = _per_layer(*NOMINAL_K, n)
    zeta = zeta_from_b(_per_layer(*NOMINAL_B, n), m, k)
    m_body = np.full(2, NOMINAL_M_BODY)
    k_body = np.full(2, NOMINAL_K_BODY)
    return ParameterSet(
        m=m, k=k, kappa_s=np.full((2, n), NOMINAL_KAPPA_S),
        kappa=_per_layer(*NOMINAL_KAPPA, n + 1), c=3.0 * k,
        d=np.broadcast_to(np.array(NOMINAL_D), (2, 2, n)).copy(),
        zeta_open=zeta, zeta_closed=zeta.copy(),
        m_body=m_body, k_body=k_body,
        zeta_body=zeta_from_b(np.full(2, NOMINAL_B_BODY), m_body, k_body),
        L=np.full(n, 0.4), w=np.full(n, 0.15), Ps=NOMINAL_PS,
        body=body, aero=aero, name="nominal",
    )


def apply_q(ps: ParameterSet, q_right: float = 1.0, q_left: float = 1.0) -> ParameterSet:
    """Frequency-scaling asymmetry of docs/model.md, eq. 2.18 (Steinecke & Herzel 1995).

    Every mass of fold α is divided by Q_α and every stiffness (k, κ_s, κ, c, k_B)
    multiplied by it, so the fold's natural frequencies scale by Q_α; damping ratios are
    kept, hence b = 2ζ√(mk) is unchanged, as in the paper's constant r.

    Args:
        ps: The set to detune.
        q_right: Q of the right fold (> 0; 1 leaves it unchanged).
        q_left: Q of the left fold (> 0).

    Returns:
        A new set; `meta` records both factors.

    Raises:
        ParameterError: A factor that is not a finite number > 0.
    """
    for q, name in ((q_right, "q_right"), (q_left, "q_left")):
        if not (math.isfinite(q) and q > 0):
            raise ParameterError(f"{name} = {q!r} must be a finite number > 0")
    qf = np.array([q_left, q_right])
    f3 = qf[:, None, None]
    return ps.replace(
        m=ps.m / f3, k=ps.k * f3, c=ps.c * f3, kappa=ps.kappa * f3,
        kappa_s=ps.kappa_s * qf[:, None], m_body=ps.m_body / qf, k_body=ps.k_body * qf,
        meta={**ps.meta, "q_right": q_right, "q_left": q_left},
    )


def two_mass(q: float = 1.0, Ps: float = 0.008, aero: Aero = "global", *,
             collision: Literal["paper", "c-g"] = "paper") -> ParameterSet:
    """Asymmetric two-mass model of Steinecke & Herzel (1995, JASA 97:1874), n = 1, body fixed.

    Their equations, term by term in the family's form (docs/model.md §1):
    - masses m1 0.125 g, m2 0.025 g; springs k1 0.08, k2 0.008 g/ms^2 to the (fixed) body;
      coupling k_c 0.025 g/ms^2 (our κ_s); no longitudinal chain;
    - damping r1 = r2 = 0.02 g/ms, constant, no change during contact (stored as the
      equivalent ratios with ζ_closed = ζ_open);
    - rest areas a01 = a02 = 0.05 cm^2 over the length l = 1.4 cm: d = a0 / (2 l) =
      0.0179 cm per fold, a_i = a0i + l (x_i^L + x_i^R) = l g_i;
    - collision: Θ(-a_i) c_i a_i / (2 l) on each fold with c_i = 3 k_i. Since a_i = l g_i
      that is (c_i / 2) g_i: the family's force c g with c = 1.5 k reproduces it exactly
      (`collision="paper"`). `collision="c-g"` keeps c = 3 k in the family's form, twice the
      paper's force (the `two-mass-c-g` preset, the seven-mass model's convention);
    - pressure: P1 = Ps (1 - Θ(a_min) (a_min / a1)^2) Θ(a1), P2 = 0, force l d1 P1 on the
      lower mass with d1 = 0.25 cm (our w): the four cases of eqs. 3.6-3.8 for n = 1;
    - asymmetry: the right fold's masses ÷ Q and stiffnesses (k, k_c, c) × Q, r unchanged
      (thesis eq. 2.18).
    Parameter values as tabulated by the paper (Table I), cross-checked against secondary
    sources; the paper's own text was not available to us.
    """
    n = 1
    m = _per_layer(0.125, 0.025, n)
    k = _per_layer(0.08, 0.008, n)
    zeta = zeta_from_b(np.full((2, 2, n), 0.02), m, k)
    d_rest = 0.05 / (2 * 1.4)
    c_over_k = {"paper": 1.5, "c-g": 3.0}[collision]
    name = f"two-mass{'' if collision == 'paper' else '-c-g'} (Q={q:g})"
    ps = ParameterSet(
        m=m, k=k, kappa_s=np.full((2, n), 0.025), kappa=np.zeros((2, 2, n + 1)),
        c=c_over_k * k, d=np.full((2, 2, n), d_rest), zeta_open=zeta, zeta_closed=zeta.copy(),
        # The body is fixed (x_B = 0): its values are placeholders that never enter.
        m_body=np.ones(2), k_body=np.ones(2), zeta_body=np.zeros(2),
        L=np.full(n, 1.4), w=np.full(n, 0.25), Ps=Ps, body="fixed", aero=aero, name=name,
    )
    return apply_q(ps, q_right=q).replace(name=name)


def three_mass(Ps: float = 0.008, aero: Aero = "global") -> ParameterSet:
    """Three-mass body-cover model of Story & Titze 1995 (n = 1, body moving), case C.

    The lumped values the thesis' nominal set is built from (its eq. 3.10 splits them over
    three segments): cover masses 0.01 g, body 0.05 g; k1 0.005, k2 0.0035, k_c 0.002,
    K 0.1 g/ms^2 (5, 3.5, 2, 100 N/m); collision springs c = 3k; damping ratios ζ1 = 0.1,
    ζ2 = 0.6 open and 2ζ + 1 in contact, ζ_B = 0.2; vocal fold length 1.2 cm, lower depth
    0.15 cm, rest position 0.018 cm.
    """
    n = 1
    m = _per_layer(0.01, 0.01, n)
    k = _per_layer(0.005, 0.0035, n)
    z_open = _per_layer(0.1, 0.6, n)
    return ParameterSet(
        m=m, k=k, kappa_s=np.full((2, n), 0.002), kappa=np.zeros((2, 2, n + 1)), c=3.0 * k,
        d=np.full((2, 2, n), 0.018), zeta_open=z_open, zeta_closed=2 * z_open + 1,
        m_body=np.full(2, 0.05), k_body=np.full(2, 0.1), zeta_body=np.full(2, 0.2),
        L=np.full(n, 1.2), w=np.full(n, 0.15), Ps=Ps, body="moving", aero=aero,
        name="three-mass",
    )


def multi_mass(aero: Aero = "global") -> ParameterSet:
    """Three coupled two-mass sections after Wurzbacher et al. 2006: the nominal cover
    values with the body fixed (x_B = 0, so k ties each cover mass to the ground)."""
    return nominal(aero=aero, body="fixed").replace(name="multi-mass")


PRESETS = ("two-mass", "two-mass-c-g", "three-mass", "multi-mass", "seven-mass")


def preset(name: str, q: float = 1.0, Ps: float | None = None,
           aero: Aero | None = None) -> ParameterSet:
    """A classic model of the family by name (docs/model.md §1).

    Args:
        name: "two-mass" (Steinecke & Herzel 1995 as written), "two-mass-c-g" (the same
            with the seven-mass model's collision form, twice the paper's force),
            "three-mass" (Story & Titze 1995), "multi-mass" (Wurzbacher et al. 2006: the
            nominal cover, body fixed) or "seven-mass" (the nominal set).
        q: Right-fold detuning Q of eq. 2.18 (1: symmetric).
        Ps: Subglottal pressure (g/(cm·ms²)); None keeps the model's own.
        aero: The pressure model; None: "global".

    Returns:
        The preset's parameter set.

    Raises:
        ParameterError: An unknown `name` (the message lists the known ones) or an
            invalid value.
    """
    if name in ("two-mass", "two-mass-c-g"):
        ps = two_mass(q=q, aero=aero or "global",
                      collision="paper" if name == "two-mass" else "c-g")
    else:
        builders = {"three-mass": three_mass, "multi-mass": multi_mass,
                    "seven-mass": nominal}
        if name not in builders:
            raise ParameterError(f"preset: unknown model {name!r}; choose one of {PRESETS}")
        ps = builders[name](aero=aero or "global")
        if q != 1.0:
            ps = apply_q(ps, q_right=q)
    if Ps is not None:
        ps = ps.replace(Ps=Ps)
    return ps


# --------------------------------------------------------------------------------------
# Wei (2012) subjects, Appendix A, with the errata of vfensemble/data/wei2012/README.md
# --------------------------------------------------------------------------------------

# (subject, column, printed, corrected): the errata layer, switchable with errata=False.
ERRATA: tuple[tuple[str, str, float, float], ...] = (
    ("P2", "m_R_3", 1.888, 1.188),  # Table 5.1's Qm_l/r = 1.233 needs 1.188
    ("N2", "d_R_up_1", 0.419, 0.0419),  # a 4 mm gap otherwise; every other d_up ~ d_lo
)

CollisionReading = Literal["k", "3k"]
BodyDamping = Literal["nominal", "printed"]
ZETA_BODY = {"nominal": 0.2, "printed": 0.4}


def factor_fields(df, *, collision: CollisionReading = "k",
                  body_damping: BodyDamping = "nominal", aero: Aero = "global",
                  where: str = "factors") -> tuple[ParameterSet, dict[str, np.ndarray]]:
    """The reading of subjects.csv-style rows (docs/model.md §1, Appendix A): the nominal
    base and the fields the rows set, each (N, *field shape) (`Ensemble.from_factors`
    makes them an ensemble, `subject` one set).

    Columns: m_{L,R}_{1..3}, k_*, kappa_s_*, kappa_{L,R}_{1..4} (factors on nominal,
    shared by both layers), c (× nominal k of the layer, or × 3k), d_{L,R}_{lo,up}_{1..3}
    (cm), zeta_open, zeta_closed, Ps (absolute). m_B, k_B, L, w nominal.

    Raises:
        ParameterError: An unknown reading, a missing column or a value that is not a
            finite number (naming `where`, the row and the column).
    """
    if collision not in ("k", "3k"):
        raise ParameterError(f"collision: expected 'k' or '3k', got {collision!r}")
    if body_damping not in ZETA_BODY:
        raise ParameterError(f"body_damping: expected one of {tuple(ZETA_BODY)}, "
                             f"got {body_damping!r}")
    nom = nominal(aero=aero)
    n = 3
    size = len(df)

    def col(name: str) -> np.ndarray:
        if name not in df.columns:
            raise ParameterError(f"{where}: missing column {name!r}")
        vals = df[name].to_numpy(dtype=np.float64)
        bad = ~np.isfinite(vals)
        if bad.any():
            i = int(np.argmax(bad))
            raise ParameterError(f"{where}: row {df.index[i]!r} column {name!r} = "
                                 f"{vals[i]!r} is not a finite number")
        return vals

    def per_fold_seg(prefix: str, count: int) -> np.ndarray:
        return np.stack([np.stack([col(f"{prefix}_{f}_{i + 1}") for i in range(count)],
                                  axis=-1) for f in FOLD_KEYS], axis=1)  # (N, 2, count)

    mf = per_fold_seg("m", n)[:, :, None, :]
    kf = per_fold_seg("k", n)[:, :, None, :]
    k_nom_layer = np.array(NOMINAL_K)[None, None, :, None]
    c_unit = k_nom_layer * (3.0 if collision == "3k" else 1.0)
    d = np.stack([np.stack([np.stack([col(f"d_{f}_{lay}_{i + 1}") for i in range(n)],
                                     axis=-1) for lay in ("lo", "up")], axis=1)
                  for f in FOLD_KEYS], axis=1)
    z_open = np.broadcast_to(col("zeta_open")[:, None, None, None], (size, 2, 2, n))
    z_closed = np.broadcast_to(col("zeta_closed")[:, None, None, None], (size, 2, 2, n))
    fields = dict(
        m=nom.m[None] * mf, k=nom.k[None] * kf,
        kappa_s=nom.kappa_s[None] * per_fold_seg("kappa_s", n),
        kappa=nom.kappa[None] * per_fold_seg("kappa", n + 1)[:, :, None, :],
        c=np.broadcast_to(col("c")[:, None, None, None] * c_unit, (size, 2, 2, n)),
        d=d, zeta_open=z_open, zeta_closed=z_closed,
        zeta_body=np.full((size, 2), ZETA_BODY[body_damping]),
        Ps=col("Ps"),
    )
    return nom, fields


def read_subjects(path: str | Path = SUBJECTS_CSV, errata: bool = True):
    """The Appendix A table as a DataFrame indexed by subject, errata applied by default."""
    from ..io import read_csv

    path = Path(path)
    df = read_csv(path, ParameterError)
    if "subject" not in df.columns:
        raise ParameterError(f"{path}: missing column 'subject'")
    df = df.set_index("subject")
    if errata:
        for subj, col, printed, corrected in ERRATA:
            if subj in df.index and np.isclose(df.at[subj, col], printed):
                df.at[subj, col] = corrected
    return df


def subject_ids(path: str | Path = SUBJECTS_CSV) -> list[str]:
    """The subject ids of the Appendix A table, in its order (H1 ... U4).

    Args:
        path: The table; default the shipped `vfensemble/data/wei2012/subjects.csv`.

    Raises:
        ParameterError: An unreadable table or one without a `subject` column.
    """
    return list(read_subjects(path).index)


def subject(subject_id: str, *, errata: bool = True, collision: CollisionReading = "k",
            body_damping: BodyDamping = "nominal", aero: Aero = "global",
            path: str | Path = SUBJECTS_CSV) -> ParameterSet:
    """A tuned subject of thesis Appendix A (H1-H4, P1-P2, N1-N4, U1-U4).

    Reading (docs/model.md §1, Appendix A): mass and k factors of segment i apply to both
    layers on the nominal values; κ_s, κ factors on nominal; d and Ps absolute; c is
    (value) × nominal k of the layer (`collision="k"`, eq. 5.7) or (value) × 3k
    (`collision="3k"`, factor on nominal c); ζ_open/ζ_closed as tabulated; m_B, k_B nominal;
    body ζ2 = 0.2 (`body_damping="nominal"`, the printed b_B) or 0.4 ("printed", eq. 4.4).

    Args:
        subject_id: H1-H4 (healthy), P1-P2 (polyp), N1-N4 (nodules) or U1-U4 (unilateral
            paralysis), case-insensitive.
        errata: Apply the two corrections of `ERRATA` (False: the table as printed).
        collision: How the `c` column is read: "k" or "3k" (docs/model.md §1).
        body_damping: "nominal" (ζ2 = 0.2) or "printed" (ζ2 = 0.4).
        aero: The pressure model, "global" or "segment".
        path: The table; default the shipped one.

    Returns:
        The subject's set (n = 3, body moving), named by its id, the reading in `meta`.

    Raises:
        ParameterError: An unknown id (the message lists the known ones) or an invalid
            option or table.
    """
    df = read_subjects(path, errata=errata)
    known = {str(s).upper(): s for s in df.index}
    if str(subject_id).upper() not in known:
        raise ParameterError(
            f"subject: unknown id {subject_id!r}; known: {', '.join(df.index)}")
    subject_id = known[str(subject_id).upper()]  # ids are case-insensitive (h1 = H1)
    row = df.loc[[subject_id]]
    where = f"{Path(path).name}:{subject_id}"
    nom, fields = factor_fields(row, collision=collision, body_damping=body_damping,
                                aero=aero, where=where)
    try:
        ps = nom.replace(name=subject_id, **{k: np.asarray(v[0], dtype=np.float64)
                                             for k, v in fields.items()})
    except ParameterError as exc:
        raise ParameterError(f"{where}: {exc}") from None
    return ps.replace(meta={"subject": subject_id, "group": str(row["group"].iloc[0])
                            if "group" in row.columns else "", "errata": errata,
                            "collision": collision, "body_damping": body_damping})


# --------------------------------------------------------------------------------------
# TOML
# --------------------------------------------------------------------------------------

TOML_TOP_KEYS = {"base", "body", "aero", "name", "factors", "absolute", "info"}


def _select(name: str, selectors: list[str], n: int, where: str) -> tuple:
    """Index tuple into a field from key selectors like ["R", "up", "2"]."""
    axes = FIELDS[name][0]
    idx: list[Any] = [slice(None)] * len(axes)
    ai = 0
    for sel in selectors:
        while ai < len(axes):
            a = axes[ai]
            ai += 1
            if a == "f" and sel in FOLD_KEYS:
                idx[ai - 1] = FOLD_KEYS.index(sel)
                break
            if a == "l" and sel in LAYER_KEYS:
                idx[ai - 1] = LAYER_KEYS.index(sel)
                break
            if a in "sj" and sel.isdigit():
                size = n if a == "s" else n + 1
                i = int(sel)
                if not 1 <= i <= size:
                    raise ParameterError(f"{where}: index {i} out of range 1..{size}")
                idx[ai - 1] = i - 1
                break
        else:
            raise ParameterError(f"{where}: unknown selector {sel!r}")
    return tuple(idx)


def parse_key(key: str, n: int, where: str) -> tuple[str, tuple]:
    """`m_R_up_2` -> ("m", index); longest field-name prefix wins (`kappa_s` over `kappa`)."""
    for name in sorted(FIELD_NAMES, key=len, reverse=True):
        if key == name or key.startswith(name + "_"):
            rest = key[len(name) + 1:]
            sels = rest.split("_") if rest else []
            return name, _select(name, sels, n, where)
    raise ParameterError(f"{where}: unknown parameter key {key!r} "
                         f"(fields: {', '.join(FIELD_NAMES)})")


def _apply_table(values: dict[str, np.ndarray], table: dict, n: int, where: str,
                 mode: str) -> None:
    for key, raw in table.items():
        kwhere = f"{where}: [{mode}] {key}"
        name, idx = parse_key(key, n, kwhere)
        if not _numbers_only(raw):
            raise ParameterError(f"{kwhere} = {_shown(raw)} is not a number or list of numbers")
        try:
            val = np.asarray(raw, dtype=np.float64)
        except (TypeError, ValueError):
            raise ParameterError(f"{kwhere} = {_shown(raw)} is not a number or list of "
                                 "numbers") from None
        target = values[name][idx] if idx else values[name]
        try:
            val = np.broadcast_to(val, np.shape(target))
        except ValueError:
            raise ParameterError(f"{kwhere}: {val.shape} values do not fit the selected shape "
                                 f"{np.shape(target)}") from None
        if not np.all(np.isfinite(val)):
            raise ParameterError(f"{kwhere} = {raw!r} must be finite")
        if name == "Ps":
            values[name] = np.asarray(val * values[name] if mode == "factors" else val)
        elif mode == "factors":
            values[name][idx] = target * val
        else:
            values[name][idx] = val


def _numbers_only(raw: Any) -> bool:
    """An int or float (a boolean is not a number) or a (nested) list of them."""
    if isinstance(raw, bool):
        return False
    if isinstance(raw, int | float):
        return True
    return isinstance(raw, list) and bool(raw) and all(_numbers_only(v) for v in raw)


def _shown(raw: Any) -> str:
    text = repr(raw)
    return text if len(text) <= 60 else text[:57] + "..."


def _segments(doc: dict[str, Any], where: str) -> int:
    """`[absolute] n`: an integer 1..MAX_SEGMENTS (default 3)."""
    n = doc.get("absolute", {}).get("n", 3)
    if isinstance(n, bool) or not isinstance(n, int):
        raise ParameterError(f"{where}: [absolute] n = {_shown(n)} must be an integer number "
                             f"of segments (1..{MAX_SEGMENTS})")
    if not 1 <= n <= MAX_SEGMENTS:
        raise ParameterError(f"{where}: [absolute] n = {n} is outside the allowed range "
                             f"1..{MAX_SEGMENTS}")
    return n


def load_toml(path: str | Path) -> ParameterSet:
    """A parameter set from a TOML file a user writes.

    Top-level keys: `base` (nominal | a preset name | a subject id; without it `[absolute]`
    must give every field), `body`, `aero`, `name`; tables `[factors]` (multiply the base),
    `[absolute]` (replace values) and `[info]` (ignored: provenance, e.g. tune's factors).
    Keys are a field name with optional fold, layer and segment selectors:
    `m = 0.9`, `k_R = [1.1, 1.0, 1.0]`, `d_L_up_2 = 0.018`, `kappa_R_lo_4 = 2.2`, `Ps = 0.01`.
    A list broadcasts over the remaining axes (e.g. segments). Values are numbers (a
    boolean is not), `n` an integer; `check_plausible` refuses what cannot be a larynx.

    Args:
        path: The TOML file.

    Returns:
        The parameter set (named by `name`, else by its base).

    Raises:
        ParameterError: Unreadable TOML, an unknown key or selector, a value of the wrong
            type or shape, or one outside its physical range, naming the file, key and value.
    """
    from ..io import read_toml

    ps = params_from_mapping(read_toml(path, ParameterError), where=str(path))
    check_plausible(ps, str(path))  # a file a person wrote: refuse what cannot be a larynx
    return ps


def params_from_mapping(doc: dict[str, Any], where: str = "params") -> ParameterSet:
    """The TOML reading of `load_toml`, from an already parsed mapping."""
    unknown = set(doc) - TOML_TOP_KEYS
    if unknown:
        raise ParameterError(f"{where}: unknown key {sorted(unknown)[0]!r} "
                             f"(allowed: {', '.join(sorted(TOML_TOP_KEYS))})")
    for tab in ("factors", "absolute", "info"):
        if tab in doc and not isinstance(doc[tab], dict):
            raise ParameterError(f"{where}: '{tab}' must be a table")
    base_name = doc.get("base")
    n = _segments(doc, where) if base_name is None else None
    if base_name is not None:
        if not isinstance(base_name, str):
            raise ParameterError(f"{where}: base = {base_name!r} must be a string")
        base = resolve_base(base_name, where)
        n = base.n
        values = {k: np.array(getattr(base, k), dtype=np.float64) for k in FIELD_NAMES}
        body, aero = base.body, base.aero
    else:
        absolute = dict(doc.get("absolute", {}))
        absolute.pop("n", None)
        missing = [k for k in FIELD_NAMES
                   if not any(key == k or key.startswith(k + "_") for key in absolute)]
        if missing:
            raise ParameterError(f"{where}: no 'base' and [absolute] is missing key "
                                 f"{missing[0]!r}")
        values = {k: np.full(field_shape(k, n), np.nan) for k in FIELD_NAMES}
        body, aero = "moving", "global"
    if base_name is not None and "n" in doc.get("absolute", {}):
        _segments(doc, where)
        if doc["absolute"]["n"] != n:
            raise ParameterError(f"{where}: [absolute] n = {doc['absolute']['n']} differs from "
                                 f"base = {base_name!r} (n = {n})")
    absolute = {k: v for k, v in doc.get("absolute", {}).items() if k != "n"}
    _apply_table(values, absolute, n, where, "absolute")
    _apply_table(values, doc.get("factors", {}), n, where, "factors")
    for key in ("body", "aero"):
        if key in doc:
            allowed = ("moving", "fixed") if key == "body" else ("global", "segment")
            if doc[key] not in allowed:
                raise ParameterError(f"{where}: {key} = {doc[key]!r}; expected one of {allowed}")
    body = doc.get("body", body)
    aero = doc.get("aero", aero)
    if "name" in doc and not isinstance(doc["name"], str):
        raise ParameterError(f"{where}: name = {_shown(doc['name'])} must be a string")
    name = str(doc.get("name", Path(where).stem))
    try:
        return ParameterSet(**{k: values[k] for k in FIELD_NAMES}, body=body, aero=aero,
                            name=name)
    except ParameterError as exc:
        raise ParameterError(f"{where}: {exc}") from None


def resolve_base(name: str, where: str = "base") -> ParameterSet:
    """nominal, a preset name or a Wei subject id."""
    if name == "nominal":
        return nominal()
    if name in PRESETS:
        return preset(name)
    try:
        return subject(name)
    except ParameterError:
        raise ParameterError(f"{where}: base = {name!r} is neither nominal, a preset "
                             f"({', '.join(PRESETS)}) nor a Wei subject id") from None


def to_toml(ps: ParameterSet, info: dict[str, Any] | None = None) -> str:
    """A TOML text that `load_toml` reads back to the same set (absolute values).

    Args:
        ps: The set to write.
        info: Extra `[info]` entries (provenance such as a tune's factors on nominal);
            `load_toml` ignores them.

    Returns:
        The TOML document as a string.
    """
    lines = [f'name = "{ps.name}"', f'body = "{ps.body}"', f'aero = "{ps.aero}"', "",
             "[absolute]", f"n = {ps.n}"]
    for k in FIELD_NAMES:
        arr = np.asarray(getattr(ps, k))
        lines.append(f"{k} = {_toml_value(arr)}")
    if info:
        lines += ["", "[info]"]
        for key, val in info.items():
            text = repr(val) if isinstance(val, str) else _toml_value(np.asarray(val))
            lines.append(f"{key} = {text}")
    return "\n".join(lines) + "\n"


def _toml_value(arr: np.ndarray) -> str:
    if arr.ndim == 0:
        return repr(float(arr))
    return "[" + ", ".join(_toml_value(a) for a in arr) + "]"


def factors_on_nominal(ps: ParameterSet) -> dict[str, np.ndarray]:
    """Each field divided by its nominal value (n = 3 only; d and Ps stay absolute)."""
    if ps.n != 3:
        raise ParameterError(f"factors_on_nominal: needs n = 3, got n = {ps.n}")
    nom = nominal()
    out = {}
    for k in FIELD_NAMES:
        if k in ("d", "Ps"):
            out[k] = np.asarray(getattr(ps, k))
        else:
            out[k] = np.asarray(getattr(ps, k)) / np.asarray(getattr(nom, k))
    return out


def as_list(sets: ParameterSet | Iterable[ParameterSet]) -> list[ParameterSet]:
    return [sets] if isinstance(sets, ParameterSet) else list(sets)
