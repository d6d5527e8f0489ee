"""`tune(...)`: the thesis stages and/or the global search against one waveform;
the report of what they reached is `report.finish`'s.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..ensemble import Ensemble
from ..errors import SpecError
from ..params import ParameterSet
from ..waveform import Waveform
from . import report
from .global_search import global_search
from .objective import FINE, SETTLED, Budget, Lengths, Objective, Tolerances, Tracker
from .region import SPAN_LOG, RegionSpec, profile_region, q_of
from .report import TuneResult, q_factors
from .space import DIMENSIONS, WIDE_DIMENSIONS
from .stage import StageResult
from .start import data_driven_start
from .thesis import thesis_tune

METHODS = ("thesis", "global", "both")
# Global step (in the [0, 1] coordinates) around a data-driven start: the start's basin is
# narrow; at the default 0.15 no member of 6000 improved on it (P1 twin, docs/tuning.md).
DATA_START_SIGMA = 0.04


def tune(target: Waveform, start: ParameterSet, *, method: str = "both",
         tol: Tolerances | None = None, budget: int | None = None, seed: int = 0,
         dt_ms: float | None = None,
         on_improve: Callable[[ParameterSet, dict, str], None] | None = None,
         data_start: bool = False, starts: int = 1, time_weight: float = 1.0,
         region: RegionSpec | None = None) -> TuneResult:
    """Tune `start` to `target` (cm) by `method` (thesis, global or both).

    Option `region`: then the region of the (Q_lr, Q_ap) plane the waveform allows
    (`region.profile_region` around the tuned set, the other starts' sets and the
    near-optimal sets farthest from it on the plane) is computed too, `TuneResult.region`,
    and the report leads with it (`report.add_region`); the CLI's default. Method both
    then runs the global search after the thesis stages even when they reach the
    tolerances.

    Option `data_start`: first move `start` to the data-driven start (`start.py`: rest
    positions, per-fold and common scalings, ζ_closed and Ps estimated from the waveform),
    and the global search from there (method global or both; the thesis stages, whose
    σ and ρ steps the start already takes, are not run); the start, the global search and
    the final report then use `objective.SETTLED` (60 ms onset dropped), and the global
    search searches
    WIDE_DIMENSIONS (d per layer, ζ) with a step of DATA_START_SIGMA around the start.

    Option `starts`: that many global searches (seeds seed, seed + 1, ...), the budget split
    evenly, the lowest J kept (`_portfolio`); the near-optimal members of all of them give
    the uncertainty (measured on the twins: docs/tuning.md). Neither option is the default.

    Option `time_weight`: w of the time-domain term of J (objective module docstring) for
    every objective of the tune, the final report included."""
    if method not in METHODS:
        raise SpecError(f"--method: expected one of {', '.join(METHODS)}, got {method!r}")
    if budget is not None and budget < 1:
        raise SpecError(f"--budget: must be a positive number of members, got {budget}")
    if target.data.shape[1] != 2 * start.n:
        raise SpecError(f"{target.source}: {target.data.shape[1]} channels, but the model has "
                        f"{start.n} segments per fold ({2 * start.n} channels)")
    if not (np.isfinite(time_weight) and time_weight > 0):
        raise SpecError(f"--time-weight: must be a finite number > 0, got {time_weight!r}")
    if starts < 1:
        raise SpecError(f"--starts: must be a positive number of global searches, got {starts}")
    if data_start and method == "thesis":
        raise SpecError("--data-start: runs the data-driven start and the global search; "
                        "use --method global or both")
    if target.units != "cm":
        raise SpecError(f"{target.source}: units {target.units!r}; tune needs cm "
                        "(convert pixels with a stated scale first)")
    tol = tol or Tolerances()
    trajectory: list[dict] = []

    def improved(ps: ParameterSet, row: dict, stage: str) -> None:
        # Parameter trajectory for the recording: the best set after each improvement.
        trajectory.append({"members_total": tracker.members, "stage": stage,
                           "objective": row["objective"], "values": ps.to_vector()})
        if on_improve is not None:
            on_improve(ps, row, stage)

    tracker = Tracker(budget=Budget(budget), on_improve=improved, time_weight=time_weight)
    stages: list[StageResult] = []
    best = start
    lengths: Lengths = SETTLED if data_start else FINE
    g_opts = {"dims": WIDE_DIMENSIONS, "sigma0": DATA_START_SIGMA} if data_start else {}
    if data_start:
        stages.append(data_driven_start(target, start, tracker, tol, lengths=lengths,
                                        dt_ms=dt_ms))
        best = start = stages[-1].best
    if method in ("thesis", "both") and not data_start:
        stages += thesis_tune(target, start, tol, tracker, dt_ms)
        best = stages[-1].best if stages else start
    reached = bool(stages) and stages[-1].reached
    # With a region the thesis stages' "within tolerances" is not enough: the region is
    # only as good as the optimum it is built around, and 1 px of noise lets the first set
    # within ε_f, ε_h, ε_A lie far from it, so method both always hands over then.
    run_global = method == "global" or (method == "both" and (
        data_start or not reached or region is not None))
    if method == "thesis" and stages and not reached:
        stages[-1].actions.append("method thesis: global search not run (use --method both "
                                  "to hand over automatically)")
    if run_global:
        left = int(tracker.remaining) if budget is not None else 6000 * starts
        if left >= 16 * starts:
            stages.append(_portfolio(target, best, tol, tracker, left, seed, starts, dt_ms,
                                     lengths, g_opts))
            if stages[-1].row["objective"] <= _final_j(stages[:-1]):
                best = stages[-1].best
            else:
                stages[-1].actions.append(f"global: no better than the {stages[-2].name} "
                                          "stage; kept its set")
        else:
            stages.append(StageResult("global", best, stages[-1].row if stages else {}, 0, 0.0,
                                      False, ["global: budget exhausted before the search"]))
    out = report.finish(target, best, stages, tracker, tol, dt_ms, method, lengths)
    out.trajectory = trajectory
    if region is not None:
        dims = WIDE_DIMENSIONS if data_start else DIMENSIONS
        others = [a for s in stages if s.best is best for a in s.alternatives]
        seeds = [best] + others + _far_seeds(out, best)
        out.region = profile_region(
            target, seeds, lengths=lengths, tol=tol, dims=dims, dt_ms=dt_ms,
            level=region.level, noise_cm=region.noise_cm, noise_source=region.noise_source,
            n_lr=region.n_lr, n_ap=region.n_ap, n_joint=region.n_joint,
            max_iterations=region.max_iterations,
            budget=region.budget,
            time_weight=time_weight, on_progress=region.on_progress)
        report.add_region(out.report, out.region)
    return out


def _far_seeds(res: TuneResult, best: ParameterSet, count: int = 2) -> list[ParameterSet]:
    """Up to `count` near-optimal members of the tune (`report.uncertainty`'s set) farthest
    from `best` on the (Q_lr, Q_ap) plane, at least half a grid span away: other basins
    for the profiles to start from."""
    near = res.near_optimal
    if near is None or near.shape[0] == 0:
        return []
    ql, qa = q_of(near, best.n, best.body, best.aero)
    q0l, q0a = q_of(best.to_vector()[None], best.n, best.body, best.aero)
    dist = np.hypot(np.log(ql / q0l[0]), np.log(qa / q0a[0]))
    out = []
    for i in np.argsort(-dist)[:count]:
        if dist[i] >= 0.5 * SPAN_LOG:
            out.append(ParameterSet.from_vector(near[i], best.n, best.body, best.aero,
                                                name="near-optimal"))
    return out


def _portfolio(target: Waveform, base: ParameterSet, tol: Tolerances, tracker: Tracker,
               budget: int, seed: int, starts: int, dt_ms: float | None, lengths: Lengths,
               g_opts: dict) -> StageResult:
    """`starts` independent global searches from `base` (seeds seed, seed + 1, ...), the
    budget split evenly; the one with the lowest J wins. The near-optimal members of all of
    them give the uncertainty: a Q_lr that differs between local optima of similar J is not
    pinned by the data, and the spread says so."""
    runs: list[StageResult] = []
    m0 = tracker.members
    hook = tracker.on_improve
    best_j = [np.inf]

    def forward(ps: ParameterSet, row: dict, stage: str) -> None:
        # A later start's improvements count only once they beat every earlier start, so
        # params.toml always holds the best set so far.
        if hook is not None and row["objective"] < best_j[0]:
            best_j[0] = row["objective"]
            hook(ps, row, stage)

    tracker.on_improve = forward
    # Kept back: one member per start for judging the starts' sets at the end.
    share = budget - (starts if starts > 1 else 0)
    try:
        for k in range(starts):
            # The last search also gets what the others left unspent.
            per = share // starts if k < starts - 1 else share - (tracker.members - m0)
            runs.append(global_search(target, base, tol, tracker, budget=per, seed=seed + k,
                                      dt_ms=dt_ms, lengths=lengths, **g_opts))
    finally:
        tracker.on_improve = hook
    if starts == 1:
        return runs[0]
    # Judged as the final report will judge the set: simulated itself, not stretched in
    # time (the f0 profile agrees with it only to the integration error).
    judge = Objective(target, lengths, tol, Tracker(time_weight=tracker.time_weight), dt_ms)
    plain = judge(Ensemble.from_sets([r.best for r in runs]), "global: portfolio").objective
    tracker.budget.charge(len(runs))
    win = int(np.argmin(plain))
    best = runs[win]
    actions = [f"global start {k + 1} of {starts} (seed {seed + k}, {r.members} members): "
               f"J {plain[k]:.4g} (search {r.row['objective']:.4g}), Q_lr "
               f"{q_factors(r.best)['Q_lr']:.4f}" + (" (kept: lowest J)" if k == win else "")
               for k, r in enumerate(runs)]
    for r in runs:
        if r is not best and r.objective is not None and best.objective is not None:
            best.objective.archive_values += r.objective.archive_values
            best.objective.archive_j += r.objective.archive_j
    actions += [a for r in runs for a in r.actions]
    records = [{"kind": "start", "start": k + 1, "seed": seed + k, "members": r.members,
                "objective": float(plain[k]), "search_objective": r.row["objective"],
                "Q_lr": q_factors(r.best)["Q_lr"], "kept": k == win}
               for k, r in enumerate(runs)]
    records += [rec for r in runs for rec in r.records]
    return StageResult("global", best.best, best.row, sum(r.members for r in runs) + starts,
                       sum(r.wall_s for r in runs), best.reached, actions, best.objective,
                       records, [r.best for r in runs if r is not best])


def _final_j(stages: list[StageResult]) -> float:
    """J of the set the stages before the global search hand over (the thesis' fine stage
    or the data-driven start): the search's set replaces it only when no worse."""
    done = [s for s in stages if s.name in ("fine", "start")]
    return done[-1].row.get("objective", np.inf) if done else np.inf


