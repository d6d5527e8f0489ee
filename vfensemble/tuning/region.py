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

Before the profiles, a path from the best fit towards symmetry (`path_to_symmetry`): LM on χ² plus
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
(`vfensemble.plane.classify`): the classifier's posteriors at every profile point, averaged with
the likelihood weights exp(−Δχ²/2).

The steps, each a function of its inputs: `polish_seeds`, `fit_noise` (σ and the AR(1)
factor), `path_to_symmetry`, `profile_grid` and the profiles' batched LM (`run_profiles`),
read out by `region_result.summarize` into a `Region`. The profile problem itself (pure
residuals at a given noise) is `profile.ProfileProblem`.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import chi2

from ..errors import SpecError
from ..model.params import ParameterSet
from ..waveform import Waveform
from .objective import Objective, Tracker
from .optimizers import BatchLM, LMResult
from .profile import Batch, Members, Prior, ProfileProblem, ProfileRun, q_of
from .region_result import (
    ProfilePoints,
    Region,
    RegionContext,
    met_constraint,
    shortfall,
    summarize,
)
from .space import Space, point_of, space
from .spec import FitSpec, Noise, RegionSpec

SPAN_LOG = 0.3  # grids reach exp(±0.3) (×0.74..×1.35) around the best fit's Q
# LM iterations for the seeds before the profiles (until converged, at most this many):
# profiles around a seed that is not at its optimum wander off with the first better member.
POLISH_ITERATIONS = 30
# σ (log units) of the Gaussian priors on the asymmetry of m and k along the path to the
# least asymmetric fits, weakest first: 0.3 costs one χ² unit per coordinate 35 % off its
# fold/segment mean (nothing where the edges constrain), 0.03 a hundred.
PRIOR_PATH = (0.3, 0.1, 0.03)
PATH_ITERATIONS = 8
# The path's starts and their priors: the best fit and the best fit made symmetric under a
# prior on all asymmetry; the best fit under one on its anterior/posterior asymmetry only,
# and on its left/right only (`asymmetry_prior`'s `along`).
PATH_ALONG = ("both", "both", "ap", "lr")
PATH_DELTA = 50.0  # χ² above the best fit within which a path point can centre grids
SEPARATE_LOG = 0.5 * SPAN_LOG  # a second centre closer than this adds no grid
# 1-D grids continue from their lowest value down to symmetry (Q = 1) in steps of at most
# this (log Q): symmetry is what a clinical reading asks about first, and a best fit that
# drifted along a direction the edges do not constrain leaves it beyond SPAN_LOG.
SYMMETRY_STEP_LOG = 0.1
# Starts per grid point: its nearest seeds. A constrained LM from one start stalls in the
# first side basin on its way; the envelope keeps the lower of the runs.
PROFILE_STARTS = 3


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


def asymmetry_prior(sp: Space, log_sd: float, along: str = "both") -> Prior:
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


@dataclass
class RegionRun:
    """What every step of one region shares: the objective (f0-profiled, on the fit's
    lengths), the space's coordinates, the member budget, the clock and count at the
    start, the notes for the report, and every member evaluated once the noise is known
    (`store`: each is an upper bound of both profiles at its own Q)."""

    objective: Objective
    dims: tuple
    budget: float
    m0: int
    t0: float
    notes: list[str] = field(default_factory=list)
    store: list[Members] = field(default_factory=list)

    @property
    def members(self) -> int:
        return self.objective.tracker.members - self.m0

    def lm(self, run: ProfileRun, x0: np.ndarray, label: str, iterations: int,
           on_iteration: Any = None) -> LMResult:
        """One batched LM over `run`'s problems from x0 (K, D) within the budget left."""
        return BatchLM(run.residuals, rtol=1e-4, max_failures=2).run(
            x0, self.budget - self.members, label=label, max_iterations=iterations,
            on_iteration=on_iteration)


@dataclass(frozen=True)
class NoiseFit:
    """The noise the region's χ² is read at (cm, where it came from, whether the best fit's
    residual gave it), the best fit's aligned window (samples × channels), its residual sum
    of squares there (cm²) and the AR(1) factor (1 − ρ1) / (1 + ρ1) (`fit_noise`)."""

    cm: float
    source: str
    from_data: bool
    window: int
    channels: int
    scale: float  # window / n_fft: `misfit_cm2` counts n_fft samples per channel
    rss: float
    white: float

    @property
    def weight(self) -> float:
        """w of `profile.ProfileProblem`: χ² per cm² of the misfit."""
        return self.scale * self.white / self.cm ** 2

    @property
    def chi_best(self) -> float:
        """The best fit's χ²."""
        return self.rss * self.white / self.cm ** 2


class RegionUnavailable(SpecError):
    """The profile region cannot be computed for this waveform (its best fit does not
    vibrate). `result`: the tune's fit without a region (`tuning.tune.tune` sets it), so
    that a caller with another answer keeps the fit."""

    result = None


@dataclass(frozen=True)
class ProfileGrid:
    """The profiles' grid points: kind (Q_lr, Q_ap, joint) and targets (NaN: free)."""

    kind: np.ndarray
    t_lr: np.ndarray
    t_ap: np.ndarray

    def __len__(self) -> int:
        return int(self.kind.size)


def polish_seeds(run: RegionRun, seeds: list[ParameterSet]) -> list[ParameterSet]:
    """Every seed polished on the misfit alone (the region is only as good as the optimum
    it is built around); those that vibrate, the best fit first."""
    spaces = [space(s, run.dims) for s in seeds]
    best = seeds[0]
    lm_run = ProfileRun(ProfileProblem(run.objective), Batch.free(spaces))
    pol = run.lm(lm_run, np.full((len(seeds), spaces[0].dim), 0.5), "polish",
                 POLISH_ITERATIONS)
    got = lm_run.lookup(pol.x)
    ok = np.isfinite(got.chi)
    if not ok[0]:
        raise RegionUnavailable("region: the best fit does not vibrate; no region to "
                                "compute")
    run.notes.append(f"seeds polished on the misfit ({pol.iterations} iterations, "
                     f"{pol.reason})")
    return [ParameterSet.from_vector(got.values[i], best.n, best.body, best.aero,
                                     name=f"seed {i}") for i in range(len(seeds)) if ok[i]]


def fit_noise(run: RegionRun, best: ParameterSet, noise: Noise) -> NoiseFit:
    """The noise of χ²: `noise` when given, else the best fit's residual corrected for its
    D + 1 fitted degrees of freedom, σ² = RSS / (L C − D − 1). Residuals that are not white
    (a model that is not the system: the twins are made at dt 0.005 ms and tuned at 0.01;
    real folds are not the model) carry fewer independent samples than they hold: χ²
    counts them as AR(1) noise of the residual's lag-1 autocorrelation ρ1, i.e.
    × (1 − ρ1) / (1 + ρ1) (1 for white noise)."""
    obj = run.objective
    sp = space(best, run.dims)
    d = sp.dim
    ev0 = obj(sp.ensemble(np.full((1, d), 0.5)), "region: best fit", residuals=True)
    n_t, c = obj.lengths.n_fft, obj.exp.shape[1]
    win = int(ev0.misfit_window[0])
    scale = win / n_t
    rss0 = float(ev0.misfit_cm2[0]) * scale
    if noise.cm is None:
        sigma = float(np.sqrt(rss0 / max(win * c - d - 1, 1)))
        source = (f"residual of the best fit, corrected for {d + 1} fitted degrees of "
                  f"freedom ({win} x {c} samples)")
    else:
        sigma, source = noise.cm, noise.source
    res0 = ev0.misfit_residual[0].reshape(n_t, c)[:win]
    res0 = res0 - res0.mean(axis=0)
    rho1 = float(np.clip(np.sum(res0[1:] * res0[:-1]) / max(np.sum(res0 ** 2), 1e-300),
                         0.0, 0.99))
    white = (1.0 - rho1) / (1.0 + rho1)
    run.notes.append(f"best-fit residual lag-1 autocorrelation {rho1:.3f}: chi2 x "
                     f"{white:.3f} ({win * c * white:.0f} effective samples of {win * c})")
    return NoiseFit(sigma, source, noise.cm is None, win, c, scale, rss0, white)


def path_to_symmetry(run: RegionRun, best: ParameterSet, nf: NoiseFit
                     ) -> tuple[list[ParameterSet], tuple[float, float] | None]:
    """The least asymmetric fits: LM on χ² plus a Gaussian prior on the asymmetry of m and
    k (`asymmetry_prior`) of decreasing σ (PRIOR_PATH), each stage from the last one's
    optimum, from the starts of PATH_ALONG (the profile of one factor needs seeds where the
    other stays where the data put it: a paralysis near Q_ap 1 but far from Q_lr 1).
    Returns every stage's optimum as a seed, and the (Q_lr, Q_ap) of the least asymmetric
    one within PATH_DELTA of the best fit (None without one): the second centre of the
    grids, so that the region is searched between where the search drifted and symmetry
    (a direction the edges do not constrain costs nothing on the way back)."""
    sym_space = space(symmetrized(best), run.dims)
    x0 = point_of(sym_space, best)
    x = np.vstack([x0, np.full(sym_space.dim, 0.5), x0, x0])
    problem = ProfileProblem(run.objective, nf.weight)
    path: list[Members] = []
    for sd in PRIOR_PATH:
        batch = Batch.free([sym_space] * len(PATH_ALONG),
                           [asymmetry_prior(sym_space, sd, a) for a in PATH_ALONG])
        lm_run = ProfileRun(problem, batch, run.store)
        res = run.lm(lm_run, x, f"least asymmetric (prior log sd {sd:g})", PATH_ITERATIONS)
        x = res.x
        got = lm_run.lookup(x)
        path.append(got.take(np.flatnonzero(np.isfinite(got.chi))))
        if res.reason == "member budget reached":
            break
    found = Members.concat(path)
    seeds = [ParameterSet.from_vector(found.values[k], best.n, best.body, best.aero,
                                      name=f"least asymmetric {k}") for k in range(len(found))]
    ok = np.flatnonzero(found.chi - nf.chi_best <= PATH_DELTA)
    if not ok.size:
        run.notes.append(f"least asymmetric fits: none within delta chi2 {PATH_DELTA:g} of "
                         "the best fit")
        return seeds, None
    k = int(ok[np.argmin(np.log(found.q_lr[ok]) ** 2 + np.log(found.q_ap[ok]) ** 2)])
    run.notes.append(f"least asymmetric fit within delta chi2 {PATH_DELTA:g} of the best "
                     f"fit (prior path log sd {', '.join(f'{v:g}' for v in PRIOR_PATH)}): "
                     f"Q_lr {found.q_lr[k]:.3f}, Q_ap {found.q_ap[k]:.3f}, delta chi2 "
                     f"{found.chi[k] - nf.chi_best:+.1f}")
    return seeds, (float(found.q_lr[k]), float(found.q_ap[k]))


def profile_grid(q_best: tuple[float, float], second: tuple[float, float] | None,
                 spec: RegionSpec) -> ProfileGrid:
    """The 1-D grids around the best fit's Q (and the second centre's, when it lies
    SEPARATE_LOG away or more), continued down to symmetry, and the joint grid."""
    g_lr, g_ap = grid(q_best[0], spec.n_lr), grid(q_best[1], spec.n_ap)
    if second is not None and np.hypot(np.log(second[0] / q_best[0]),
                                       np.log(second[1] / q_best[1])) >= SEPARATE_LOG:
        g_lr = merged([g_lr, grid(second[0], spec.n_lr)])
        g_ap = merged([g_ap, grid(second[1], spec.n_ap)])
    g_lr, g_ap = down_to_symmetry(g_lr), down_to_symmetry(g_ap)
    joint = [(a, b) for a in grid(q_best[0], spec.n_joint)
             for b in grid(q_best[1], spec.n_joint)]
    problems = ([("Q_lr", t, np.nan) for t in g_lr] + [("Q_ap", np.nan, t) for t in g_ap]
                + [("joint", a, b) for a, b in joint])
    return ProfileGrid(np.array([p[0] for p in problems]),
                       np.array([p[1] for p in problems], dtype=float),
                       np.array([p[2] for p in problems], dtype=float))


def grid_starts(g: ProfileGrid, seeds: list[ParameterSet]) -> np.ndarray:
    """Per grid point, the indices of the PROFILE_STARTS seeds nearest its target (log
    distance on the plane), (G, S)."""
    b = seeds[0]
    q_seed = np.array([q_of(s.to_vector()[None], b.n, b.body, b.aero) for s in seeds])[:, :, 0]
    with np.errstate(invalid="ignore"):
        dist = (np.nan_to_num(np.log(g.t_lr[:, None] / q_seed[None, :, 0])) ** 2
                + np.nan_to_num(np.log(g.t_ap[:, None] / q_seed[None, :, 1])) ** 2)
    return np.argsort(dist, axis=1, kind="stable")[:, :min(PROFILE_STARTS, len(seeds))]


@dataclass
class Profiles:
    """The profiles' LM run: every grid point from each of its starts (the starts of one
    grid point side by side, `owner` their grid point), and what a region is read with."""

    run: RegionRun
    lm_run: ProfileRun
    grid: ProfileGrid
    owner: np.ndarray
    noise: NoiseFit
    spec: RegionSpec
    model: tuple[int, str, str]

    def region(self, x: np.ndarray, complete: bool, iterations: int) -> Region:
        """The region of the starts' points x (K, D) so far (module docstring)."""
        own = self.lm_run.lookup(x)
        runs = self.lm_run.envelope(own)
        t_lr, t_ap = self.lm_run.batch.t_lr, self.lm_run.batch.t_ap
        short, pairs = shortfall(own.chi, met_constraint(own.chi, own.q_lr, own.q_ap, t_lr,
                                                         t_ap), self.owner)
        # A grid point's value: the lowest of its starts' (each already its envelope).
        per = np.where(np.isfinite(runs.chi), runs.chi, np.inf).reshape(len(self.grid), -1)
        grid_pts = runs.take(np.arange(len(self.grid)) * per.shape[1] + np.argmin(per, axis=1))
        members = Members.concat(self.run.store)
        # The best member found anywhere belongs to both profiles (Δχ² = 0 there), also
        # when it lies between grid values.
        b = int(np.argmin(members.chi))
        best = members.take(np.array([b]))
        pts = Members.concat([grid_pts, best, members])
        nf = self.noise
        ctx = RegionContext(self.spec.level, nf.cm, nf.source, nf.chi_best, self.model,
                            complete, self.run.members, time.perf_counter() - self.run.t0,
                            iterations, tuple(self.run.notes), short, pairs)
        chi, bc = pts.chi, float(best.chi[0])
        if nf.from_data and bc < nf.chi_best:
            # The profiles found a better fit than the polished seed: the noise estimate
            # comes from that fit's residual instead (χ² rescaled to it).
            chi = chi * nf.chi_best / bc
            ctx = replace(ctx, noise_cm=nf.cm * np.sqrt(bc / nf.chi_best),
                          noise_source=nf.source.replace(
                              "of the best fit", "of the best member the profiles found"),
                          chi_best=nf.chi_best * nf.chi_best / bc,
                          shortfall=short * (nf.chi_best / bc))
        nan = np.full(len(members), np.nan)
        reg = summarize(ProfilePoints(
            np.concatenate([self.grid.kind, ["optimum"], np.full(len(members), "member")]),
            np.concatenate([self.grid.t_lr, best.q_lr, nan]),
            np.concatenate([self.grid.t_ap, best.q_ap, nan]),
            pts.q_lr, pts.q_ap, chi, pts.values), ctx)
        if not nf.from_data:
            dof = nf.window * nf.channels * nf.white - self.lm_run.batch.spaces[0].dim - 1
            reg.goodness_of_fit = {"chi2_min": bc, "dof": float(dof),
                                   "p_value": float(chi2.sf(bc, dof))}
        return reg


def run_profiles(run: RegionRun, seeds: list[ParameterSet], g: ProfileGrid, nf: NoiseFit,
                 spec: RegionSpec) -> Region:
    """Every grid point from its nearest seeds (`grid_starts`), all in the same launches
    (one batched LM); `spec.on_progress` gets the region so far after every iteration."""
    starts = grid_starts(g, seeds)
    owner = np.repeat(np.arange(len(g)), starts.shape[1])
    spaces = [space(s, run.dims) for s in seeds]
    batch = Batch([spaces[s] for s in starts.ravel()], g.t_lr[owner], g.t_ap[owner])
    b = seeds[0]
    prof = Profiles(run, ProfileRun(ProfileProblem(run.objective, nf.weight), batch,
                                    run.store), g, owner, nf, spec, (b.n, b.body, b.aero))

    def progress(x: np.ndarray, it: int) -> None:
        if spec.on_progress is not None:
            spec.on_progress(prof.region(x, False, it))

    res = run.lm(prof.lm_run, np.full((owner.size, spaces[0].dim), 0.5), "profiles",
                 spec.max_iterations, progress)
    run.notes.append(f"Levenberg-Marquardt over {len(g)} grid points from "
                     f"{starts.shape[1]} seeds each: {res.reason} after {res.iterations} "
                     "iterations")
    return prof.region(res.x, res.reason != "member budget reached", res.iterations)


def profile_region(target: Waveform, seeds: list[ParameterSet],
                   spec: RegionSpec | None = None, fit: FitSpec | None = None,
                   noise: Noise | None = None) -> Region:
    """The region around `seeds[0]` (the best fit; further seeds: other near-optimal sets)
    for `target` (module docstring), members compared as `fit` says (default `FitSpec()`),
    at `noise` (not given: from the best fit's residual). `spec.on_progress` gets the
    region of the grid points computed so far (complete False) after every LM iteration."""
    spec, fit, noise = spec or RegionSpec(), fit or FitSpec(), noise or Noise()
    tracker = Tracker(time_weight=fit.time_weight)
    obj = Objective(target, fit.lengths, fit.tol, tracker, fit.dt_ms, fit_f0=True)
    run = RegionRun(obj, fit.dims, spec.budget, tracker.members, time.perf_counter())
    seeds = polish_seeds(run, seeds)
    nf = fit_noise(run, seeds[0], noise)
    best = seeds[0]
    ql, qa = q_of(best.to_vector()[None], best.n, best.body, best.aero)
    path, second = path_to_symmetry(run, best, nf)
    return run_profiles(run, seeds + path, profile_grid((ql[0], qa[0]), second, spec), nf,
                        spec)


def read_tuned(folder: str | Path, option: str = "--tuned") -> dict[str, Any]:
    """A tune folder's region: report.json's `asymmetry_region`, `class_probabilities`,
    `point` and `waveform`, and region.parquet's grid points (`points`, a DataFrame); of a
    folder the posterior answered, its 95 % region and draws
    (`posterior.report.read_posterior_folder`).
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
    posterior = (isinstance(rep, dict) and "asymmetry_region" not in rep
                 and "regions" in (rep.get("posterior") or {}))
    if not posterior and (not isinstance(rep, dict) or "asymmetry_region" not in rep):
        raise SpecError(f"{option} {folder}: report.json has no asymmetry_region (tuned with "
                        "--no-region?)")
    try:
        points = pd.read_parquet(folder / "region.parquet")
    except FileNotFoundError:
        raise SpecError(f"{option} {folder}: no region.parquet beside report.json") from None
    except Exception as exc:  # pyarrow's own errors: not a readable Parquet file
        raise SpecError(f"{option} {folder / 'region.parquet'}: cannot be read "
                        f"({type(exc).__name__})") from None
    if posterior:  # the posterior answered
        from ..posterior.report import read_posterior_folder

        return read_posterior_folder(folder, rep, points, option)
    return {"folder": str(folder), "waveform": rep.get("waveform", ""),
            "region": rep["asymmetry_region"],
            "class_probabilities": rep.get("class_probabilities", {}),
            "point": rep.get("point", {}), "points": points}
