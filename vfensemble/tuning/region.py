"""The region of the (Q_lr, Q_ap) plane (docs/model.md §5) that a waveform allows at its
noise level: profile likelihood (Raue et al. 2009, Bioinformatics 25:1923).

Likelihood: Gaussian camera noise of rms σ (cm) on the aligned edge waveforms, so
−2 log L = χ² = Σ (x_e − x_m)² / σ² over the member's aligned window (`scoring`'s
`misfit_cm2`, counted on the best fit's window length). σ comes from the user
(`--noise-cm`, or `--noise-px` times the waveform's stated cm per pixel) or from the data:
the residual of the best fit corrected for the fitted degrees of freedom,
σ² = RSS / (L C − D − 1) (D parameters and the delay). A best fit that is not the optimum
inflates that σ, which widens the region: the estimate errs on the safe side.

Profiles. For each value t of a grid of Q_lr values (and of Q_ap values, and jointly on a
coarse 2-D grid), χ² is minimized over every coordinate of the search space (`space.py`)
under the constraint Q(x) = t, imposed as a penalty residual (log Q(x) − log t) / δ,
δ = `CONSTRAINT_LOG`. Where χ² is steep the optimum stops short of t; it counts at the Q
it reached, where it is the constrained optimum (any set with that Q and a lower χ² would
have a lower penalized cost), so the profiles are read at the members' own Q, not at the
grid values (`reached` in region.parquet says which came within `REACHED_LOG` of theirs).
First every seed is polished on χ² alone
(the region is only as good as the optimum it is built around); then all grid points run
as one batched Levenberg-Marquardt (`optimizers.BatchLM`): each iteration's Jacobians of
all grid points are one kernel launch, their trial steps another, so a region costs about
twice its iterations in launches. Each grid point runs from the `PROFILE_STARTS` seed
sets nearest its target on the plane (the best fit, any other near-optimal sets given:
look-alikes of other basins, and the path's optima below), and keeps the lower result.

Before the profiles, a path from the best fit towards symmetry (step 2b): LM on χ² plus
a Gaussian prior on the log-asymmetry of m and k of decreasing σ (`PRIOR_PATH`), from the
best fit and from the best fit made symmetric, and from the best fit under a prior on its
anterior/posterior or its left/right asymmetry alone (`asymmetry_prior`'s `along`), so that
one factor's profile has seeds where the other stays where the data put it. Every stage's
optimum is a seed, and the
least asymmetric one within `PATH_DELTA` of the best fit centres a second set of 1-D
grids: a direction the edges do not constrain costs nothing on the way back, so the
region is searched between where the search drifted and symmetry.

Goodness of fit: with a given noise, the best fit's χ² against χ²_dof (dof = effective
samples − D − 1); a small p-value says the search did not reach a fit as good as the noise
allows, so the region is conditional on the basin it found (the report says so).

Region at level 1 − α (default 0.95): a 1-D profile keeps the values with
Δχ² = χ² − χ²_min ≤ χ²_1(1 − α) (3.84), the joint grid those with Δχ² ≤ χ²_2(1 − α)
(5.99), χ²_min the smallest χ² found anywhere. Every member evaluated after the noise is
known (the path's, the profiles' Jacobians and trial steps) is an upper bound of both
profiles at its own Q, so a 1-D profile is the lower envelope of all of them over its Q, in
bins of 1 % (`lower_envelope`): a grid point whose LM run stalls does not set the profile
alone, and the path fills the plane between the best fit and symmetry. Contiguous runs of
kept bins are the `pieces` (several when the profile rises between two basins; never
merged silently), their ends where the quadratic through a kept bin and its rejected
neighbour crosses the threshold (`crossing`); `Q_lr`, `Q_ap` are the hulls [lo, hi] of the
pieces. A joint grid point's value is the smallest χ² of every member that meets its
constraint (`envelope`). Residuals that are not white (the model is not the system) count
as AR(1) noise of the best fit's lag-1 autocorrelation. A piece that reaches the end of
what was explored is `open`: the data allow more than the search shows.

The point reported (`parsimonious`): the least asymmetric set the data allow (smallest
(log Q_lr)² + (log Q_ap)² among the grid points of every profile with Δχ² within the 1-D
threshold, so within both 1-D profiles), so that a direction the edges do not constrain
stays near symmetry instead of drifting to a search bound. Class probabilities
(`vfensemble.classify`): the classifier's posteriors at every profile point, averaged with
the likelihood weights exp(−Δχ²/2).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import chi2

from ..asymmetry import factors_from_arrays
from ..ensemble import Ensemble
from ..errors import SpecError
from ..params import ParameterSet
from ..waveform import Waveform
from .objective import FINE, Lengths, Objective, Tolerances, Tracker
from .optimizers import BatchLM
from .space import DIMENSIONS, Space, point_of, space

LEVEL = 0.95
# δ: 0.5 % off the grid value of Q costs as much as one σ of noise (a stiffer penalty
# leaves LM ill-conditioned; a grid point that stops short counts at its own Q, module
# docstring); the envelope counts a member for a grid point within REACHED_LOG of its value.
CONSTRAINT_LOG = 5e-3
REACHED_LOG = 1e-2
SPAN_LOG = 0.3  # grids reach exp(±0.3) (×0.74..×1.35) around the best fit's Q
NON_VIBRATING = 1e6  # χ² given to a member that does not vibrate
# LM iterations for the seeds before the profiles (until converged, at most this many):
# profiles around a seed that is not at its optimum wander off with the first better member.
POLISH_ITERATIONS = 30
# σ (log units) of the Gaussian priors on the asymmetry of m and k along the path to the
# least asymmetric fits (step 2b), weakest first: 0.3 costs one χ² unit per coordinate 35 %
# off its fold/segment mean (nothing where the edges constrain), 0.03 a hundred.
PRIOR_PATH = (0.3, 0.1, 0.03)
PATH_ITERATIONS = 8
PATH_DELTA = 50.0  # χ² above the best fit within which a path point can centre grids
SEPARATE_LOG = 0.5 * SPAN_LOG  # a second centre closer than this adds no grid
# 1-D grids continue from their lowest value down to symmetry (Q = 1) in steps of at most
# this (log Q): symmetry is what a clinical reading asks about first, and a best fit that
# drifted along a direction the edges do not constrain leaves it beyond SPAN_LOG.
SYMMETRY_STEP_LOG = 0.1
BIN_LOG = 0.01  # bins (log Q) of the profiles' lower envelopes
# Starts per grid point: its nearest seeds. A constrained LM from one start stalls in the
# first side basin on its way; the envelope keeps the lower of the runs.
PROFILE_STARTS = 3
SHORTFALL_QUANTILE = 0.95  # `shortfall`: this quantile of the lowest start's shortfall


@dataclass(frozen=True)
class RegionSpec:
    """How `tune` computes the region: level, noise (cm; None: from the data) and where it
    came from, grid sizes, LM iterations, member budget, and a progress hook (the CLI
    writes region.parquet from it)."""

    level: float = LEVEL
    noise_cm: float | None = None
    noise_source: str = ""
    n_lr: int = 7
    n_ap: int = 7
    n_joint: int = 4
    max_iterations: int = 8
    budget: float = np.inf
    on_progress: Callable[[Region], None] | None = None

    def __post_init__(self) -> None:
        check_level(self.level)
        check_noise(self.noise_cm)


@dataclass
class Region:
    """What `profile_region` found (module docstring). `points`: one entry per grid point
    (columns of region.parquet)."""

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
        import pandas as pd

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


def check_level(level: float) -> float:
    if not (np.isfinite(level) and 0.0 < level < 1.0):
        raise SpecError(f"--level: must be a number in (0, 1), got {level!r}")
    return float(level)


def check_noise(noise_cm: float | None, what: str = "--noise-cm") -> float | None:
    if noise_cm is None:
        return None
    if not (np.isfinite(noise_cm) and noise_cm > 0):
        raise SpecError(f"{what}: must be a finite number > 0, got {noise_cm!r}")
    return float(noise_cm)


def q_of(values: np.ndarray, n: int, body: str, aero: str) -> tuple[np.ndarray, np.ndarray]:
    """(Q_lr, Q_ap) (M,) of parameter vectors (M, P) (eqs. 5.11-5.14)."""
    ens = Ensemble(np.atleast_2d(values), n, body, aero, validate=False)
    q = factors_from_arrays(ens["m"], ens["k"])
    return np.asarray(q["Q_lr"], dtype=float), np.asarray(q["Q_ap"], dtype=float)


def symmetrized(ps: ParameterSet) -> ParameterSet:
    """`ps` with every cover mass m and body-cover stiffness k replaced, per layer, by its
    geometric mean over both folds and all segments (Q_lr = Q_ap = 1; the common scale that
    sets f0 kept): where the least asymmetric fit starts."""
    out = {}
    for f in ("m", "k"):
        v = np.asarray(getattr(ps, f), dtype=np.float64)  # (fold, layer, segment)
        mean = np.exp(np.mean(np.log(np.abs(v)), axis=(0, 2), keepdims=True))
        out[f] = np.broadcast_to(np.sign(v) * mean, v.shape).copy()
    return ps.replace(name=f"{ps.name or 'set'} (symmetrized)", **out)


def asymmetry_prior(sp: Space, log_sd: float, along: str = "both"
                    ) -> Callable[[np.ndarray], np.ndarray]:
    """Residuals (M, R) of a Gaussian prior of σ `log_sd` on the log-asymmetry of m and k
    for points (M, D) of `sp` (whose base is symmetric, `symmetrized`): each fold/segment
    coordinate's log-factor minus the mean over its field's coordinates (`along` "both"),
    over those of its fold ("ap": anterior/posterior asymmetry only, the folds may differ)
    or over those of its segment ("lr": left/right only), over σ. R is the same for all."""
    if along not in ("both", "ap", "lr"):
        raise ValueError(f"asymmetry_prior: along must be both, ap or lr, got {along!r}")
    groups = [np.array([j for j, f in enumerate(sp.fields) if f == name and sp.kinds[j] == "log"])
              for name in ("m", "k")]
    groups = [g for g in groups if g.size > 1]
    # Per group, which coordinates share the mean each coordinate is compared with.
    key = {"both": lambda idx: 0, "ap": lambda idx: idx[0], "lr": lambda idx: idx[-1]}[along]
    same = [np.array([[key(sp.index[a]) == key(sp.index[b]) for b in g] for a in g], float)
            for g in groups]
    means = [m / m.sum(axis=1, keepdims=True) for m in same]

    def residuals(x: np.ndarray) -> np.ndarray:
        cols = []
        for g, avg in zip(groups, means, strict=True):
            v = sp.lo[g] + (sp.hi[g] - sp.lo[g]) * x[:, g]
            cols.append((v - v @ avg.T) / log_sd)
        return np.concatenate(cols, axis=1) if cols else np.zeros((x.shape[0], 0))
    return residuals


def merged(values: list[np.ndarray], min_log: float = 0.01) -> np.ndarray:
    """The sorted union of grids, values closer than `min_log` (log) merged."""
    v = np.sort(np.concatenate(values)) if values else np.zeros(0)
    out: list[float] = []
    for q in v:
        if not out or np.log(q / out[-1]) >= min_log:
            out.append(float(q))
    return np.array(out)


def grid(q0: float, count: int, span: float = SPAN_LOG) -> np.ndarray:
    """`count` values of Q around q0 over ±span in log Q, dense near q0 (log offsets
    span · sign(v) v², v even in [−1, 1]: a sharp optimum still gets neighbours), clipped at
    1 (deduplicated)."""
    if count <= 0:
        return np.zeros(0)
    v = np.linspace(-1.0, 1.0, count)
    q = np.maximum(q0 * np.exp(span * np.sign(v) * v * v), 1.0)
    return np.unique(np.round(q, 6))


def down_to_symmetry(g: np.ndarray, step: float = SYMMETRY_STEP_LOG) -> np.ndarray:
    """The grid `g` (Q values ≥ 1) with values from its lowest down to 1 added, evenly in
    log Q at most `step` apart (an empty grid stays empty: that profile is not asked)."""
    if g.size == 0:
        return g
    low = float(g.min())
    count = int(np.ceil(np.log(low) / step))
    return merged([g, np.exp(np.linspace(0.0, np.log(low), count + 1))]) if count else g


def crossing(q_in: float, d_in: float, q_out: float, d_out: float, threshold: float) -> float:
    """Where Δχ² reaches `threshold` between a kept grid value (q_in, Δχ² d_in) and its
    rejected neighbour (q_out, d_out), on the quadratic Δχ² = a (log q − log q*)² through
    both that the profile likelihood follows near its optimum."""
    a_in, a_out = np.sqrt(max(d_in, 0.0)), np.sqrt(max(d_out, threshold))
    f = (np.sqrt(threshold) - a_in) / max(a_out - a_in, 1e-12)
    return float(np.exp(np.log(q_in) + np.clip(f, 0.0, 1.0) * (np.log(q_out) - np.log(q_in))))


def profile_region(target: Waveform, seeds: list[ParameterSet], *, lengths: Lengths = FINE,
                   tol: Tolerances | None = None, tracker: Tracker | None = None,
                   dims: tuple = DIMENSIONS, dt_ms: float | None = None,
                   level: float = LEVEL, noise_cm: float | None = None,
                   noise_source: str = "", n_lr: int = 7, n_ap: int = 7, n_joint: int = 4,
                   span: float = SPAN_LOG, max_iterations: int = 8,
                   budget: float = np.inf, time_weight: float = 1.0,
                   on_progress: Callable[[Region], None] | None = None,
                   classifier: Any = None) -> Region:
    """The region around `seeds[0]` (the best fit; further seeds: other near-optimal sets)
    for `target` (module docstring). `on_progress` gets the region of the grid points
    computed so far (complete False) after every LM iteration, for region.parquet."""
    level = check_level(level)
    noise_cm = check_noise(noise_cm)
    tol = tol or Tolerances()
    tracker = tracker or Tracker(time_weight=time_weight)
    t0, m0 = time.perf_counter(), tracker.members
    best = seeds[0]
    n, body, aero = best.n, best.body, best.aero
    p_size = best.to_vector().size
    obj = Objective(target, lengths, tol, tracker, dt_ms, fit_f0=True)
    notes: list[str] = []
    # What the residual function needs to know about the problems of the current LM run.
    cur: dict[str, Any] = {}
    cache: dict[tuple[int, bytes], tuple[float, float, float, np.ndarray]] = {}
    # Every member evaluated once χ² has its final scale (χ², Q_lr, Q_ap, values): each is an
    # upper bound of both profiles at its own Q, so all of them make the envelope.
    store: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []

    def residuals(points: np.ndarray, owner: np.ndarray, label: str
                  ) -> tuple[np.ndarray, np.ndarray]:
        ens = _ensemble(cur["spaces"], points, owner)
        ev = obj(ens, f"region: {label}", residuals=True)
        r = ev.misfit_residual * np.sqrt(cur["w"])
        bad = ~np.isfinite(r).all(axis=1)
        r[bad] = np.sqrt(NON_VIBRATING / r.shape[1])
        ql, qa = q_of(ev.values, n, body, aero)
        with np.errstate(invalid="ignore", divide="ignore"):
            pen_lr = np.nan_to_num((np.log(ql) - np.log(cur["t_lr"][owner])) / CONSTRAINT_LOG)
            pen_ap = np.nan_to_num((np.log(qa) - np.log(cur["t_ap"][owner])) / CONSTRAINT_LOG)
        chi = np.where(bad, np.inf, np.sum(r ** 2, axis=1))
        if cur.get("record"):
            store.append((chi.copy(), ql, qa, ev.values.copy()))
        for m in range(points.shape[0]):
            cache[(int(owner[m]), points[m].tobytes())] = (float(chi[m]), float(ql[m]),
                                                           float(qa[m]), ev.values[m])
        full = [r, pen_lr[:, None], pen_ap[:, None]]
        if cur.get("prior") is not None:  # one prior per problem
            pri = np.zeros((points.shape[0], cur["prior"][0](points[:1]).shape[1]))
            for k, fn in enumerate(cur["prior"]):
                sel = owner == k
                if sel.any():
                    pri[sel] = fn(points[sel])
            full.append(pri)
        full = np.concatenate(full, axis=1)
        return full, np.sum(full ** 2, axis=1)

    def lookup(x: np.ndarray):
        got = [cache.get((g, x[g].tobytes())) for g in range(x.shape[0])]
        chi = np.array([v[0] if v else np.inf for v in got])
        ql = np.array([v[1] if v else np.nan for v in got])
        qa = np.array([v[2] if v else np.nan for v in got])
        vals = np.array([v[3] if v else np.full(p_size, np.nan) for v in got])
        return chi, ql, qa, vals

    def envelope(found):
        """Each grid point's profile value: the smallest χ² of every member evaluated so
        far (any grid point's, Jacobian or trial) that meets its constraint within
        REACHED_LOG; an LM run that stalls in a side basin does not set the profile."""
        chi, ql, qa, vals = (np.array(a, copy=True) for a in found)
        if not cache:
            return chi, ql, qa, vals
        all_c = np.array([v[0] for v in cache.values()])
        all_l = np.log(np.array([v[1] for v in cache.values()]))
        all_a = np.log(np.array([v[2] for v in cache.values()]))
        keys = list(cache)
        for g in range(chi.size):
            ok = np.isfinite(all_c)
            if np.isfinite(cur["t_lr"][g]):
                ok &= np.abs(all_l - np.log(cur["t_lr"][g])) <= REACHED_LOG
            if np.isfinite(cur["t_ap"][g]):
                ok &= np.abs(all_a - np.log(cur["t_ap"][g])) <= REACHED_LOG
            if ok.any():
                i = int(np.flatnonzero(ok)[np.argmin(all_c[ok])])
                if all_c[i] < chi[g] or not np.isfinite(chi[g]):
                    v = cache[keys[i]]
                    chi[g], ql[g], qa[g], vals[g] = v[0], v[1], v[2], v[3]
        return chi, ql, qa, vals

    lm = BatchLM(residuals, rtol=1e-4, max_failures=2)
    # 1. The optimum the region is built around: every seed polished on the misfit alone.
    spaces = [space(s, dims) for s in seeds]
    d = spaces[0].dim
    k_s = len(seeds)
    cur.update(spaces=spaces, w=1.0, t_lr=np.full(k_s, np.nan), t_ap=np.full(k_s, np.nan))
    pol = lm.run(np.full((k_s, d), 0.5), budget - (tracker.members - m0),
                 label="polish", max_iterations=POLISH_ITERATIONS)
    chi_s, _, _, vals_s = lookup(pol.x)
    ok_s = np.isfinite(chi_s)
    if not ok_s[0]:
        raise SpecError("region: the best fit does not vibrate; no region to compute")
    seeds = [ParameterSet.from_vector(vals_s[i], n, body, aero, name=f"seed {i}")
             for i in range(k_s) if ok_s[i]]
    notes.append(f"seeds polished on the misfit ({pol.iterations} iterations, {pol.reason})")
    spaces = [space(s, dims) for s in seeds]
    ev0 = obj(spaces[0].ensemble(np.full((1, d), 0.5)), "region: best fit", residuals=True)
    n_t = obj.lengths.n_fft
    c = obj.exp.shape[1]
    win = int(ev0.misfit_window[0])
    scale = win / n_t  # misfit_cm2 counts n_t samples per channel; the data hold `win`
    rss0 = float(ev0.misfit_cm2[0]) * scale
    from_data = noise_cm is None
    if from_data:
        noise_cm = float(np.sqrt(rss0 / max(win * c - d - 1, 1)))
        noise_source = (f"residual of the best fit, corrected for {d + 1} fitted degrees "
                        f"of freedom ({win} x {c} samples)")
    elif not noise_source:
        noise_source = "given"
    # 2. Residuals that are not white (a model that is not the system: the twins are made
    # at dt 0.005 ms and tuned at 0.01; real folds are not the model) carry fewer
    # independent samples than they hold: χ² counts them as AR(1) noise of the residual's
    # lag-1 autocorrelation ρ1, i.e. × (1 − ρ1) / (1 + ρ1) (1 for white noise).
    res0 = ev0.misfit_residual[0].reshape(n_t, c)[:win]
    res0 = res0 - res0.mean(axis=0)
    rho1 = float(np.clip(np.sum(res0[1:] * res0[:-1]) / max(np.sum(res0 ** 2), 1e-300),
                         0.0, 0.99))
    white = (1.0 - rho1) / (1.0 + rho1)
    notes.append(f"best-fit residual lag-1 autocorrelation {rho1:.3f}: chi2 x {white:.3f} "
                 f"({win * c * white:.0f} effective samples of {win * c})")
    w = scale * white / noise_cm ** 2
    cur["record"] = True

    # 2b. The least asymmetric fits (a path from the best fit towards symmetry): LM on χ²
    # plus a Gaussian prior on the asymmetry of m and k (`asymmetry_prior`) of decreasing
    # σ (PRIOR_PATH), each stage from the last one's optimum, from four starts: the best fit
    # and the best fit made symmetric (`symmetrized`) under a prior on all of it, and the
    # best fit under a prior on its anterior/posterior asymmetry only and on its left/right
    # asymmetry only (the profile of one factor needs seeds where the other stays where the
    # data put it: a paralysis near Q_ap 1 but far from Q_lr 1). Every stage's optimum is a further
    # seed; the least asymmetric one within PATH_DELTA of the best fit is the second centre
    # of the grids, so that the region is searched between where the search drifted and
    # symmetry, not only around the former: a direction the edges do not constrain costs
    # nothing on the way back.
    q_best = np.array([v[0] for v in q_of(seeds[0].to_vector()[None], n, body, aero)])
    second = None
    sym_space = space(symmetrized(seeds[0]), dims)
    along = ("both", "both", "ap", "lr")
    x0 = point_of(sym_space, seeds[0])
    x = np.vstack([x0, np.full(d, 0.5), x0, x0])
    path: list[tuple[float, float, float, np.ndarray]] = []
    for sd in PRIOR_PATH:
        cache.clear()
        cur.update(spaces=[sym_space] * len(along), w=w, t_lr=np.full(len(along), np.nan),
                   t_ap=np.full(len(along), np.nan),
                   prior=[asymmetry_prior(sym_space, sd, a) for a in along])
        res = lm.run(x, budget - (tracker.members - m0), label=f"least asymmetric "
                     f"(prior log sd {sd:g})", max_iterations=PATH_ITERATIONS)
        cur["prior"] = None
        x = res.x
        chi_y, ql_y, qa_y, vals_y = lookup(x)
        path += [(chi_y[i], ql_y[i], qa_y[i], vals_y[i]) for i in range(len(along))
                 if np.isfinite(chi_y[i])]
        if res.reason == "member budget reached":
            break
    chi_ref = rss0 * white / noise_cm ** 2
    for k, p_y in enumerate(path):
        seeds.append(ParameterSet.from_vector(p_y[3], n, body, aero,
                                              name=f"least asymmetric {k}"))
        spaces.append(space(seeds[-1], dims))
    ok = [p for p in path if p[0] - chi_ref <= PATH_DELTA]
    if ok:
        second = min(ok, key=lambda p: np.log(p[1]) ** 2 + np.log(p[2]) ** 2)
        notes.append(f"least asymmetric fit within delta chi2 {PATH_DELTA:g} of the best "
                     f"fit (prior path log sd {', '.join(f'{v:g}' for v in PRIOR_PATH)}):"
                     f" Q_lr {second[1]:.3f}, Q_ap {second[2]:.3f}, delta chi2 "
                     f"{second[0] - chi_ref:+.1f}")
    else:
        notes.append(f"least asymmetric fits: none within delta chi2 {PATH_DELTA:g} of "
                     "the best fit")

    q_seed = np.array([q_of(s.to_vector()[None], n, body, aero) for s in seeds])[:, :, 0]
    g_lr, g_ap = grid(q_best[0], n_lr, span), grid(q_best[1], n_ap, span)
    if second is not None and np.hypot(np.log(second[1] / q_best[0]),
                                       np.log(second[2] / q_best[1])) >= SEPARATE_LOG:
        g_lr = merged([g_lr, grid(second[1], n_lr, span)])
        g_ap = merged([g_ap, grid(second[2], n_ap, span)])
    g_lr, g_ap = down_to_symmetry(g_lr), down_to_symmetry(g_ap)
    joint = [(a, b) for a in grid(q_best[0], n_joint, span)
             for b in grid(q_best[1], n_joint, span)]
    problems = ([("Q_lr", t, np.nan) for t in g_lr] + [("Q_ap", np.nan, t) for t in g_ap]
                + [("joint", a, b) for a, b in joint])
    kind = np.array([p[0] for p in problems])
    t_lr = np.array([p[1] for p in problems], dtype=float)
    t_ap = np.array([p[2] for p in problems], dtype=float)
    # Each grid point starts from the PROFILE_STARTS seeds nearest its target (log distance
    # on the plane): one LM run per start, all in the same launches.
    with np.errstate(invalid="ignore"):
        dist = (np.nan_to_num(np.log(t_lr[:, None] / q_seed[None, :, 0])) ** 2
                + np.nan_to_num(np.log(t_ap[:, None] / q_seed[None, :, 1])) ** 2)
    starts = np.argsort(dist, axis=1, kind="stable")[:, :min(PROFILE_STARTS, len(seeds))]
    prob = np.repeat(np.arange(len(problems)), starts.shape[1])
    cache.clear()
    cur.update(spaces=[spaces[s] for s in starts.ravel()], w=w, t_lr=t_lr[prob],
               t_ap=t_ap[prob])
    chi_best = rss0 * white / noise_cm ** 2

    def summary(x: np.ndarray, complete: bool, iterations: int) -> Region:
        # A grid point's value: the lowest of its starts' (each already its envelope).
        own = lookup(x)
        runs = envelope(own)
        short, pairs = shortfall(own[0], met_constraint(*own[:3], cur["t_lr"], cur["t_ap"]),
                                 prob)
        # `prob` holds each grid point's starts side by side.
        per = np.where(np.isfinite(runs[0]), runs[0], np.inf).reshape(len(problems), -1)
        pick = np.arange(len(problems)) * per.shape[1] + np.argmin(per, axis=1)
        chi, ql, qa, vals = (a[pick] for a in runs)
        m_chi, m_ql, m_qa, m_vals = (np.concatenate(a) for a in zip(*store, strict=True))
        # The best member found anywhere belongs to both profiles (Δχ² = 0 there), also
        # when it lies between grid values.
        b = int(np.argmin(m_chi))
        bc, bl, ba, bv = m_chi[b], m_ql[b], m_qa[b], m_vals[b]
        n_m = m_chi.size
        chi = np.concatenate([chi, [bc], m_chi])
        ql, qa = np.concatenate([ql, [bl], m_ql]), np.concatenate([qa, [ba], m_qa])
        vals = np.vstack([vals, bv[None], m_vals])
        kinds = np.concatenate([kind, ["optimum"], np.full(n_m, "member")])
        sigma, source, ref = noise_cm, noise_source, chi_best
        if from_data and bc < chi_best:
            # The profiles found a better fit than the polished seed: the noise estimate
            # comes from that fit's residual instead (χ² rescaled to it).
            chi = chi * chi_best / bc
            sigma *= np.sqrt(bc / chi_best)
            source = noise_source.replace("of the best fit", "of the best member the "
                                          "profiles found")
            ref = chi_best * chi_best / bc
            short *= chi_best / bc
        reg = _summarize(kinds, np.concatenate([t_lr, [bl], np.full(n_m, np.nan)]),
                         np.concatenate([t_ap, [ba], np.full(n_m, np.nan)]), ql, qa, chi,
                         vals, ref, level,
                         sigma, source, complete, tracker.members - m0,
                         time.perf_counter() - t0, iterations, notes, classifier,
                         (n, body, aero), short, pairs)
        if not from_data:
            dof = win * c * white - d - 1
            reg.goodness_of_fit = {"chi2_min": float(bc), "dof": float(dof),
                                   "p_value": float(chi2.sf(bc, dof))}
        return reg

    def progress(x: np.ndarray, it: int) -> None:
        if on_progress is not None:
            on_progress(summary(x, False, it))

    # 3. The profiles: every grid point's LM step in the same launch.
    res = lm.run(np.full((prob.size, d), 0.5), budget - (tracker.members - m0),
                 label="profiles", max_iterations=max_iterations, on_iteration=progress)
    notes.append(f"Levenberg-Marquardt over {len(problems)} grid points from "
                 f"{starts.shape[1]} seeds each: {res.reason} after {res.iterations} "
                 "iterations")
    return summary(res.x, res.reason != "member budget reached", res.iterations)


def _ensemble(spaces: list[Space], points: np.ndarray, owner: np.ndarray) -> Ensemble:
    """Members for points (M, D), point i in the space of problem owner[i]."""
    vals = np.empty((points.shape[0], spaces[0].base.to_vector().size))
    for s in np.unique([id(sp) for sp in spaces]):
        rows = np.flatnonzero(np.array([id(spaces[o]) == s for o in owner]))
        if rows.size:
            vals[rows] = spaces[int(owner[rows[0]])].ensemble(points[rows]).values
    b = spaces[0].base
    return Ensemble(vals, b.n, b.body, b.aero, validate=False)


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
    units), from its independent starts (`PROFILE_STARTS`), and the number of grid points
    with two or more starts that reached the same constraint (0.0, 0 without any). Model:
    each start stops an exponential shortfall of mean μ above the optimum. The range of k
    such runs has mean μ H_(k−1) (H the harmonic numbers), so each grid point gives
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


def _summarize(kind, t_lr, t_ap, ql, qa, chi, values, chi_best, level, noise_cm,
               noise_source, complete, members, wall_s, iterations, notes, classifier,
               model, short: float = 0.0, pairs: int = 0) -> Region:
    """The region of the points' (Q_lr, Q_ap, χ²) (module docstring): grid points (kind
    Q_lr, Q_ap, joint), the optimum and further members (kind member, no target). Each
    1-D profile is the lower envelope of every point over its Q (`lower_envelope`); the
    table keeps the grid points, the optimum and the members on an envelope (kind
    envelope)."""
    from ..classify import CANONICAL_CLASSES, default_classifier

    th1 = float(chi2.ppf(level, 1))
    th2 = float(chi2.ppf(level, 2))
    reached = met_constraint(chi, ql, qa, t_lr, t_ap)
    valid = np.isfinite(chi)  # read at the member's own Q (module docstring)
    chi_min = float(min(np.min(chi[valid], initial=np.inf), chi_best))
    delta = chi - chi_min
    # Profile values are upper bounds, `short` above the constrained optimum at most (95 %):
    # a point is judged by what its profile may be.
    judged = np.maximum(delta - short, 0.0)
    thr = np.where(kind == "joint", th2, th1)  # the optimum (Δχ² 0) is inside either way
    inside = valid & (judged <= thr)
    pieces: list[dict] = []
    hull: dict[str, list[float]] = {}
    on_envelope = np.zeros(kind.size, dtype=bool)
    for axis, q in (("Q_lr", ql), ("Q_ap", qa)):
        cand = np.flatnonzero(valid)
        idx = cand[lower_envelope(q[cand], delta[cand])]
        on_envelope[idx] = True
        ax_pieces = []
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
            ax_pieces.append({"axis": axis, "interval": [lo, hi],
                              # Q below 1 does not exist: a piece from symmetry is closed.
                              "open": bool((i == 0 and q[idx[0]] > np.exp(BIN_LOG))
                                           or j == idx.size - 1),
                              "points": int(sel.size),
                              "delta_chi2_min": float(delta[sel].min())})
        pieces += ax_pieces
        hull[axis] = ([min(p["interval"][0] for p in ax_pieces),
                       max(p["interval"][1] for p in ax_pieces)] if ax_pieces else [])
    joint = np.flatnonzero(kind == "joint")
    if joint.size:
        lrs, aps = np.unique(t_lr[joint]), np.unique(t_ap[joint])
        mask = np.zeros((lrs.size, aps.size), bool)
        where = {}
        for g in joint:
            a, b = np.searchsorted(lrs, t_lr[g]), np.searchsorted(aps, t_ap[g])
            mask[a, b] = inside[g]
            where[(a, b)] = g
        for comp in _components(mask):
            sel = np.array([where[ab] for ab in comp])
            pieces.append({"axis": "joint", "Q_lr": [float(ql[sel].min()), float(ql[sel].max())],
                           "Q_ap": [float(qa[sel].min()), float(qa[sel].max())],
                           "open": bool(any(a in (0, lrs.size - 1) or b in (0, aps.size - 1)
                                            for a, b in comp)),
                           "points": int(sel.size), "delta_chi2_min": float(delta[sel].min())})
    # The table: grid points, the optimum and the envelopes' members (not every member).
    keep = (kind != "member") | on_envelope
    kind = np.where(kind == "member", "envelope", kind)
    kind, t_lr, t_ap, ql, qa, chi, values, delta, judged, reached, inside = (
        a[keep] for a in (kind, t_lr, t_ap, ql, qa, chi, values, delta, judged, reached,
                          inside))
    valid = np.isfinite(chi)
    weight = np.where(valid, np.exp(-0.5 * judged), 0.0)
    clf = classifier if classifier is not None else default_classifier()
    probs = {k: float("nan") for k in CANONICAL_CLASSES}
    ok = valid & (weight > 0)
    if ok.any():
        p = clf.predict_proba(ql[ok], qa[ok])
        avg = (weight[ok, None] * p).sum(axis=0) / weight[ok].sum()
        probs = {str(k): float(v) for k, v in zip(clf.classes, avg, strict=True)}
    par_ok = valid & (judged <= th1)
    par_q: dict[str, float] = {}
    par = None
    if par_ok.any():
        cand = np.flatnonzero(par_ok)
        g = int(cand[np.argmin(np.log(ql[cand]) ** 2 + np.log(qa[cand]) ** 2)])
        par = ParameterSet.from_vector(values[g], *model, name="parsimonious")
        par_q = {"Q_lr": float(ql[g]), "Q_ap": float(qa[g]), "delta_chi2": float(delta[g]),
                 "delta_chi2_judged": float(judged[g]), "grid_point": g,
                 "rule": "least asymmetric set with delta chi2 (less the optimizer's "
                         "shortfall) within the 1-D threshold"}
    points = {"profile": kind, "target_Q_lr": t_lr, "target_Q_ap": t_ap, "Q_lr": ql,
              "Q_ap": qa, "chi2": chi, "delta_chi2": delta, "delta_chi2_judged": judged,
              "weight": weight,
              "reached": reached, "inside": inside,
              "complete": np.full(kind.size, complete)}
    return Region(level, float(noise_cm), noise_source, th1, th2, chi_min, points, pieces,
                  hull.get("Q_lr", []), hull.get("Q_ap", []), probs, par, par_q, complete,
                  int(members), float(wall_s), int(iterations), notes=list(notes),
                  shortfall_chi2=float(short), shortfall_pairs=int(pairs))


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


def read_tuned(folder: str | Path, option: str = "--tuned") -> dict[str, Any]:
    """A tune folder's region: report.json's `asymmetry_region`, `class_probabilities`,
    `point` and `waveform`, and region.parquet's grid points (`points`, a DataFrame).
    A folder without a region (tuned with --no-region, or not a tune folder) is refused
    with one line naming it."""
    import pandas as pd

    folder = Path(folder)
    rep_path = folder / "report.json"
    try:
        rep = json.loads(rep_path.read_text())
    except FileNotFoundError:
        raise SpecError(f"{option} {folder}: no report.json (not a tune folder)") from None
    except (OSError, ValueError) as exc:
        raise SpecError(f"{option} {rep_path}: cannot be read ({exc})") from None
    if not isinstance(rep, dict) or "asymmetry_region" not in rep:
        raise SpecError(f"{option} {folder}: report.json has no asymmetry_region (tuned with "
                        "--no-region?)")
    try:
        points = pd.read_parquet(folder / "region.parquet")
    except FileNotFoundError:
        raise SpecError(f"{option} {folder}: no region.parquet beside report.json") from None
    except Exception as exc:  # pyarrow's own errors: not a readable Parquet file
        raise SpecError(f"{option} {folder / 'region.parquet'}: cannot be read "
                        f"({type(exc).__name__})") from None
    return {"folder": str(folder), "waveform": rep.get("waveform", ""),
            "region": rep["asymmetry_region"],
            "class_probabilities": rep.get("class_probabilities", {}),
            "point": rep.get("point", {}), "points": points}
