"""The thesis' two tuning stages, automated (docs/model.md §4, thesis chapter 4).

Coarse stage (90 ms simulated, 64 ms of experiment, 128-point FFT), four steps, each one
small ensemble over its parameter group in one kernel launch, keeping the member best by the
step's criterion (the current set is always a member, so a step never makes things worse):

1. m and (k, κ) on a 5 × 5 grid around the frequency prediction f ∝ √(k/m): |f̃|;
2. (k, κ) and Ps, 5 × 5: the first-harmonic amplitudes, rms Ã (plus 0.2 |f̃|/ε_f);
3. κ_s, c, a shift of every rest position d and ζ_closed (the damping in contact, eqs.
   4.2-4.4), 3 × 3 × 3 × 3: collision duration (closed fraction per segment) and
   time-domain amplitude h̃;
4. m_L × s, m_R / s, 7 values: the left/right phase difference of the first harmonics;

back to step 1 whenever the first-harmonic frequency moves (|f̃| above 2 ε_f, the 128-point
FFT's accuracy, after step 2-4).

Fine stage (280 ms, 256 ms, 512-point FFT), only m, k, κ change (docs/model.md §4, as
the thesis ran it on H1, eq. 5.7 -> 5.9):
(1) all m × ρ, all k and κ / ρ, ρ on a grid around the prediction ρ0 = f_model / f_exp,
until |f̃| ≤ ε_f; (2) per fold α **and segment** i, m^α_βi, k^α_βi and that segment's κ
(`segment_factors`) × σ^α_i, for the channels outside ε_h or ε_A only, on a grid around
σ0 = A_model/A_exp (`_sigma_family`), until every |h̃| ≤ ε_h and |Ã| ≤ ε_A (minimax of
the normalized errors, which also keeps |f̃| ≤ ε_f). Every σ of a channel within the
tolerances stays 1.

Thesis start (`thesis_start`): a start set without the damping switch (ζ_closed = ζ_open,
as the nominal set of eq. 3.10) gets ζ_open 0.4 and ζ_closed `THESIS_ZETA_CLOSED` in
contact (eqs. 4.2-4.4; every Appendix A set uses ζ_closed 0.6-0.8).

Where the thesis needed a human (the model stops vibrating) this never stops: a grid whose
best member is the current set narrows its step; a start that does not vibrate is searched
over Ps and stiffness; a stage that ends outside the tolerances says so and hands over to
the global search (`handover`). Every such decision is logged in `actions`.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..model.ensemble import Ensemble
from ..model.params import ParameterSet
from ..waveform import Waveform
from .objective import (
    COARSE,
    FINE,
    BudgetExhausted,
    Evaluation,
    Objective,
    Tolerances,
    Tracker,
)
from .stage import StageResult

MIN_STEP = 1e-3  # a ρ or σ step below 0.1 %: the stage has stalled, hand over
COARSE_ROUNDS = 4  # the coarse steps repeated while the frequency moves, at most
FINE_ROUNDS = 5  # the fine stage's rounds of ρ then σ iterations, at most
FINE_ITERATIONS = 8  # ρ (or σ) iterations per round, at most
THESIS_ZETA_OPEN = 0.4
# The middle of Appendix A's ζ_closed (0.6-0.8); the coarse stage's step 3 moves it.
THESIS_ZETA_CLOSED = 0.7


def thesis_start(ps: ParameterSet, zeta_open: float = THESIS_ZETA_OPEN,
                 zeta_closed: float = THESIS_ZETA_CLOSED) -> ParameterSet:
    """`ps` with the damping switch of eqs. 4.2-4.4 when it has none (ζ_closed = ζ_open
    everywhere): ζ_open `zeta_open`, ζ_closed `zeta_closed` for every cover mass; a set
    that switches already is returned as it is."""
    if not np.allclose(ps.zeta_closed, ps.zeta_open):
        return ps
    return ps.replace(zeta_open=np.full_like(ps.zeta_open, zeta_open),
                      zeta_closed=np.full_like(ps.zeta_closed, zeta_closed))


def family(base: ParameterSet, size: int, **factors: np.ndarray) -> Ensemble:
    """`size` members of `base` with fields multiplied by per-member factors (broadcast to
    (size, *field_shape)); `d_shift` adds a shift (cm) to every rest position."""
    fields = {}
    shift = factors.pop("d_shift", None)
    for name, f in factors.items():
        base_val = np.asarray(getattr(base, name), dtype=np.float64)
        f = np.asarray(f, dtype=np.float64)
        f = f.reshape(f.shape + (1,) * (base_val.ndim + 1 - f.ndim))
        fields[name] = base_val[None] * f
    if shift is not None:
        fields["d"] = np.asarray(base.d)[None] + np.asarray(shift).reshape(-1, 1, 1, 1)
    return Ensemble.from_arrays(base.n, base.body, base.aero, base=base, size=size, **fields)


def _fold(values: np.ndarray, n: int) -> np.ndarray:
    """Per-fold factors (N, 2) -> (N, 2, 1, 1) for (N, 2, 2, n) fields."""
    return values[:, :, None, None]


def _pick(obj: Objective, ens: Ensemble, crit: Callable[[Evaluation], np.ndarray],
          stage: str) -> tuple[int, Evaluation, np.ndarray]:
    ev = obj(ens, stage)
    c = np.where(ev.sustained, crit(ev), np.inf)
    return int(np.argmin(c)), ev, c


def _grid2(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    aa, bb = np.meshgrid(a, b, indexing="ij")
    return aa.ravel(), bb.ravel()


def _nan0(x: np.ndarray) -> np.ndarray:
    return np.where(np.isfinite(x), x, 0.0)


def _rms(x: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore"):
        return np.sqrt(np.nanmean(np.where(np.isfinite(x), x, 0.0) ** 2, axis=1))


def vibrating_start(obj: Objective, cur: ParameterSet, ev: Evaluation, actions: list[str],
                    stage: str) -> tuple[ParameterSet, Evaluation]:
    """A stage's start set and its evaluation: `cur` itself when it vibrates, else the
    set `find_vibration` finds (re-evaluated); `cur` unchanged when none is found."""
    if ev.sustained[0]:
        return cur, ev
    found = find_vibration(obj, cur, actions, stage)
    if found is None:
        return cur, ev
    return found, obj(Ensemble.from_sets([found]), f"{stage}: start")


def find_vibration(obj: Objective, cur: ParameterSet, actions: list[str], stage: str
                   ) -> ParameterSet | None:
    """A start set that does not vibrate: scan Ps × (k, κ) widely; None if none vibrates."""
    ps_f, k_f = _grid2(np.geomspace(0.5, 3.0, 7), np.geomspace(0.4, 1.6, 5))
    ens = family(cur, ps_f.size, Ps=ps_f, k=k_f, kappa=k_f)
    i, ev, c = _pick(obj, ens, lambda e: e.objective, stage)
    if not np.isfinite(c[i]):
        actions.append(f"{stage}: no member of a 7 x 5 Ps x stiffness scan vibrates")
        return None
    actions.append(f"{stage}: the start set does not vibrate; a Ps x stiffness scan found "
                   f"one that does (Ps x{ps_f[i]:.3g}, k, kappa x{k_f[i]:.3g})")
    return ens.member(i)


def coarse_stage(target: Waveform, start: ParameterSet, tol: Tolerances, tracker: Tracker,
                 dt_ms: float | None = None) -> StageResult:
    """The four coarse steps (module docstring), repeated while the frequency moves."""
    obj = Objective(target, COARSE, tol, tracker, dt_ms)
    m0, t0 = tracker.members, tracker.wall_s
    actions: list[str] = []
    cur, ev = vibrating_start(obj, start, obj(Ensemble.from_sets([start]), "coarse: start"),
                              actions, "coarse")
    if not ev.sustained[0]:
        return StageResult("coarse", cur, ev.row(0), tracker.members - m0,
                           tracker.wall_s - t0, False, actions, obj)
    row = ev.row(0)
    spans = {1: 0.15, 2: 0.15, 3: 1.0, 4: 0.15}
    f_move = 2.0 * tol.f_hz
    u5 = np.linspace(-1.0, 1.0, 5)
    for rnd in range(COARSE_ROUNDS):
        changed = False
        step = 1
        while step <= 4:
            s = spans[step]
            if step == 1:
                rho = float(np.nanmean(np.array(row["model_f0_hz"], dtype=float))
                            / np.nanmean(np.array(row["exp_f0_hz"], dtype=float)))
                rho = rho if np.isfinite(rho) and rho > 0 else 1.0
                mu, nu = _grid2(rho * np.exp(s * u5), np.exp(s * u5) / rho)
                mu, nu = np.append(mu, 1.0), np.append(nu, 1.0)
                ens = family(cur, mu.size, m=mu, k=nu, kappa=nu)

                def crit(e: Evaluation) -> np.ndarray:
                    return np.abs(e.f_tilde_hz)
            elif step == 2:
                nu, pf = _grid2(np.exp(s * u5), np.exp(2 * s * u5))
                ens = family(cur, nu.size, k=nu, kappa=nu, Ps=pf)

                def crit(e: Evaluation) -> np.ndarray:
                    return _rms(e.a_tilde_cm) / tol.a_cm + 0.2 * np.abs(e.f_tilde_hz) / tol.f_hz
            elif step == 3:
                g3 = np.array([-1.0, 0.0, 1.0])
                ks, cc, dd, zc = (a.ravel() for a in np.meshgrid(
                    np.exp(0.4 * s * g3), np.exp(0.7 * s * g3), 0.005 * s * g3,
                    np.exp(0.3 * s * g3), indexing="ij"))
                ens = family(cur, ks.size, kappa_s=ks, c=cc, d_shift=dd, zeta_closed=zc)

                def crit(e: Evaluation) -> np.ndarray:
                    return (_rms(e.h_tilde_cm) / tol.h_cm
                            + np.mean(np.abs(_nan0(e.closed_err)), axis=1) / 0.05
                            + 0.2 * np.abs(e.f_tilde_hz) / tol.f_hz)
            else:
                sv = np.exp(s * np.linspace(-1.0, 1.0, 7))
                fac = np.stack([sv, 1.0 / sv], axis=1)
                ens = family(cur, sv.size, m=_fold(fac, cur.n))

                def crit(e: Evaluation) -> np.ndarray:
                    return (np.mean(np.abs(_nan0(e.phase_lr_err_deg)), axis=1) / 10.0
                            + 0.5 * _rms(e.a_tilde_cm) / tol.a_cm
                            + 0.2 * np.abs(e.f_tilde_hz) / tol.f_hz)
            i, ev, c = _pick(obj, ens, crit, f"coarse: round {rnd + 1} step {step}")
            if not np.isfinite(c[i]):
                spans[step] = s / 2
                actions.append(f"coarse round {rnd + 1} step {step}: no member vibrates; "
                               f"step narrowed to {spans[step]:.3g}, set kept")
                step += 1
                continue
            new = ens.member(i)
            moved_from = row["f_err_hz"]
            kept = np.allclose(new.to_vector(), cur.to_vector())
            if kept:
                spans[step] = s / 2  # the current set won: look closer next time
            else:
                changed = True
                cur, row = new, ev.row(i)
            if step > 1 and not kept and abs(row["f_err_hz"]) > f_move:
                actions.append(f"coarse round {rnd + 1} step {step}: frequency moved "
                               f"(f~ {moved_from:+.3g} -> {row['f_err_hz']:+.3g} Hz): back to "
                               "step 1")
                step = 1
                continue
            step += 1
        if not changed:
            break
    reached = abs(row["f_err_hz"]) <= f_move
    return StageResult("coarse", cur, row, tracker.members - m0, tracker.wall_s - t0,
                       reached, actions, obj)


def fine_stage(target: Waveform, start: ParameterSet, tol: Tolerances, tracker: Tracker,
               dt_ms: float | None = None, fallback: ParameterSet | None = None
               ) -> StageResult:
    """ρ and σ^α_i iterations (module docstring) until the three tolerances hold.
    `records`: one dict per accepted ρ or σ step and a last one with the products
    ("total": ρ, σ (2, n))."""
    obj = Objective(target, FINE, tol, tracker, dt_ms)
    m0, t0 = tracker.members, tracker.wall_s
    actions: list[str] = []
    cur = start
    ev = obj(Ensemble.from_sets([cur]), "fine: start")
    if not ev.sustained[0] and fallback is not None:
        actions.append("fine: the coarse result does not vibrate over 280 ms: backed off to "
                       "the coarse stage's start set")
        cur = fallback
        ev = obj(Ensemble.from_sets([cur]), "fine: start")
    cur, ev = vibrating_start(obj, cur, ev, actions, "fine")
    if not ev.sustained[0]:
        return StageResult("fine", cur, ev.row(0), tracker.members - m0,
                           tracker.wall_s - t0, False, actions, obj)
    row = ev.row(0)

    def minimax(e: Evaluation) -> np.ndarray:
        big = np.inf
        return np.maximum.reduce([np.abs(e.f_tilde_hz) / tol.f_hz,
                                  np.max(np.abs(np.where(np.isfinite(e.h_tilde_cm),
                                                         e.h_tilde_cm, big)), axis=1) / tol.h_cm,
                                  np.max(np.abs(np.where(np.isfinite(e.a_tilde_cm),
                                                         e.a_tilde_cm, big)), axis=1) / tol.a_cm])

    done = tol.met_row

    s_rho, s_sig = 0.02, 0.08
    rho_total = 1.0
    sigma_total = np.ones((2, cur.n))
    records: list[dict] = []
    for rnd in range(FINE_ROUNDS):
        if done(row) or min(s_rho, s_sig) < MIN_STEP:
            break
        for it in range(FINE_ITERATIONS):
            if abs(row["f_err_hz"]) <= tol.f_hz:
                break
            rho0 = float(np.nanmean(np.array(row["model_f0_hz"], dtype=float))
                         / np.nanmean(np.array(row["exp_f0_hz"], dtype=float)))
            rho = np.append(rho0 * (1.0 + s_rho * np.linspace(-1.0, 1.0, 7)), 1.0)
            ens = family(cur, rho.size, m=rho, k=1.0 / rho, kappa=1.0 / rho)
            i, ev, cr = _pick(obj, ens, lambda e: np.abs(e.f_tilde_hz),
                              f"fine: round {rnd + 1} rho {it + 1}")
            if not np.isfinite(cr[i]) or rho[i] == 1.0:
                s_rho /= 2
                actions.append(f"fine round {rnd + 1} rho {it + 1}: no better vibrating "
                               f"member; rho step narrowed to {s_rho:.3g}")
                if s_rho < MIN_STEP:
                    break
                continue
            cur, row = ens.member(i), ev.row(i)
            rho_total *= rho[i]
            records.append({"kind": "rho", "round": rnd + 1, "iteration": it + 1,
                            "rho": float(rho[i]), "objective": row["objective"]})
            s_rho = max(s_rho * 0.3, 1e-4)
        for it in range(FINE_ITERATIONS):
            if done(row):
                break
            ens, sig = _sigma_family(cur, row, tol, s_sig)
            i, ev, cr = _pick(obj, ens, minimax, f"fine: round {rnd + 1} sigma {it + 1}")
            if not np.isfinite(cr[i]) or np.all(sig[i] == 1.0):
                s_sig /= 2
                actions.append(f"fine round {rnd + 1} sigma {it + 1}: no better vibrating "
                               f"member; sigma step narrowed to {s_sig:.3g}")
                if s_sig < MIN_STEP:
                    break
                continue
            cur, row = ens.member(i), ev.row(i)
            sigma_total *= sig[i]
            records.append({"kind": "sigma", "round": rnd + 1, "iteration": it + 1,
                            "sigma": sig[i].tolist(), "objective": row["objective"]})
            s_sig = max(s_sig * 0.5, 2e-3)
    reached = done(row)
    if not reached:
        actions.append(f"fine: tolerances not reached (f~ {row['f_err_hz']:+.3g} Hz, "
                       f"max|h~| {row['h_err_max_cm']:.3g} cm, max|A~| "
                       f"{row['A_err_max_cm']:.3g} cm): hand over to the global search")
    records.append({"kind": "total", "rho": rho_total, "sigma": sigma_total.tolist()})
    return StageResult("fine", cur, row, tracker.members - m0, tracker.wall_s - t0,
                       reached, actions, obj, records)


def segment_factors(sig: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Factors of the fine stage's σ per fold and segment, `sig` (K, 2, n): for m and k
    (K, 2, 1, n) (both layers) and for κ (K, 2, 1, n + 1), κ_{i+1} moving with segment i
    (the thesis leaves the choice open; this one reproduces eq. 5.9, whose dorsal segment
    moves κ_4 only)."""
    k_n, _, n = sig.shape
    mk = sig[:, :, None, :]
    kap = np.ones((k_n, 2, 1, n + 1))
    kap[:, :, 0, 1:] = sig
    return mk, kap


def _sigma_family(cur: ParameterSet, row: dict, tol: Tolerances, step: float
                  ) -> tuple[Ensemble, np.ndarray]:
    """The σ grid of one fine iteration, per fold and segment (docs/model.md §4): for
    every channel (fold α, segment i) outside ε_h or ε_A, σ^α_i alone on 5 values around
    the prediction σ0 = A_model / A_exp of that channel (other σ = 1), all of them together
    on the same 5 relative steps, and the current set. Returns the ensemble and σ (K, 2, n)."""
    n = cur.n
    a_m = np.array(row["model_A0_cm"], dtype=float)
    a_e = np.array(row["exp_A0_cm"], dtype=float)
    h = np.abs(np.array(row["h_err_cm"], dtype=float))
    a = np.abs(np.array(row["A_err_cm"], dtype=float))
    with np.errstate(invalid="ignore", divide="ignore"):
        sig0 = a_m / a_e
    sig0 = np.where(np.isfinite(sig0) & (sig0 > 0), sig0, 1.0)
    out = np.flatnonzero(~((h <= tol.h_cm) & (a <= tol.a_cm)))
    u = np.exp(step * np.linspace(-1.0, 1.0, 5))
    cands = [np.ones(2 * n)]
    for c in out:
        for v in u:
            s = np.ones(2 * n)
            s[c] = sig0[c] * v
            cands.append(s)
    if out.size > 1:
        for v in u:
            s = np.ones(2 * n)
            s[out] = sig0[out] * v
            cands.append(s)
    sig = np.array(cands).reshape(-1, 2, n)  # channels: left segments first (fold 0 = L)
    mk, kap = segment_factors(sig)
    return family(cur, sig.shape[0], m=mk, k=mk, kappa=kap), sig


def thesis_tune(target: Waveform, start: ParameterSet, tol: Tolerances, tracker: Tracker,
                dt_ms: float | None = None) -> list[StageResult]:
    """Coarse then fine stage from `thesis_start(start)`; [coarse, fine] (fewer when the
    budget ends)."""
    out: list[StageResult] = []
    start = thesis_start(start)
    for name, run in (("coarse", lambda s: coarse_stage(target, s, tol, tracker, dt_ms)),
                      ("fine", lambda s: fine_stage(target, s, tol, tracker, dt_ms,
                                                    fallback=start))):
        cur = out[-1].best if out else start
        m0, t0 = tracker.members, tracker.wall_s
        try:
            out.append(run(cur))
        except BudgetExhausted:
            if tracker.history and tracker.history[-1]["members_total"] == m0:
                break  # nothing of this stage ran
            out.append(_budget_result(name, cur, tracker, m0, t0))
            break
    return out


def _budget_result(name: str, cur: ParameterSet, tracker: Tracker, m0: int, t0: float
                   ) -> StageResult:
    """A stage cut by the member budget: its best set so far, re-read from its archive."""
    row = tracker.history[-1] if tracker.history else {}
    return StageResult(name, tracker.last_best or cur,
                       tracker.last_row or {"objective": row.get("best_objective", np.inf)},
                       tracker.members - m0, tracker.wall_s - t0, False,
                       [f"{name}: member budget spent; kept the stage's best set so far"])
