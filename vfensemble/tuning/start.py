"""A data-driven start for the tuning: rest positions, per-fold scalings, damping and
pressure estimated from the waveform itself, so that the search begins in the right basin.

What the camera sees (docs/model.md §2): per fold and segment the visible edge
e^α_i = min_β (x^α_βi + d^α_βi), y^R_i = +e^R_i, y^L_i = −e^L_i (the contact position while
closed). The rest positions d shift the time-mean of each edge one for one while the
section is open, so per channel the model's mean edge is matched to the experiment's by
shifting d^α_i of both layers. The fine stage's two scalings (docs/model.md §4) give the
rest: multiplying all m by ρ and dividing all k, κ by ρ scales f0 by 1/ρ; multiplying fold
α's m, k, κ by σ^α keeps its natural frequency and scales its amplitude (force over
stiffness) by about 1/σ^α. These three updates are a fixed-point iteration run for a small
grid of damping ratios ζ_closed, subglottal pressures Ps and collision stiffnesses c
(with nominal ζ some Appendix A sets, P1 among them, do not vibrate), all candidates in one
ensemble launch per iteration; the candidate with the smallest objective J is the start.

Nothing here reads a twin's generating parameters: only the waveform.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.ensemble import Ensemble
from ..model.params import ParameterSet
from ..run.simulate import simulate
from ..waveform import Waveform
from .objective import FINE, Lengths, Objective, Tolerances, Tracker, adapt
from .stage import StageResult

# Candidate grid: factors on the base's ζ_closed, Ps and collision stiffness c (Appendix A:
# ζ_closed 0.4 to 0.9 against nominal 0.4, Ps 0.008 to 0.016 cm H2O·…: factors 1 to 2.2
# and 1 to 2; c at 1/3 of nominal on 12 of the 14 sets, 1/6 on H1, nominal on P1: the
# global search's c range, ×1/3 to ×3 of the start, reaches all of them only from a start
# at nominal or at 1/3).
ZETA_CLOSED_FACTORS = (1.0, 1.5, 2.0)
PS_FACTORS = (1.0, 1.3, 1.7)
C_FACTORS = (1.0, 1.0 / 3.0)
ITERATIONS = 8
GAIN_D = 0.8  # damped updates: the three corrections interact through the collisions
GAIN_SIGMA = 0.6
GAIN_RHO = 0.8
MAX_STEP_D_CM = 0.01


@dataclass(frozen=True)
class EdgeStats:
    """Per channel (C = 2n, left channels first): time-mean of the visible edge distance
    e (cm, positive away from the axis on both folds), its robust peak-to-peak (cm), and
    the fundamental frequency of the summed spectrum (Hz)."""

    mean_edge_cm: np.ndarray  # (N, C)
    open_edge_cm: np.ndarray  # (N, C): 90th percentile of e, the opening extreme
    ptp_cm: np.ndarray  # (N, C)
    f0_hz: np.ndarray  # (N,)


def edge_stats(y: np.ndarray, fs_hz: float, n_pad: int = 8192) -> EdgeStats:
    """Statistics of signals y (N, L, 2n) in the camera's signed coordinate (right fold
    positive, docs/model.md §2)."""
    y = np.asarray(y, dtype=np.float64)
    nseg = y.shape[-1] // 2
    sign = np.concatenate([-np.ones(nseg), np.ones(nseg)])
    e = y * sign
    mean_edge = e.mean(axis=1)
    ptp = np.percentile(e, 98, axis=1) - np.percentile(e, 2, axis=1)
    spec = np.abs(np.fft.rfft(e - mean_edge[:, None], n=n_pad, axis=1)).sum(axis=2)
    freqs = np.fft.rfftfreq(n_pad, 1.0 / fs_hz)
    spec[:, freqs < 50.0] = 0.0  # drift and onset, not the voice
    f0 = freqs[np.argmax(spec, axis=1)]
    return EdgeStats(mean_edge, np.percentile(e, 90, axis=1), ptp, f0)


def _members(base: ParameterSet, d_cm: np.ndarray, log_sigma: np.ndarray,
             log_rho: np.ndarray, zc: np.ndarray, ps: np.ndarray, cf: np.ndarray
             ) -> Ensemble:
    """Candidates (K) from the base: rest positions d (K, 2, 2, n), per-fold log σ (K, 2),
    log ρ (K,), ζ_closed factor (K,), Ps factor (K,), collision stiffness factor (K,)."""
    k_n = d_cm.shape[0]
    sig = np.exp(log_sigma)[:, :, None, None]  # (K, 2, 1, 1) over layer and segment
    rho = np.exp(log_rho)[:, None, None, None]
    m = base.m[None] * sig * rho
    k = base.k[None] * sig / rho
    kappa = base.kappa[None] * sig / rho
    fields = {"m": m, "k": k, "kappa": kappa, "d": d_cm,
              "zeta_closed": base.zeta_closed[None] * zc[:, None, None, None],
              "c": base.c[None] * cf[:, None, None, None],
              "Ps": np.full(k_n, float(base.Ps)) * ps}
    return Ensemble.from_arrays(base.n, base.body, base.aero, base=base, size=k_n, **fields)


def data_driven_start(target: Waveform, base: ParameterSet, tracker: Tracker,
                      tol: Tolerances | None = None, *, lengths: Lengths = FINE,
                      dt_ms: float | None = None, iterations: int = ITERATIONS
                      ) -> StageResult:
    """Fixed-point estimate of d (per fold and segment, both layers shifted together),
    per-fold σ and the common ρ for every (ζ_closed, Ps, c) candidate; returns the candidate
    with the smallest J over all iterations (objective.Objective on `lengths`) as the
    stage "start". Members count against `tracker`."""
    tol = tol or Tolerances()
    lg = adapt(lengths, target)
    fs = float(target.fs_hz)
    n_exp = int(round(lg.exp_ms * fs / 1000.0))
    skip = int(round(lg.transient_ms * fs / 1000.0))
    exp = edge_stats(np.asarray(target.data, dtype=np.float64)[None, :n_exp], fs)
    nseg = base.n
    grid = [(z, p, c) for z in ZETA_CLOSED_FACTORS for p in PS_FACTORS for c in C_FACTORS]
    k_n = len(grid)
    zc, psf, cf = (np.array([g[j] for g in grid]) for j in range(3))
    d = np.repeat(np.asarray(base.d, dtype=np.float64)[None], k_n, axis=0)
    log_sigma = np.zeros((k_n, 2))
    log_rho = np.zeros(k_n)
    obj = Objective(target, lengths, tol, tracker, dt_ms)
    m0, t0 = tracker.members, tracker.wall_s
    best_j, best_info, best_row, done = np.inf, "", {}, 0
    for it in range(iterations + 1):
        if tracker.remaining < k_n:
            break
        ens = _members(base, d, log_sigma, log_rho, zc, psf, cf)
        ev = obj(ens, f"start: data-driven iteration {it}", keep_aligned=False)
        done += 1
        i = ev.best()
        if ev.objective[i] < best_j:
            z, p, c = grid[i]
            best_j, best_row = float(ev.objective[i]), ev.row(i)
            best_info = (f"iteration {it}: ζ_closed ×{z:g}, Ps ×{p:g}, c ×{c:.3g}, σ_L "
                         f"{np.exp(log_sigma[i, 0]):.3f}, σ_R {np.exp(log_sigma[i, 1]):.3f}, "
                         f"ρ {np.exp(log_rho[i]):.3f}; J {best_j:.4g}")
        if it == iterations:
            break
        # The objective simulated these members already; the edges again, to read them.
        res = simulate(ens, duration_ms=lg.sim_ms, dt_ms=dt_ms, fs_hz=fs)
        mod = edge_stats(res.edges[:, skip:skip + n_exp], fs)
        alive = (~res.diverged) & (mod.ptp_cm.max(axis=1) > 0.1 * exp.ptp_cm.max())
        # Rest positions: the mean edge moves one for one with d while open. Once a section
        # is mostly closed it is the contact position and the update can run away: steps
        # are capped, and the best J over all iterations is kept.
        shift = np.clip(GAIN_D * (exp.mean_edge_cm - mod.mean_edge_cm), -MAX_STEP_D_CM,
                        MAX_STEP_D_CM)  # (K, C)
        for fo in range(2):
            d[:, fo, :, :] += shift[:, None, fo * nseg:(fo + 1) * nseg] * alive[:, None, None]
        # Per-fold amplitude: σ^α ∝ model/experiment peak-to-peak.
        # Over the edges that move (a real clip's edge may be held constant on the axis, whose
        # log peak-to-peak is -inf); np.where, not a product: inf × 0 is NaN.
        for fo in range(2):
            sl = slice(fo * nseg, (fo + 1) * nseg)
            mv = exp.ptp_cm[0, sl] > 0
            ratio = (np.log(np.maximum(mod.ptp_cm[:, sl][:, mv], 1e-6)).mean(axis=1)
                     - np.log(exp.ptp_cm[0, sl][mv]).mean()) if mv.any() else 0.0
            log_sigma[:, fo] += np.where(alive, GAIN_SIGMA * ratio, 0.0)
        # Common frequency: f0 ∝ 1/ρ.
        log_rho += np.where(alive, GAIN_RHO * np.log(mod.f0_hz / exp.f0_hz[0]), 0.0)
        log_sigma = np.clip(log_sigma, np.log(0.3), np.log(3.0))
        log_rho = np.clip(log_rho, np.log(0.3), np.log(3.0))
    best = obj.best_set if obj.best_set is not None else base
    actions = [f"start: data-driven ({done} objective calls over {k_n} (ζ_closed, Ps, c) "
               f"candidates); best at {best_info}"]
    reached = tol.met_row(best_row)
    return StageResult("start", best.replace(name=f"{base.name or 'set'} (data-driven start)"),
                       best_row, tracker.members - m0, tracker.wall_s - t0, reached, actions,
                       obj)
