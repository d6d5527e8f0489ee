"""From the profiles' points to the region (`region` module docstring, "Region at level
1 − α" and "The point reported"): the 1-D profiles as lower envelopes over Q, their pieces
and hulls, the joint grid's components, the likelihood-weighted class probabilities and
the parsimonious point, as a `Region`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.stats import chi2

from ..model.params import ParameterSet
from ..plane.classify import CANONICAL_CLASSES, default_classifier
from .profile import REACHED_LOG

BIN_LOG = 0.01  # bins (log Q) of the profiles' lower envelopes
SHORTFALL_QUANTILE = 0.95  # `shortfall`: this quantile of the lowest start's shortfall


@dataclass
class Region:
    """What `region.profile_region` found (`region` module docstring). `points`: one entry
    per grid point (columns of region.parquet)."""

    level: float
    noise_cm: float
    noise_source: str
    threshold_1d: float
    threshold_2d: float
    chi2_min: float
    points: dict[str, np.ndarray]
    pieces: list[dict]
    q_lr: list[float]
    q_ap: list[float]
    class_probabilities: dict[str, float]
    parsimonious: ParameterSet | None
    parsimonious_q: dict[str, float]
    complete: bool
    members: int
    wall_s: float
    iterations: int
    method: str = "profile likelihood (Raue et al. 2009), batched Levenberg-Marquardt"
    notes: list[str] = field(default_factory=list)
    # With a given noise: is the best fit as good as that noise allows? (chi2_min, dof,
    # p_value of χ²_dof ≥ chi2_min); None when the noise comes from the fit itself.
    goodness_of_fit: dict | None = None
    # `shortfall`: how far above their constrained optima the profile values may lie (χ²),
    # subtracted before the thresholds, and from how many grid points' pairs of starts.
    shortfall_chi2: float = 0.0
    shortfall_pairs: int = 0

    def frame(self):
        """region.parquet's table: one row per grid point."""
        import pandas as pd  # pandas loads only for the table (a second of import)

        return pd.DataFrame({k: np.asarray(v) for k, v in self.points.items()})

    def to_json(self) -> dict[str, Any]:
        """report.json's `asymmetry_region`."""
        return {"level": self.level, "Q_lr": self.q_lr, "Q_ap": self.q_ap,
                "pieces": self.pieces, "method": self.method, "noise_cm": self.noise_cm,
                "noise_source": self.noise_source, "chi2_min": self.chi2_min,
                "threshold_1d": self.threshold_1d, "threshold_2d": self.threshold_2d,
                "parsimonious": self.parsimonious_q, "complete": self.complete,
                "grid_points": int(self.points["profile"].size), "members": self.members,
                "wall_s": self.wall_s, "iterations": self.iterations, "notes": self.notes,
                "goodness_of_fit": self.goodness_of_fit,
                "optimizer_shortfall_chi2": self.shortfall_chi2,
                "optimizer_shortfall_pairs": self.shortfall_pairs}


@dataclass(frozen=True)
class ProfilePoints:
    """The points a region is read from: `kind` (Q_lr, Q_ap, joint: grid points; optimum;
    member: any further member, no target), constraint targets (NaN: none), the Q each
    reached, χ² (∞: does not vibrate) and parameter vectors (M, P)."""

    kind: np.ndarray
    t_lr: np.ndarray
    t_ap: np.ndarray
    q_lr: np.ndarray
    q_ap: np.ndarray
    chi: np.ndarray
    values: np.ndarray


@dataclass(frozen=True)
class RegionContext:
    """What a region is read with: level, noise (cm, source), the best fit's χ² (a lower
    bound of χ²_min), the model (n, body, aero) of the vectors, and what the run did
    (complete, members, wall time, iterations, notes, the optimizer's shortfall)."""

    level: float
    noise_cm: float
    noise_source: str
    chi_best: float
    model: tuple[int, str, str]
    complete: bool = True
    members: int = 0
    wall_s: float = 0.0
    iterations: int = 0
    notes: tuple[str, ...] = ()
    shortfall: float = 0.0
    pairs: int = 0


def crossing(q_in: float, d_in: float, q_out: float, d_out: float, threshold: float) -> float:
    """Where Δχ² reaches `threshold` between a kept grid value (q_in, Δχ² d_in) and its
    rejected neighbour (q_out, d_out), on the quadratic Δχ² = a (log q − log q*)² through
    both that the profile likelihood follows near its optimum."""
    a_in, a_out = np.sqrt(max(d_in, 0.0)), np.sqrt(max(d_out, threshold))
    f = (np.sqrt(threshold) - a_in) / max(a_out - a_in, 1e-12)
    return float(np.exp(np.log(q_in) + np.clip(f, 0.0, 1.0) * (np.log(q_out) - np.log(q_in))))


def lower_envelope(q: np.ndarray, delta: np.ndarray, width: float = BIN_LOG) -> np.ndarray:
    """Indices of the points that make the lower envelope of Δχ² over log q, in order of
    q: per bin of `width` in log q, the point of smallest Δχ²."""
    b = np.floor(np.log(q) / width).astype(np.int64)
    order = np.lexsort((delta, b))
    first = np.ones(order.size, dtype=bool)
    first[1:] = b[order][1:] != b[order][:-1]
    return order[first]


def met_constraint(chi: np.ndarray, ql: np.ndarray, qa: np.ndarray, t_lr: np.ndarray,
                   t_ap: np.ndarray) -> np.ndarray:
    """Points with a finite χ² whose (Q_lr, Q_ap) lie within REACHED_LOG of their targets
    (a NaN target: no constraint on that axis)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        miss = np.maximum(np.nan_to_num(np.abs(np.log(ql / t_lr)), nan=0.0),
                          np.nan_to_num(np.abs(np.log(qa / t_ap)), nan=0.0))
    return np.isfinite(chi) & (miss <= REACHED_LOG)


def shortfall(chi_runs: np.ndarray, reached: np.ndarray, problem: np.ndarray
              ) -> tuple[float, int]:
    """How far above the constrained optimum a grid point's profile value may lie (χ²
    units), from its independent starts (`region.PROFILE_STARTS`), and the number of grid
    points with two or more starts that reached the same constraint (0.0, 0 without any).
    Model: each start stops an exponential shortfall of mean μ above the optimum. The range
    of k such runs has mean μ H_(k−1) (H the harmonic numbers), so each grid point gives
    μ ≈ range / H_(k−1); the lowest of k runs is exponential of mean μ / k, whose
    `SHORTFALL_QUANTILE` quantile is μ ln(1 / (1 − quantile)) / k (k = 2: 1.5 times the
    mean spread of the two runs; k = 3: 0.67 times the mean range of the three)."""
    mu, ks = [], []
    for g in np.unique(problem):
        sel = (problem == g) & reached
        if (k := int(sel.sum())) >= 2:
            mu.append(float(np.ptp(chi_runs[sel])) / float(np.sum(1.0 / np.arange(1, k))))
            ks.append(k)
    if not mu:
        return 0.0, 0
    return (float(np.mean(mu)) * float(-np.log1p(-SHORTFALL_QUANTILE)) / float(np.mean(ks)),
            len(mu))


def summarize(pts: ProfilePoints, ctx: RegionContext) -> Region:
    """The region of the points (module docstring). Each 1-D profile is the lower envelope
    of every point over its Q (`lower_envelope`); the table keeps the grid points, the
    optimum and the members on an envelope (kind envelope)."""
    th1, th2 = float(chi2.ppf(ctx.level, 1)), float(chi2.ppf(ctx.level, 2))
    kind = pts.kind
    reached = met_constraint(pts.chi, pts.q_lr, pts.q_ap, pts.t_lr, pts.t_ap)
    valid = np.isfinite(pts.chi)  # read at the member's own Q (module docstring)
    chi_min = float(min(np.min(pts.chi[valid], initial=np.inf), ctx.chi_best))
    delta = pts.chi - chi_min
    # Profile values are upper bounds, `shortfall` above the constrained optimum at most
    # (95 %): a point is judged by what its profile may be.
    judged = np.maximum(delta - ctx.shortfall, 0.0)
    thr = np.where(kind == "joint", th2, th1)  # the optimum (Δχ² 0) is inside either way
    inside = valid & (judged <= thr)
    pieces: list[dict] = []
    hull: dict[str, list[float]] = {}
    on_envelope = np.zeros(kind.size, dtype=bool)
    for axis, q in (("Q_lr", pts.q_lr), ("Q_ap", pts.q_ap)):
        ax_pieces, idx = _profile_pieces(axis, q, delta, judged, valid, th1, ctx.shortfall)
        on_envelope[idx] = True
        pieces += ax_pieces
        hull[axis] = ([min(p["interval"][0] for p in ax_pieces),
                       max(p["interval"][1] for p in ax_pieces)] if ax_pieces else [])
    pieces += _joint_pieces(pts, inside, delta)
    # The table: grid points, the optimum and the envelopes' members (not every member).
    keep = (kind != "member") | on_envelope
    kind = np.where(kind == "member", "envelope", kind)[keep]
    t_lr, t_ap, ql, qa, chi, values = (a[keep] for a in (pts.t_lr, pts.t_ap, pts.q_lr,
                                                          pts.q_ap, pts.chi, pts.values))
    delta, judged, reached, inside = (a[keep] for a in (delta, judged, reached, inside))
    valid = np.isfinite(chi)
    weight = np.where(valid, np.exp(-0.5 * judged), 0.0)
    probs = _class_probabilities(ql, qa, weight, valid)
    par, par_q = _parsimonious(ql, qa, values, delta, judged, valid & (judged <= th1),
                               ctx.model)
    points = {"profile": kind, "target_Q_lr": t_lr, "target_Q_ap": t_ap, "Q_lr": ql,
              "Q_ap": qa, "chi2": chi, "delta_chi2": delta, "delta_chi2_judged": judged,
              "weight": weight, "reached": reached, "inside": inside,
              "complete": np.full(kind.size, ctx.complete)}
    return Region(ctx.level, float(ctx.noise_cm), ctx.noise_source, th1, th2, chi_min,
                  points, pieces, hull.get("Q_lr", []), hull.get("Q_ap", []), probs, par,
                  par_q, ctx.complete, int(ctx.members), float(ctx.wall_s),
                  int(ctx.iterations), notes=list(ctx.notes),
                  shortfall_chi2=float(ctx.shortfall), shortfall_pairs=int(ctx.pairs))


def _profile_pieces(axis: str, q: np.ndarray, delta: np.ndarray, judged: np.ndarray,
                    valid: np.ndarray, th1: float, short: float
                    ) -> tuple[list[dict], np.ndarray]:
    """The pieces of one 1-D profile (contiguous runs of envelope bins with judged Δχ²
    within `th1`, their ends where Δχ² crosses th1 + `short`, `crossing`) and the indices
    of the points on its envelope."""
    cand = np.flatnonzero(valid)
    idx = cand[lower_envelope(q[cand], delta[cand])]
    out = []
    for i, j in _runs(judged[idx] <= th1):
        sel = idx[i:j + 1]
        lo, hi = float(q[sel].min()), float(q[sel].max())
        # The ends lie between the last kept value and its rejected neighbour.
        if i > 0:
            lo = crossing(q[idx[i]], delta[idx[i]], q[idx[i - 1]], delta[idx[i - 1]],
                          th1 + short)
        if j < idx.size - 1:
            hi = crossing(q[idx[j]], delta[idx[j]], q[idx[j + 1]], delta[idx[j + 1]],
                          th1 + short)
        out.append({"axis": axis, "interval": [lo, hi],
                    # Q below 1 does not exist: a piece from symmetry is closed.
                    "open": bool((i == 0 and q[idx[0]] > np.exp(BIN_LOG)) or j == idx.size - 1),
                    "points": int(sel.size), "delta_chi2_min": float(delta[sel].min())})
    return out, idx


def _joint_pieces(pts: ProfilePoints, inside: np.ndarray, delta: np.ndarray) -> list[dict]:
    """The 4-connected components of the joint grid's points inside the region."""
    joint = np.flatnonzero(pts.kind == "joint")
    if not joint.size:
        return []
    lrs, aps = np.unique(pts.t_lr[joint]), np.unique(pts.t_ap[joint])
    mask = np.zeros((lrs.size, aps.size), bool)
    where = {}
    for g in joint:
        a, b = np.searchsorted(lrs, pts.t_lr[g]), np.searchsorted(aps, pts.t_ap[g])
        mask[a, b] = inside[g]
        where[(a, b)] = g
    out = []
    for comp in _components(mask):
        sel = np.array([where[ab] for ab in comp])
        out.append({"axis": "joint",
                    "Q_lr": [float(pts.q_lr[sel].min()), float(pts.q_lr[sel].max())],
                    "Q_ap": [float(pts.q_ap[sel].min()), float(pts.q_ap[sel].max())],
                    "open": bool(any(a in (0, lrs.size - 1) or b in (0, aps.size - 1)
                                     for a, b in comp)),
                    "points": int(sel.size), "delta_chi2_min": float(delta[sel].min())})
    return out


def _class_probabilities(ql: np.ndarray, qa: np.ndarray, weight: np.ndarray,
                         valid: np.ndarray) -> dict[str, float]:
    """The default classifier's posteriors (`vfensemble.plane.classify`) at the points, averaged
    with the likelihood weights (NaN per class without a weighted point)."""
    clf = default_classifier()
    ok = valid & (weight > 0)
    if not ok.any():
        return {k: float("nan") for k in CANONICAL_CLASSES}
    p = clf.predict_proba(ql[ok], qa[ok])
    avg = (weight[ok, None] * p).sum(axis=0) / weight[ok].sum()
    return {str(k): float(v) for k, v in zip(clf.classes, avg, strict=True)}


def _parsimonious(ql: np.ndarray, qa: np.ndarray, values: np.ndarray, delta: np.ndarray,
                  judged: np.ndarray, allowed: np.ndarray, model: tuple[int, str, str]
                  ) -> tuple[ParameterSet | None, dict[str, Any]]:
    """The least asymmetric allowed point (smallest (log Q_lr)² + (log Q_ap)²) as a set
    and its row (None, {} when no point is allowed)."""
    if not allowed.any():
        return None, {}
    cand = np.flatnonzero(allowed)
    g = int(cand[np.argmin(np.log(ql[cand]) ** 2 + np.log(qa[cand]) ** 2)])
    par = ParameterSet.from_vector(values[g], *model, name="parsimonious")
    return par, {"Q_lr": float(ql[g]), "Q_ap": float(qa[g]), "delta_chi2": float(delta[g]),
                 "delta_chi2_judged": float(judged[g]), "grid_point": g,
                 "rule": "least asymmetric set with delta chi2 (less the optimizer's "
                         "shortfall) within the 1-D threshold"}


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Contiguous runs [i, j] of True in a 1-D mask."""
    out, start = [], None
    for i, v in enumerate(mask):
        if v and start is None:
            start = i
        if not v and start is not None:
            out.append((start, i - 1))
            start = None
    if start is not None:
        out.append((start, len(mask) - 1))
    return out


def _components(mask: np.ndarray) -> list[list[tuple[int, int]]]:
    """4-connected components of True cells of a 2-D mask."""
    seen = np.zeros_like(mask)
    out = []
    for a, b in zip(*np.nonzero(mask), strict=True):
        if seen[a, b]:
            continue
        stack, comp = [(a, b)], []
        seen[a, b] = True
        while stack:
            i, j = stack.pop()
            comp.append((int(i), int(j)))
            for u, v in ((i + 1, j), (i - 1, j), (i, j + 1), (i, j - 1)):
                if 0 <= u < mask.shape[0] and 0 <= v < mask.shape[1] and mask[u, v] \
                        and not seen[u, v]:
                    seen[u, v] = True
                    stack.append((u, v))
        out.append(comp)
    return out
