"""The batch objective of the tuning: a population of parameter sets simulated in one kernel
launch and scored against one experimental waveform (`scoring.score`), with the member
budget charged (`Budget`), every member kept in an archive and improvements recorded
(`Tracker`).

f0 profile (option `fit_f0`, the global search's default). Multiplying every mass (cover
and body) by a² with the damping ratios, stiffnesses and pressure kept maps a trajectory
x(t) to x(t / a) exactly: m a² ẍ + b a ẋ + k x = F(x) with b = 2ζ√(mk) is the same equation
in t / a, and the quasi-steady flow has no time constant. So each member is compared at the
mass scale that matches its mean f0 to the experiment's: simulated with oversampled edges,
its first harmonic measured, the edges resampled at x(r t), r = f0_exp / f0_model clipped
to [1/1.1, 1.1], and its masses reported × 1/r² (`Evaluation.values`). The narrow f0 valley
of J leaves the search, which then moves along the waveform's shape only. The RK4 step stays
dt in ms, so a stretched member and the rescaled set simulated afresh agree to the
integration error only; the final report always simulates the reported set itself.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..analysis import interpolated_fft, least_squares_delay
from ..analysis.alignment import shift_signal
from ..model.ensemble import Ensemble
from ..model.params import ParameterSet
from ..run.simulate import DEFAULT_DT_MS, iter_chunks, simulate
from ..waveform import Waveform
from .scoring import (  # noqa: F401  (the stage lengths and tolerances tuning callers use)
    COARSE,
    FINE,
    PEAK_FRACTION,
    SETTLED,
    Evaluation,
    Lengths,
    Tolerances,
    adapt,
    experiment,
    likelihood_window,
    noise_floor,
    score,
)

# f0 profile (option `fit_f0`): the time-stretch factors r a member may get, and the
# oversampling of the simulated edges that the stretch is interpolated from.
F0_STRETCH_MAX = 1.1
F0_OVERSAMPLE_MAX = 10
# Oversampled output simulated per chunk by the f0 profile (MB): a region's profiles launch
# thousands of members, whose output at k × fs would not fit in memory at once.
STRETCH_CHUNK_MB = 500.0
# The likelihood's delay is searched in steps of 1/LIKELIHOOD_PHASES sample (then refined
# by a parabola): at the camera's rate the squared difference is rough between whole
# samples (the closure's kinks), and each extra phase costs one resampling of the chunk.
LIKELIHOOD_PHASES = 4


class BudgetExhausted(Exception):
    """The member budget of the tune is spent (the stages stop with their best so far)."""


@dataclass
class Budget:
    """Members a tune may simulate (`limit`, None: unlimited) and those it has (`used`)."""

    limit: int | None = None
    used: int = 0

    @property
    def remaining(self) -> float:
        return np.inf if self.limit is None else self.limit - self.used

    def charge(self, n: int) -> None:
        """Count n members, or raise BudgetExhausted (counting none) when fewer are left."""
        if self.remaining < n:
            raise BudgetExhausted(f"budget of {self.limit} members spent")
        self.used += n


@dataclass
class Tracker:
    """What every objective call of one tune shares: the budget, the clock, the per-call
    history (structured records, for the recording and the tests) and the hook called on
    each improvement."""

    budget: Budget = field(default_factory=Budget)
    on_improve: Callable[[ParameterSet, dict, str], None] | None = None
    time_weight: float = 1.0  # w of the time-domain term of J for every objective of the tune
    calls: int = 0
    t0: float = field(default_factory=time.perf_counter)
    history: list[dict] = field(default_factory=list)
    last_best: ParameterSet | None = None  # the latest improvement of any stage
    last_row: dict | None = None

    @property
    def members(self) -> int:
        return self.budget.used

    @property
    def remaining(self) -> float:
        return self.budget.remaining

    @property
    def wall_s(self) -> float:
        return time.perf_counter() - self.t0


class Objective:
    """J and the error variables of ensembles against `target` on one stage's lengths (J's
    time weight w is the tracker's: one for every objective of a tune)."""

    def __init__(self, target: Waveform, lengths: Lengths, tol: Tolerances,
                 tracker: Tracker, dt_ms: float | None = None, fit_f0: bool = False) -> None:
        self.xp = experiment(target, lengths, tol, tracker.time_weight)
        self.lengths, self.fs, self.exp = self.xp.lengths, self.xp.fs, self.xp.exp
        self.tol, self.short, self.time_weight = tol, self.xp.short, self.xp.time_weight
        self.fit_f0 = fit_f0
        self.tracker = tracker
        self.dt_ms = dt_ms
        self.skip = int(round(self.lengths.transient_ms * self.fs / 1000.0))
        self.best_j = np.inf
        self.best_set: ParameterSet | None = None
        self.best_row: dict | None = None
        # Every member evaluated (values, J): the near-optimal ones give the uncertainty.
        self.archive_values: list[np.ndarray] = []
        self.archive_j: list[np.ndarray] = []

    def archive(self) -> tuple[np.ndarray, np.ndarray]:
        """(values (M, P), J (M,)) of every member this objective evaluated."""
        if not self.archive_j:
            return np.zeros((0, 0)), np.zeros(0)
        return np.concatenate(self.archive_values), np.concatenate(self.archive_j)

    def __call__(self, ens: Ensemble, stage: str = "", keep_aligned: bool = False,
                 residuals: bool = False) -> Evaluation:
        self.tracker.budget.charge(len(ens))
        if self.fit_f0 and not self.short:
            model, diverged, stretch, lik = self._stretched(ens)
        else:
            res = simulate(ens, duration_ms=self.lengths.sim_ms, dt_ms=self.dt_ms,
                           fs_hz=self.fs)
            model, diverged, stretch, lik = res.edges[:, self.skip:], res.diverged, None, None
        ev = score(self.xp, model, diverged, keep_aligned, residuals, lik)
        values = ens.values.copy()
        if stretch is not None:
            lay = ens.layout
            for name in ("m", "m_body"):
                values[:, lay.slices[name]] /= (stretch ** 2)[:, None]
        ev.values, ev.stretch = values, stretch
        tr = self.tracker
        tr.calls += 1
        self.archive_values.append(values)
        self.archive_j.append(ev.objective.copy())
        i = ev.best()
        improved = ev.objective[i] < self.best_j
        if improved:
            self.best_j = float(ev.objective[i])
            self.best_set = ParameterSet.from_vector(values[i], ens.n, ens.body, ens.aero,
                                                     name=ens.names[i])
            self.best_row = ev.row(i)
        tr.history.append({"call": tr.calls, "stage": stage, "lengths": self.lengths.name,
                           "members": len(ens), "members_total": tr.members,
                           "wall_s": tr.wall_s, "best_objective": float(ev.objective[i]),
                           "stage_best_objective": self.best_j, "improved": bool(improved)})
        if improved:
            tr.last_best, tr.last_row = self.best_set, ev.row(i)
            if tr.on_improve is not None:
                tr.on_improve(self.best_set, tr.last_row, stage)
        return ev

    def _stretched(self, ens: Ensemble) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                 np.ndarray]:
        """The f0 profile (module docstring): model edges (N, samples − skip, C) resampled
        at x(r t), the divergence flags, the stretch r (N,), and the likelihood's model
        (N, n_w, C) (`scoring.score`, `scoring.likelihood_window`): each member at its
        least-squares delay τ, resampled at x(r (t + τ)) from the oversampled trajectory, so
        that a fractional delay costs no interpolation error at the camera's rate.
        Simulated in chunks of at most STRETCH_CHUNK_MB of oversampled output, each
        resampled before the next: the profiles of a large region grid launch thousands of
        members at once."""
        dt = self.dt_ms if self.dt_ms is not None else DEFAULT_DT_MS
        decim = int(round(1000.0 / self.fs / dt))
        k = max(q for q in range(1, F0_OVERSAMPLE_MAX + 1) if decim % q == 0)
        n_out = int(np.floor(self.lengths.sim_ms * self.fs / 1000.0 + 1e-9))
        f_exp = self.xp.f0_hz
        # The window of the f0 measurement is the likelihood's: the first n_w samples.
        n_w, span = likelihood_window(self.xp)
        # Camera samples after the onset the likelihood may reach (delays 0 ... span + 1).
        n_reach = n_w + span + 2
        sim_ms = max(self.lengths.sim_ms, (self.skip + n_reach + 1) * 1000.0 / self.fs)
        n_m, n_c = len(ens), self.exp.shape[1]
        model = np.full((n_m, n_out - self.skip, n_c), np.nan)
        lik_model = np.full((n_m, n_w, n_c), np.nan)
        diverged = np.zeros(n_m, dtype=bool)
        stretch = np.ones(n_m)
        for sel, res in iter_chunks(ens, duration_ms=sim_ms * F0_STRETCH_MAX
                                    + 4000.0 / self.fs, dt_ms=self.dt_ms, fs_hz=self.fs * k,
                                    budget_mb=STRETCH_CHUNK_MB):
            fine = res.edges  # (n, M, C) at k × fs
            win = fine[:, ::k][:, self.skip:self.skip + n_w]
            ok = np.isfinite(win).all(axis=(1, 2)) & ~res.diverged
            f_mod = np.full(fine.shape[0], np.nan)
            if ok.any():
                f_mod[ok] = np.nanmean(interpolated_fft(
                    win[ok], self.fs, n_fft=self.lengths.n_fft, axis=-2).f0_hz, axis=-1)
            r = np.where(np.isfinite(f_mod) & (f_mod > 0),
                         f_exp / np.where(f_mod > 0, f_mod, 1.0), 1.0)
            r = np.clip(r, 1.0 / F0_STRETCH_MAX, F0_STRETCH_MAX)
            safe = np.where(np.isfinite(fine), fine, 0.0)

            def at(t: np.ndarray, r: np.ndarray = r, safe: np.ndarray = safe) -> np.ndarray:
                """The stretched edges at camera samples t (..., L) after the onset."""
                return shift_signal(safe, r[:, None] * (t + self.skip) * k)

            part = at(np.arange(n_out - self.skip)[None, :])
            # The likelihood's delay searched in steps of 1/P sample (phase j: the model
            # j/P of a sample later), its model resampled from the fine trajectory.
            reach = np.arange(n_reach)[None, :]
            phases = [at(reach + j / LIKELIHOOD_PHASES) for j in range(LIKELIHOOD_PHASES)]
            tau = least_squares_delay(self.exp[:n_w], phases, 0, span + 1)
            lik = at(np.arange(n_w)[None, :] + tau[:, None])
            bad = ~np.isfinite(fine).all(axis=(1, 2))
            part[bad], lik[bad] = np.nan, np.nan
            model[sel], lik_model[sel] = part, lik
            diverged[sel], stretch[sel] = res.diverged, r
        return model, diverged, stretch, lik_model

    def noise_floor(self, noise_cm: float) -> float:
        """`scoring.noise_floor` of this objective's experiment."""
        return noise_floor(self.xp, noise_cm)


def pixel_cm_of(target: Waveform) -> float:
    """cm per pixel that the waveform's sidecar states (twin camera model, `extract`
    calibration, `tune --px-cm`); NaN when it states none."""
    meta = target.meta or {}
    for v in (meta.get("pixel_cm"), meta.get("px_cm"),
              (meta.get("calibration") or {}).get("cm_per_px")):
        if v is not None and np.isfinite(float(v)) and float(v) > 0:
            return float(v)
    return float("nan")


