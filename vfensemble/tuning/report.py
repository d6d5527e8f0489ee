"""`tune(...)`: the thesis stages and/or the global search against one waveform, and the
report of what they reached (issue 5 section 1).

The global stage's row holds the numbers of its f0-profiled comparison (the member
stretched in time, `objective` module docstring); the final row simulates the reported set
itself, as `simulate --params` does, so the two can differ by the integration error.

The final set's numbers are the search objective's own row for that set on the thesis' fine
lengths (280 ms simulated, 256 ms of experiment, 512-point FFT on the member's own aligned
window; shortened for a shorter waveform), under the keys `f_err_hz`, `h_err_max_cm`,
`A_err_max_cm`; `reached_tolerances` is read from those same numbers. The uncertainty comes
from the near-optimal members (J within 5 % of the best plus the objective's noise floor,
the J that one pixel of measurement noise alone gives) the final stage evaluated: the
spread (min, max, std) of every parameter's factor on nominal and of (Q_lr, Q_ap) of
MODEL.md section 5.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..asymmetry import factors_from_arrays, fold_sides
from ..ensemble import Ensemble
from ..errors import SpecError
from ..params import ParameterSet, factors_on_nominal, layout
from ..waveform import Waveform
from .global_search import WIDE_DIMENSIONS, global_search
from .objective import FINE, SETTLED, Lengths, Objective, Tolerances, Tracker, pixel_cm_of
from .start import data_driven_start
from .thesis import StageResult, thesis_tune

METHODS = ("thesis", "global", "both")
# Global step (in the [0, 1] coordinates) around a data-driven start: the start's basin is
# narrow; at the default 0.15 no member of 6000 improved on it (P1 twin).
DATA_START_SIGMA = 0.04
NEAR_FRACTION = 0.05


@dataclass
class TuneResult:
    """The tuned set, every stage's result, the report dict and the objective history."""

    best: ParameterSet
    stages: list[StageResult]
    report: dict[str, Any]
    tracker: Tracker
    final_eval: Any = None
    final_objective: Objective | None = None
    trajectory: list[dict] = field(default_factory=list)


def uncertainty(values: np.ndarray, j: np.ndarray, n: int, body: str, aero: str,
                fraction: float = NEAR_FRACTION, noise_j: float = 0.0) -> dict[str, Any]:
    """Spread of the vibrating members with J ≤ (1 + fraction) J_best + noise_j, noise_j
    the objective's noise floor (`Objective.noise_floor`: what one pixel of measurement
    noise alone adds to J), so that a clip whose numbers the noise moves more (a short
    clip) admits more members."""
    ok = np.isfinite(j) & (j < 1e4)
    if not ok.any():
        return {"members": 0, "note": "no vibrating member"}
    jb = float(np.min(j[ok]))
    threshold = jb * (1 + fraction) + noise_j + 1e-12
    near = ok & (j <= threshold)
    ens = Ensemble(values[near], n, body, aero, validate=False)
    q = factors_from_arrays(ens["m"], ens["k"])
    out: dict[str, Any] = {"members": int(near.sum()), "fraction": fraction,
                           "noise_objective": noise_j, "threshold": threshold,
                           "best_objective": jb}
    for key in ("Q_lr", "Q_ap"):
        v = np.asarray(q[key])
        out[key] = {"min": float(v.min()), "max": float(v.max()), "std": float(v.std())}
    for key, v in fold_sides(ens["m"], ens["k"]).items():
        out[key] = {"min": float(v.min()), "max": float(v.max()), "std": float(v.std())}
    lay = layout(n)
    vals = values[near]
    spread = {}
    for ci, col in enumerate(lay.columns):
        v = vals[:, ci]
        if np.ptp(v) > 0:
            spread[col] = {"min": float(v.min()), "max": float(v.max()),
                           "rel_std": float(v.std() / max(abs(v.mean()), 1e-300))}
    out["parameters"] = spread
    return out


def q_factors(ps: ParameterSet) -> dict[str, float]:
    q = factors_from_arrays(ps.m, ps.k)
    return {k: float(v) for k, v in q.items()}


def tune(target: Waveform, start: ParameterSet, *, method: str = "both",
         tol: Tolerances | None = None, budget: int | None = None, seed: int = 0,
         dt_ms: float | None = None,
         on_improve: Callable[[ParameterSet, dict, str], None] | None = None,
         data_start: bool = False, starts: int = 1, time_weight: float = 1.0) -> TuneResult:
    """Tune `start` to `target` (cm) by `method` (thesis, global or both).

    Option `data_start`: first move `start` to the data-driven start (`start.py`: rest
    positions, per-fold and common scalings, ζ_closed and Ps estimated from the waveform),
    and the global search from there (method global or both; the thesis stages, whose
    σ and ρ steps the start already takes, are not run); the start, the global search and
    the final report then use `objective.SETTLED` (60 ms onset dropped), and the global
    search searches
    WIDE_DIMENSIONS (d per layer, ζ) with a step of DATA_START_SIGMA around the start.

    Option `starts`: that many global searches (seeds seed, seed + 1, ...), the budget split
    evenly, the lowest J kept (`_portfolio`); the near-optimal members of all of them give
    the uncertainty. Measured on the twins (data_start, 4 starts, 8000 members, 75-91 s
    on 2 cores), Q_lr tuned / true: P1 1.082 / 1.167, U1 1.201 / 1.140, U2 1.459 / 1.199,
    U4 3.096 / 1.667 (README, "Speed", tuning). Neither option is the default.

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

    tracker = Tracker(budget=budget, on_improve=improved, time_weight=time_weight)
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
    run_global = method == "global" or (method == "both" and (data_start or not reached))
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
                stages[-1].actions.append("global: no better than the thesis stages; kept "
                                          "their set")
        else:
            stages.append(StageResult("global", best, stages[-1].row if stages else {}, 0, 0.0,
                                      False, ["global: budget exhausted before the search"]))
    out = finish(target, best, stages, tracker, tol, dt_ms, method, lengths)
    out.trajectory = trajectory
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
    tracker.members += len(runs)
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
    return StageResult("global", best.best, best.row, sum(r.members for r in runs) + starts,
                       sum(r.wall_s for r in runs), best.reached, actions, best.objective)


def _final_j(stages: list[StageResult]) -> float:
    fine = [s for s in stages if s.name == "fine"]
    return fine[-1].row.get("objective", np.inf) if fine else np.inf


def finish(target: Waveform, best: ParameterSet, stages: list[StageResult], tracker: Tracker,
           tol: Tolerances, dt_ms: float | None, method: str,
           lengths: Lengths = FINE) -> TuneResult:
    """The final evaluation on fine lengths (or `lengths`), the thesis' numbers,
    uncertainty and Q."""
    obj = Objective(target, lengths, tol, Tracker(time_weight=tracker.time_weight), dt_ms)
    ev = obj(Ensemble.from_sets([best]), "final", keep_aligned=True)
    # One computation: the numbers printed and `reached_tolerances` come from this same row,
    # which is the objective's own row for this member (issue 5 problems 1 and 2).
    final = ev.row(0)
    final["n_fft"] = obj.lengths.n_fft
    final["reached_tolerances"] = bool(ev.within(tol)[0])
    # The spread around the set reported: the stage that produced it (an earlier stage
    # when a later one was worse and its set was kept), else the last stage.
    last = next((s for s in reversed(stages) if s.best is best),
                stages[-1] if stages else None)
    noise_j = obj.noise_floor(pixel_cm_of(target))
    unc = ({"members": 0} if last is None or last.objective is None else
           uncertainty(*last.objective.archive(), best.n, best.body, best.aero,
                       noise_j=noise_j))
    channels = list(target.channels)
    report: dict[str, Any] = {
        "waveform": target.source,
        "method": method,
        "time_weight": tracker.time_weight,
        "short_clip": bool(obj.short),
        "tolerances": {"f_hz": tol.f_hz, "h_cm": tol.h_cm, "A_cm": tol.a_cm},
        "channels": channels,
        "stages": [{"name": s.name, "members": s.members, "wall_s": s.wall_s,
                    "reached_tolerances": s.reached, "actions": s.actions,
                    **{k: s.row.get(k) for k in ("objective", "f_err_hz", "h_err_max_cm",
                                                 "A_err_max_cm", "h_err_cm", "A_err_cm",
                                                 "time_rms_cm", "spectral_cm")}}
                   for s in stages],
        "final": final,
        "members_evaluated": tracker.members,
        "wall_s": tracker.wall_s,
        "Q": q_factors(best),
        "Q_lr": q_factors(best)["Q_lr"],
        "Q_ap": q_factors(best)["Q_ap"],
        # Which fold carries the asymmetry (Q_lr is a max/min and does not say).
        "fold_sides": {k: float(v) for k, v in fold_sides(best.m, best.k).items()},
        "uncertainty": unc,
    }
    if best.n == 3:
        report["factors_on_nominal"] = {k: np.round(v, 6).tolist()
                                        for k, v in factors_on_nominal(best).items()}
    return TuneResult(best, stages, report, tracker, ev, obj)


def report_markdown(rep: dict[str, Any]) -> str:
    """report.md: the same numbers for people."""
    f = rep["final"]
    tol = rep["tolerances"]
    lines = [f"# Tuning report: {rep['waveform']}", "",
             f"method **{rep['method']}**, {rep['members_evaluated']} members evaluated in "
             f"{rep['wall_s']:.1f} s" + (" — SHORT CLIP: fewer than 3 cycles, f0 from the "
                                          "short-clip fit" if rep["short_clip"] else ""), "",
             "| stage | members | wall (s) | f~ (Hz) | max abs h~ (cm) | max abs A~ (cm) | "
             "objective | tolerances |", "|---|---|---|---|---|---|---|---|"]

    def num(v: Any, fmt: str) -> str:
        return "-" if v is None or (isinstance(v, float) and not np.isfinite(v)) \
            else format(v, fmt)
    for s in rep["stages"]:
        lines.append(f"| {s['name']} | {s['members']} | {s['wall_s']:.1f} | "
                     f"{num(s['f_err_hz'], '+.3f')} | {num(s['h_err_max_cm'], '.4f')} | "
                     f"{num(s['A_err_max_cm'], '.4f')} | {num(s['objective'], '.3g')} | "
                     f"{'met' if s['reached_tolerances'] else 'not met'} |")
    lines.append(f"| **final** | | | {num(f.get('f_err_hz'), '+.3f')} | "
                 f"{num(f.get('h_err_max_cm'), '.4f')} | {num(f.get('A_err_max_cm'), '.4f')} | "
                 f"{num(f.get('objective'), '.3g')} | "
                 f"{'met' if f['reached_tolerances'] else 'not met'} |")
    lines += ["", f"Tolerances: eps_f {tol['f_hz']} Hz, eps_h {tol['h_cm']} cm, "
              f"eps_A {tol['A_cm']} cm.", "", "## Per channel (final)", "",
              "| channel | h~ (cm) | A~ (cm) |", "|---|---|---|"]
    for c, h, a in zip(rep["channels"], f.get("h_err_cm", []), f.get("A_err_cm", []),
                       strict=False):
        lines.append(f"| {c} | {num(h, '+.4f')} | {num(a, '+.4f')} |")
    u = rep["uncertainty"]
    lines += ["", "## Asymmetry (MODEL.md section 5)", "",
              f"Q_lr = {rep['Q_lr']:.4f}, Q_ap = {rep['Q_ap']:.4f}; right/left sums: "
              f"mass {rep['fold_sides']['m_right_over_left']:.4f}, stiffness "
              f"{rep['fold_sides']['k_right_over_left']:.4f}"]
    if u.get("members"):
        lines.append(f"near-optimal members (J within {100 * u['fraction']:g} % of the best "
                     f"plus the noise floor {u['noise_objective']:.3g}): "
                     f"{u['members']}; Q_lr {u['Q_lr']['min']:.4f}..{u['Q_lr']['max']:.4f}, "
                     f"Q_ap {u['Q_ap']['min']:.4f}..{u['Q_ap']['max']:.4f}")
    lines += ["", "## What the automation did", ""]
    for s in rep["stages"]:
        for a in s["actions"] or ["(nothing to report)"]:
            lines.append(f"- {s['name']}: {a}")
    return "\n".join(lines) + "\n"
