"""The report of a tune (`tune.tune`): the final evaluation of the reported set, the
near-optimal spread, report.json's dict and report.md.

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
docs/model.md §5.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..model.ensemble import Ensemble
from ..model.params import ParameterSet, factors_on_nominal, layout
from ..plane.asymmetry import factors_from_arrays, fold_sides
from ..waveform import Waveform
from .objective import Objective, Tracker, pixel_cm_of
from .spec import Noise, TuneSpec
from .stage import StageResult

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
    near_optimal: np.ndarray | None = None  # (M, P) the members `uncertainty` spans
    region: Any = None  # region.Region when computed


def near_optimal(j: np.ndarray, fraction: float = NEAR_FRACTION, noise_j: float = 0.0
                 ) -> tuple[np.ndarray, float, float]:
    """(mask of the vibrating members with J ≤ (1 + fraction) J_best + noise_j, J_best,
    that threshold)."""
    ok = np.isfinite(j) & (j < 1e4)
    if not ok.any():
        return ok, float("nan"), float("nan")
    jb = float(np.min(j[ok]))
    threshold = jb * (1 + fraction) + noise_j + 1e-12
    return ok & (j <= threshold), jb, threshold


def uncertainty(values: np.ndarray, j: np.ndarray, n: int, body: str, aero: str,
                fraction: float = NEAR_FRACTION, noise_j: float = 0.0) -> dict[str, Any]:
    """Spread of the vibrating members with J ≤ (1 + fraction) J_best + noise_j, noise_j
    the objective's noise floor (`Objective.noise_floor`: what one pixel of measurement
    noise alone adds to J), so that a clip whose numbers the noise moves more (a short
    clip) admits more members."""
    near, jb, threshold = near_optimal(j, fraction, noise_j)
    if not near.any():
        return {"members": 0, "note": "no vibrating member"}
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


def finish(target: Waveform, best: ParameterSet, stages: list[StageResult], tracker: Tracker,
           spec: TuneSpec) -> TuneResult:
    """The final evaluation on the fit's lengths (`spec.fit`), the thesis' numbers,
    uncertainty and Q. The uncertainty's noise floor is that of `spec.noise` when given,
    else of one pixel of the waveform's stated scale (`noise_of_floor`)."""
    tol = spec.tol
    obj = Objective(target, spec.fit.lengths, tol, Tracker(time_weight=tracker.time_weight),
                    spec.dt_ms)
    ev = obj(Ensemble.from_sets([best]), "final", keep_aligned=True)
    # One computation: the numbers printed and `reached_tolerances` come from this same row,
    # which is the objective's own row for this member (the search and the report agree).
    final = ev.row(0)
    final["n_fft"] = obj.lengths.n_fft
    final["reached_tolerances"] = bool(ev.within(tol)[0])
    # The spread around the set reported: the stage that produced it (an earlier stage
    # when a later one was worse and its set was kept), else the last stage.
    last = next((s for s in reversed(stages) if s.best is best),
                stages[-1] if stages else None)
    noise_cm, noise_source = noise_of_floor(target, spec.noise)
    noise_j = obj.noise_floor(noise_cm)
    near = None
    if last is not None and last.objective is not None:
        vals, js = last.objective.archive()
        near = vals[near_optimal(js, noise_j=noise_j)[0]] if js.size else None
    unc = ({"members": 0} if last is None or last.objective is None else
           uncertainty(*last.objective.archive(), best.n, best.body, best.aero,
                       noise_j=noise_j))
    channels = list(target.channels)
    report: dict[str, Any] = {
        "waveform": target.source,
        "method": spec.method,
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
        # The camera noise the report's noise floor is computed at.
        "noise": {"cm": noise_cm, "source": noise_source, "objective": noise_j},
    }
    if best.n == 3:
        report["factors_on_nominal"] = {k: np.round(v, 6).tolist()
                                        for k, v in factors_on_nominal(best).items()}
    return TuneResult(best, stages, report, tracker, ev, obj, near_optimal=near)


def noise_of_floor(target: Waveform, noise: Noise) -> tuple[float, str]:
    """(cm, source) of the noise floor: the given noise, else one pixel of the scale the
    waveform states (NaN, and a floor of 0, where it states none)."""
    if noise.cm is not None:
        return noise.cm, noise.source
    return pixel_cm_of(target), "1 pixel of the waveform's stated scale (no noise given)"


def add_region(rep: dict[str, Any], reg: Any) -> None:
    """report.json's `asymmetry_region`, `class_probabilities` and the point reported: the
    parsimonious set inside the region (`region` module docstring), the best fit's Q kept
    under `best_fit`."""
    rep["asymmetry_region"] = reg.to_json()
    rep["class_probabilities"] = reg.class_probabilities
    rep["best_fit"] = {"Q_lr": rep["Q_lr"], "Q_ap": rep["Q_ap"], "Q": rep["Q"],
                       "fold_sides": rep["fold_sides"]}
    if reg.parsimonious is not None:
        ps = reg.parsimonious
        rep["point"] = {**reg.parsimonious_q, "source": "parsimonious.toml"}
        rep["Q"] = q_factors(ps)
        rep["Q_lr"], rep["Q_ap"] = rep["Q"]["Q_lr"], rep["Q"]["Q_ap"]
        rep["fold_sides"] = {k: float(v) for k, v in fold_sides(ps.m, ps.k).items()}
    else:
        rep["point"] = {"Q_lr": rep["Q_lr"], "Q_ap": rep["Q_ap"],
                        "rule": "best fit (no grid point inside the region)"}


def region_lines(rep: dict[str, Any]) -> list[str]:
    """The lines that lead report.md and the printed summary: the region and the class
    probabilities, then the point."""
    r = rep.get("asymmetry_region")
    if r is None:
        return []

    def iv(v: list) -> str:
        return f"[{v[0]:.3f}, {v[1]:.3f}]" if v else "(empty)"

    probs = rep["class_probabilities"]
    lines = [f"Region at level {r['level']:g} ({r['method']}; noise {r['noise_cm']:.5f} cm "
             f"rms, {r['noise_source']}){'' if r['complete'] else ' INCOMPLETE'}:",
             f"  Q_lr {iv(r['Q_lr'])}, Q_ap {iv(r['Q_ap'])}"]
    for p in r["pieces"]:
        where = (f"Q_lr {iv(p['Q_lr'])} x Q_ap {iv(p['Q_ap'])}" if p["axis"] == "joint"
                 else f"{p['axis']} {iv(p['interval'])}")
        lines.append(f"  piece ({p['axis']}): {where}" + (" open (reaches the grid's end)"
                                                          if p["open"] else ""))
    if r.get("optimizer_shortfall_chi2"):
        lines.append(f"  widened for the search: a profile value counts "
                     f"{r['optimizer_shortfall_chi2']:.1f} chi2 lower (the spread of the "
                     f"starts on {r['optimizer_shortfall_pairs']} grid points)")
    lines.append("  class probabilities over the region: " + ", ".join(
        f"{k} {v:.3f}" for k, v in sorted(probs.items(), key=lambda kv: -np.nan_to_num(kv[1]))))
    gof = r.get("goodness_of_fit")
    if gof and gof["p_value"] < 0.01:
        lines.append(f"  WARNING: the best fit is worse than the stated noise allows (chi2 "
                     f"{gof['chi2_min']:.0f} for {gof['dof']:.0f} degrees of freedom, p = "
                     f"{gof['p_value']:.2g}): the region is conditional on the basin found")
    pt = rep["point"]
    lines.append(f"  point: Q_lr {pt['Q_lr']:.3f}, Q_ap {pt['Q_ap']:.3f} ({pt.get('rule', '')}); "
                 f"best fit Q_lr {rep['best_fit']['Q_lr']:.3f}, Q_ap "
                 f"{rep['best_fit']['Q_ap']:.3f}")
    return lines


def report_markdown(rep: dict[str, Any]) -> str:
    """report.md: the same numbers for people."""
    f = rep["final"]
    tol = rep["tolerances"]
    lead = region_lines(rep)
    lines = [f"# Tuning report: {rep['waveform']}", ""]
    if lead:
        lines += ["## Where the waveform lies on the asymmetry plane", ""]
        lines += [ln.strip() if i == 0 else "- " + ln.strip() for i, ln in enumerate(lead)]
        lines += ["", "## Fit", ""]
    lines += [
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
    lines += ["", "## Asymmetry (docs/model.md §5)", "",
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
