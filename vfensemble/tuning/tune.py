"""`tune(...)`: the thesis stages and/or the global search against one waveform, the
report of what they reached (`report.finish`), then the steps after the fit: the region
of the asymmetry plane (`region.profile_region`). A step is a function of the fit's
result and the `TuneSpec`, run when its spec field is set.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from ..errors import SpecError
from ..model.ensemble import Ensemble
from ..model.params import ParameterSet
from ..waveform import Waveform
from . import report
from .global_search import global_search
from .objective import Budget, Objective, Tracker
from .profile import q_of
from .region import SPAN_LOG, RegionUnavailable, profile_region
from .region_result import Region
from .report import TuneResult, q_factors
from .spec import TuneSpec
from .stage import StageResult
from .start import data_driven_start
from .thesis import thesis_tune

# Members of one global search when the tune has no budget.
GLOBAL_BUDGET = 6000


def tune(target: Waveform, start: ParameterSet, spec: TuneSpec | None = None, *,
         on_improve: Callable[[ParameterSet, dict, str], None] | None = None,
         **options: Any) -> TuneResult:
    """Tune the parameter set `start` until its observed edges match `target`.

    What runs is chosen by `spec` (a `TuneSpec`), or by its fields given as keyword
    `options`, e.g. `tune(wf, ps, method="global", budget=600)`:

    - `method`: "thesis" (the staged tuning of the thesis, docs/tuning.md), "global" (the
      batched global search) or "both" (the global search after the thesis stages even when
      they reach their tolerances).
    - `region` (a `RegionSpec`): the profile-likelihood region of the (Q_lr, Q_ap) plane the
      waveform allows is computed too (`TuneResult.region`), and the report leads with it.
      The CLI asks for it by default; its `--region-method posterior` (the default) answers
      with the amortized posterior instead (`vfensemble.posterior`, docs/posterior.md) and
      keeps this region as the fallback.
    - `data_start`: first move `start` to the data-driven start (rest positions, per-fold
      and common scalings, ζ_closed and Ps estimated from the waveform), then search from
      there with the onset dropped (`objective.SETTLED`) over the wide dimensions.
    - `starts`: that many global searches (seeds seed, seed + 1, ...), the budget split
      evenly, the lowest J kept; their near-optimal members give the uncertainty.
    - `time_weight`: w of the time-domain term of the objective J (docs/tuning.md).
    - `noise` (a `Noise`): the camera noise σ (cm) the region and the report's noise floor
      use; not given: the region estimates it from the best fit and says so.

    Args:
        target: the experiment, six edge waveforms (samples, 2n) in cm at its frame rate.
        start: the set the search starts from (n segments per fold matching `target`).
        spec: the frozen tuning configuration; None: `TuneSpec` built from `options`.
        on_improve: called as `on_improve(set, row, stage)` after every improvement of the
            best set (the CLI writes params.toml from it, so an interrupted tune keeps it).
        **options: `TuneSpec` fields, when `spec` is None.

    Returns:
        TuneResult: the best set, every stage's result, the report dict (report.json's
        content), the objective history, the near-optimal members and, if asked, the region.

    Raises:
        SpecError: `target` has 2m channels for a model of n != m segments, or is not in cm
            (pixel waveforms need a stated scale first), or an option is out of range.
        RegionUnavailable: the region was asked for and its best fit does not vibrate
            (the fit without a region is the exception's `result`).
    """
    spec = TuneSpec.of(spec, **options)
    if target.data.shape[1] != 2 * start.n:
        raise SpecError(f"{target.source}: {target.data.shape[1]} channels, but the model has "
                        f"{start.n} segments per fold ({2 * start.n} channels)")
    if target.units != "cm":
        raise SpecError(f"{target.source}: units {target.units!r}; tune needs cm "
                        "(convert pixels with a stated scale first)")
    trajectory: list[dict] = []

    def improved(ps: ParameterSet, row: dict, stage: str) -> None:
        # Parameter trajectory for the recording: the best set after each improvement.
        trajectory.append({"members_total": tracker.members, "stage": stage,
                           "objective": row["objective"], "values": ps.to_vector()})
        if on_improve is not None:
            on_improve(ps, row, stage)

    tracker = Tracker(budget=Budget(spec.budget), on_improve=improved,
                      time_weight=spec.time_weight)
    stages, best = _fit(target, start, spec, tracker)
    out = report.finish(target, best, stages, tracker, spec)
    out.trajectory = trajectory
    if spec.region is not None:
        try:
            out.region = region_step(target, out, spec)
        except RegionUnavailable as exc:
            exc.result = out  # the fit stays: the caller may have another answer
            raise
        report.add_region(out.report, out.region)
    return out


def _fit(target: Waveform, start: ParameterSet, spec: TuneSpec, tracker: Tracker
         ) -> tuple[list[StageResult], ParameterSet]:
    """The stages of the fit (the data-driven start or the thesis stages, then the global
    search where the method asks for it) and the set they hand on (the global search's
    only when no worse than what it started from)."""
    stages: list[StageResult] = []
    if spec.data_start:
        stages.append(data_driven_start(target, start, tracker, spec.tol,
                                        lengths=spec.fit.lengths, dt_ms=spec.dt_ms))
    elif spec.method in ("thesis", "both"):
        stages += thesis_tune(target, start, spec.tol, tracker, spec.dt_ms)
    best = stages[-1].best if stages else start
    reached = bool(stages) and stages[-1].reached
    # With a region the thesis stages' "within tolerances" is not enough: the region is
    # only as good as the optimum it is built around, and 1 px of noise lets the first set
    # within ε_f, ε_h, ε_A lie far from it, so method both always hands over then.
    run_global = spec.method == "global" or (spec.method == "both" and (
        spec.data_start or not reached or spec.region is not None))
    if spec.method == "thesis" and stages and not reached:
        stages[-1].actions.append("method thesis: global search not run (use --method both "
                                  "to hand over automatically)")
    if not run_global:
        return stages, best
    left = int(tracker.remaining) if spec.budget is not None else GLOBAL_BUDGET * spec.starts
    if left < 16 * spec.starts:
        stages.append(StageResult("global", best, stages[-1].row if stages else {}, 0, 0.0,
                                  False, ["global: budget exhausted before the search"]))
        return stages, best
    stages.append(_portfolio(target, best, tracker, spec, left))
    if stages[-1].row["objective"] <= _final_j(stages[:-1]):
        return stages, stages[-1].best
    stages[-1].actions.append(f"global: no better than the {stages[-2].name} stage; kept "
                              "its set")
    return stages, best


def region_step(target: Waveform, res: TuneResult, spec: TuneSpec) -> Region:
    """The region around the tuned set (`spec.region`), seeded by the other local optima
    its stage ended in and the tune's near-optimal sets farthest from it (`_far_seeds`)."""
    best = res.best
    others = [a for s in res.stages if s.best is best for a in s.alternatives]
    seeds = [best] + others + _far_seeds(res, best)
    return profile_region(target, seeds, spec.region, spec.fit, spec.noise)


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


def _portfolio(target: Waveform, base: ParameterSet, tracker: Tracker, spec: TuneSpec,
               budget: int) -> StageResult:
    """`starts` independent global searches from `base` (seeds seed, seed + 1, ...), the
    budget split evenly; the one with the lowest J wins. The near-optimal members of all of
    them give the uncertainty: a Q_lr that differs between local optima of similar J is not
    pinned by the data, and the spread says so."""
    runs: list[StageResult] = []
    seed, starts = spec.seed, spec.starts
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
            runs.append(global_search(target, base, tracker, spec.fit, spec.search,
                                      budget=per, seed=seed + k))
    finally:
        tracker.on_improve = hook
    if starts == 1:
        return runs[0]
    # Judged as the final report will judge the set: simulated itself, not stretched in
    # time (the f0 profile agrees with it only to the integration error).
    judge = Objective(target, spec.fit.lengths, spec.tol,
                      Tracker(time_weight=tracker.time_weight), spec.dt_ms)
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


