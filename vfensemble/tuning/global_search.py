"""Global search: CMA-ES (`optimizers.CMA`) over the bounded space of `space.py`, one
ensemble launch per generation, IPOP restarts, then a least-squares polish and basin hops.

IPOP restarts (Auger & Hansen 2005): from the best point so far, population doubled and
step size reset, at most RESTARTS times, whenever a run stalls (no relative improvement of
1e-4 in `SearchSpec.stall_generations` generations) or the strategy stops by its own
criteria, while member budget is left. Draws come from the `cma` package's seeded
generator and the kernel is deterministic, so a run is repeatable for a given seed.

Local phase: the last `SearchSpec.polish_fraction` (half) of the budget goes to a
Levenberg-Marquardt polish (`optimizers.BatchLM`, one problem) from the best point (J is
a sum of squares, `scoring.score(residuals=True)`; near a minimum a Gauss-Newton step gets
in a few launches what CMA-ES needs hundreds of generations for), then to basin hops
(Wales & Doye 1997) around the best point, each ended by a short polish: the landscape is
a crowd of narrow basins (contact patterns, regimes), where a polished hop reaches a
neighbouring basin's floor in a few hundred members.

The objective runs with the f0 profile (`objective.Objective(fit_f0=True)`). The polish
is the in-house batched Levenberg-Marquardt, chosen by a measurement against scipy's
`least_squares` (benchmarks/results/polish.md).
"""

from __future__ import annotations

import numpy as np

from ..model.params import ParameterSet
from ..waveform import Waveform
from .objective import Objective, Tracker
from .optimizers import CMA, BatchLM, Residuals, finite_rows
from .space import Space, space
from .spec import FitSpec, SearchSpec
from .stage import StageResult

HOP_SIGMA = 0.03
HOP_BUDGET = 600
RESTARTS = 4  # IPOP restarts after the first run, while budget is left


def objective_residuals(obj: Objective, sp: Space, stage: str) -> Residuals:
    """The residual function of `optimizers` for `obj` over `sp` (J = |r|²)."""
    def residuals(points: np.ndarray, owner: np.ndarray, label: str
                  ) -> tuple[np.ndarray, np.ndarray]:
        ev = obj(sp.ensemble(points), f"{stage}: {label}", residuals=True)
        return finite_rows(ev.residual, ev.objective), ev.objective
    return residuals


def polish(obj: Objective, sp: Space, x0: np.ndarray, budget: int, label: str = "polish"
           ) -> tuple[float, np.ndarray, int, str]:
    """Levenberg-Marquardt polish (`optimizers.BatchLM`, one problem) of J from x0 for at
    most `budget` members: (J, x, members used, why it stopped). The one polish of the
    package: against scipy's least_squares with a one-launch Jacobian it reached a lower J
    from 4 of 6 perturbed twin starts in 1.7 times less wall time
    (benchmarks/results/polish.md)."""
    out = BatchLM(objective_residuals(obj, sp, label)).run(x0, budget, label)
    return float(out.cost[0]), out.x[0], out.members, out.reason


def min_polish_budget(sp: Space) -> int:
    """Fewest members worth a polish: one Jacobian and a few steps."""
    return sp.dim + 4


def global_search(target: Waveform, base: ParameterSet, tracker: Tracker,
                  fit: FitSpec | None = None, search: SearchSpec | None = None, *,
                  budget: int = 6000, seed: int = 0) -> StageResult:
    """CMA-ES from `base` (the centre of the space `fit.dims`) for at most `budget` members
    with IPOP restarts, then the local phase (module docstring). `records`: one dict per
    CMA-ES run (run, population, generations, members, reason, best_objective), then the
    polish's and the hops'."""
    fit, search = fit or FitSpec(), search or SearchSpec()
    sp = space(base, fit.dims)
    obj = Objective(target, fit.lengths, fit.tol, tracker, fit.dt_ms, fit_f0=True)
    m0, t0 = tracker.members, tracker.wall_s
    d = sp.dim
    lam = max(16, 4 + int(3 * np.log(d)))
    actions: list[str] = []
    records: list[dict] = []
    # The centre (the base set) first, so the search never returns worse than its start.
    ev = obj(sp.ensemble(np.full((1, d), 0.5)), "global: start")
    best = (float(ev.objective[0]), np.full(d, 0.5))
    if not ev.sustained[0]:
        actions.append("global: the start set does not vibrate; the search begins from it "
                       "with non-vibrating members penalized")
    local = int(search.polish_fraction * budget)
    local = local if local >= min_polish_budget(sp) else 0  # too small: CMA-ES spends it
    for run in range(RESTARTS + 1):
        left = budget - local - (tracker.members - m0)
        if left < lam:
            break
        best, rec = _cma_run(obj, sp, best, (lam, search.sigma0, seed + 1000 * run),
                             left, search.stall_generations, f"global: run {run + 1}")
        records.append({"kind": "cma", "run": run + 1, **rec})
        actions.append(f"global run {run + 1} (population {lam}): {rec['reason']}; best J "
                       f"{best[0]:.4g}")
        if rec["reason"].startswith("member budget"):
            break
        lam *= 2
    if search.polish_fraction > 0 and budget - (tracker.members - m0) >= min_polish_budget(sp):
        _local_phase(obj, sp, best, budget - (tracker.members - m0), seed, (records, actions))
    # The objective's best member over every call (masses as compared, f0-profiled): at
    # least as good as the runs' best, which only counts improvements of 1e-4 relative.
    ps = obj.best_set.replace(name=f"{base.name or 'set'} (global)")
    r = obj.best_row
    return StageResult("global", ps, r, tracker.members - m0, tracker.wall_s - t0,
                       fit.tol.met_row(r), actions, obj, records)


def _local_phase(obj: Objective, sp: Space, best: tuple[float, np.ndarray], budget: int,
                 seed: int, out: tuple[list[dict], list[str]]) -> tuple[float, np.ndarray]:
    """The polish from the best point, then basin hops, for at most `budget` members; their
    records and actions appended to `out`; the best (J, x)."""
    records, actions = out
    used0 = obj.tracker.members
    j_before = best[0]
    j, x, used, why = polish(obj, sp, best[1], budget, label="global: polish")
    if j < best[0]:
        best = (j, x)
    records.append({"kind": "polish", "members": used, "reason": why,
                    "objective_before": j_before, "best_objective": best[0]})
    actions.append(f"global polish (Levenberg-Marquardt): {why} ({used} members); J "
                   f"{j_before:.4g} -> {best[0]:.4g}")
    rng = np.random.default_rng(seed)
    best, rec = _hops(obj, sp, best, rng, budget - (obj.tracker.members - used0))
    if rec["hops"]:
        records.append({"kind": "hops", **rec})
        actions.append(f"global hops (basin hopping, step {HOP_SIGMA:g}): "
                       f"{rec['accepted']} of {rec['hops']} accepted ({rec['members']} "
                       f"members); J {rec['objective_before']:.4g} -> {best[0]:.4g}")
    return best


def _hops(obj: Objective, sp: Space, best: tuple[float, np.ndarray],
          rng: np.random.Generator, budget: int) -> tuple[tuple[float, np.ndarray], dict]:
    """Perturb the best point by N(0, HOP_SIGMA²) per coordinate, polish for at most
    HOP_BUDGET members, keep it when J is lower; until `budget` is spent."""
    hops, accepted, used = 0, 0, 0
    j_start = best[0]
    while budget - used >= min_polish_budget(sp):
        hops += 1
        x0 = np.clip(best[1] + HOP_SIGMA * rng.standard_normal(sp.dim), 0.0, 1.0)
        j, x, n, _ = polish(obj, sp, x0, min(HOP_BUDGET, budget - used),
                            label=f"global: hop {hops}")
        used += n
        if n == 0:
            break
        if j < best[0]:
            best, accepted = (j, x), accepted + 1
    return best, {"hops": hops, "accepted": accepted, "members": used,
                  "objective_before": j_start, "best_objective": best[0]}


def _cma_run(obj: Objective, sp: Space, best: tuple[float, np.ndarray],
             strategy: tuple[int, float, int], budget: int, stall_generations: int,
             label: str) -> tuple[tuple[float, np.ndarray], dict]:
    """One CMA-ES run of `strategy` (population, step, seed) centred on the best point so
    far; returns the (J, x) best over this run and the runs before, and its record."""
    lam, sigma0, seed = strategy
    es = CMA(best[1], sigma0, lam, seed)
    best_j, best_x = best
    used, stall, reason = 0, 0, ""
    while not reason:
        if used + lam > budget:
            reason = f"member budget reached after {es.generation} generations ({used} members)"
            break
        x = es.ask()
        ev = obj(sp.ensemble(x), f"{label} generation {es.generation + 1}")
        used += lam
        es.tell(x, ev.objective)
        i = int(np.argmin(ev.objective))
        if ev.objective[i] < best_j * (1 - 1e-4):
            best_j, best_x, stall = float(ev.objective[i]), x[i].copy(), 0
        else:
            stall += 1
        if stall >= stall_generations:
            reason = (f"no improvement in {stall} generations; stopped after {es.generation} "
                      "generations")
        elif es.stopped():
            reason = f"CMA-ES stop ({es.stopped()}) after {es.generation} generations"
    return (best_j, best_x), {"population": lam, "generations": es.generation,
                              "members": used, "reason": reason, "best_objective": best_j}
