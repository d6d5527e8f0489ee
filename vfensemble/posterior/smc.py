"""Tempered sequential Monte Carlo on ensembles: the posterior of one waveform under the
population prior with the exact likelihood of its six edges, the check of the amortized
posterior on a few cases (docs/posterior.md, section 5).

Particles live in the prior's standard-normal coordinates z (`latent`; the prior there is
N(0, I), truncated at |z_i| <= `Z_MAX`), and move through the tempered targets

    π_φ(z) ∝ N(z; 0, I) L(z)^φ,   φ from 0 (the prior) to 1 (the posterior),

L the likelihood of `likelihood.edge_log_likelihood` (the camera's pixel read off the
waveform, the first frame's time marginalized). Each step chooses the next φ so that the
effective sample size of the incremental weights L^Δφ is `ess_fraction` of the particles
(bisection; Jasra et al. 2011), resamples (systematic) and moves every particle by
`moves` random-walk Metropolis steps (more, up to 3 × `moves`, while fewer than half the
particles are distinct) whose proposal is the particles' covariance scaled by
2.38²/d (Roberts & Rosenthal 2001), the scale adapted to keep acceptance near 0.25. Every
likelihood is one kernel launch of all particles: 1 + Σ moves launches in all.

The evidence estimate log Z = Σ log mean(L^Δφ) is kept; with one chain per particle and a
likelihood as sharp as a 1 px camera's (a 1 % change of the masses moves log L by
10³-10⁴), the particles can concentrate on one basin of the posterior: the result reports
its effective sample sizes, acceptance rates and how many distinct particles are left, and
two runs with different seeds tell whether they agree.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import latent
from .api import PRIORS
from .likelihood import edge_log_likelihood, pixel_cm
from .prior import Prior, load_prior

#: The prior in z is truncated here (a member's coordinate beyond 5 sd: prior mass 6e-7 each).
Z_MAX = 5.0
#: The output rate of the simulated edges (Hz): the onset grid of the likelihood, 0.05 ms.
EDGES_FS_HZ = 20000.0


@dataclass
class SMCResult:
    """The final particles (equally weighted) and the run's diagnostics (`to_dict`)."""

    z: np.ndarray  # (N, DIM)
    q: np.ndarray  # (N, 2) Q_lr, Q_ap
    labels: np.ndarray  # (N,) the plane classifier's class at q
    log_lik: np.ndarray  # (N,)
    rms_px: np.ndarray  # (N,) misfit at the best onset, camera pixels
    onset_ms: np.ndarray  # (N,)
    temperatures: list[float] = field(default_factory=list)
    acceptance: list[float] = field(default_factory=list)
    moves: list[int] = field(default_factory=list)  # Metropolis steps (launches) per step
    ess: list[float] = field(default_factory=list)
    log_evidence: float = 0.0
    rms_px_start: float = float("nan")  # median misfit of the prior's particles
    launches: int = 0
    wall_s: float = 0.0

    def class_probabilities(self, classes: tuple[str, ...]) -> dict[str, float]:
        return {c: float(np.mean(self.labels == c)) for c in classes}

    def interval(self, level: float) -> dict[str, list[float]]:
        """Central `level` interval of each factor over the particles."""
        lo, hi = np.quantile(self.q, [(1 - level) / 2, (1 + level) / 2], axis=0)
        return {"Q_lr": [float(lo[0]), float(hi[0])], "Q_ap": [float(lo[1]), float(hi[1])]}

    def to_dict(self) -> dict[str, Any]:
        return {"particles": int(len(self.z)), "steps": len(self.temperatures),
                "launches": self.launches, "wall_s": self.wall_s,
                "log_evidence": self.log_evidence,
                "distinct_particles": int(len(np.unique(self.z, axis=0))),
                "temperatures": self.temperatures, "acceptance": self.acceptance,
                "moves": self.moves,
                "ess": self.ess, "rms_px": {"min": float(np.min(self.rms_px)),
                                            "median": float(np.median(self.rms_px)),
                                            "prior_median": self.rms_px_start},
                "interval_0.5": self.interval(0.5), "interval_0.95": self.interval(0.95)}


@dataclass(frozen=True)
class _Problem:
    prior: Prior
    frames: np.ndarray
    fs_hz: float
    px_cm: float
    noise_px: float
    onset_ms: tuple[float, float]

    @property
    def duration_ms(self) -> float:
        return self.onset_ms[1] + self.frames.shape[0] * 1000.0 / self.fs_hz + 1.0

    def ensemble(self, z: np.ndarray):
        from ..model.ensemble import Ensemble

        glottal_px = self.prior.camera.glottal_length_cm / self.px_cm
        df, _ = self.prior.build(latent.to_draws(self.prior, z, glottal_px,
                                                 self.onset_ms[0]))
        return Ensemble.from_factors(df, where="tempered SMC")

    def evaluate(self, z: np.ndarray):
        """One launch: the likelihood of every particle."""
        from ..run.simulate import simulate

        res = simulate(self.ensemble(z), duration_ms=self.duration_ms, fs_hz=EDGES_FS_HZ,
                       progress=False)
        edges = np.where(res.diverged[:, None, None], np.nan, res.edges)
        return edge_log_likelihood(edges, EDGES_FS_HZ, self.frames, self.fs_hz, self.px_cm,
                                   self.noise_px, self.onset_ms)


def tempered_smc(frames: np.ndarray, fs_hz: float, *, prior: str = PRIORS[0],
                 particles: int = 512, moves: int = 5, ess_fraction: float = 0.5,
                 onset_ms: tuple[float, float] = (20.0, 80.0), seed: int = 0,
                 max_steps: int = 200, log: Callable[[str], None] | None = None
                 ) -> SMCResult:
    """The posterior of the waveform `frames` (F, 6) cm at `fs_hz` (module docstring).

    Args:
        frames: The six edges (left ventral, medial, dorsal, right ...), quantized to the
            camera's pixel (read off them).
        fs_hz: Frame rate (Hz).
        prior: The population prior (a shipped name or a TOML); its camera's noise (px).
        particles: Particles (members per launch).
        moves: Metropolis steps per tempering step.
        ess_fraction: Effective sample size kept at each step, as a fraction of particles.
        onset_ms: The first frame's time after the start from rest (ms), uniform.
        seed: Seeds the prior draws, resampling and moves.
        max_steps: Stop (the result then says φ < 1) after this many tempering steps.
        log: Called with a line per step (None: quiet).

    Raises:
        ValueError: A waveform that is not quantized to a pixel.
    """
    t0 = time.perf_counter()
    y = np.asarray(frames, dtype=np.float64)
    pr = load_prior(prior)
    prob = _Problem(pr, y, float(fs_hz), pixel_cm(y), pr.camera.noise_px,
                    (float(onset_ms[0]), float(onset_ms[1])))
    rng = np.random.default_rng(seed)
    z = _truncated_normal(rng, particles)
    lik = prob.evaluate(z)
    res = SMCResult(z, np.empty((0, 2)), np.empty(0), lik.log_lik, lik.rms_px,
                    lik.onset_ms, launches=1,
                    rms_px_start=float(np.nanmedian(np.where(np.isfinite(lik.rms_px),
                                                             lik.rms_px, np.inf))))
    phi, scale = 0.0, 1.0
    while phi < 1.0 and len(res.temperatures) < max_steps:
        ll = res.log_lik
        new = _next_temperature(ll, phi, ess_fraction)
        w = (new - phi) * np.where(np.isfinite(ll), ll, -np.inf)
        top = w.max()
        res.log_evidence += float(top + np.log(np.mean(np.exp(w - top))))
        p = np.exp(w - top)
        p /= p.sum()
        res.ess.append(float(1.0 / np.sum(p ** 2)))
        phi = new
        keep = _systematic(p, rng)
        _take(res, keep)
        rates = []
        # Resampling leaves copies; move until half the particles are distinct again
        # (at most 3 x `moves`), or the ESS rule is fooled by copies of one particle.
        while len(rates) < moves or (len(rates) < 3 * moves
                                     and len(np.unique(res.log_lik)) < particles // 2):
            rates.append(_move(res, prob, phi, scale, rng))
            res.launches += 1
            scale *= np.exp(2.0 * (rates[-1] - 0.25))  # towards 25 % acceptance
        accepted = float(np.mean(rates))
        res.moves.append(len(rates))
        res.temperatures.append(phi)
        res.acceptance.append(accepted)
        if log is not None:
            log(f"step {len(res.temperatures)}: phi {phi:.3g}, ess {res.ess[-1]:.0f}, "
                f"accept {accepted:.2f}, rms {np.median(res.rms_px):.2f} px "
                f"(min {np.min(res.rms_px):.2f}), {time.perf_counter() - t0:.0f} s")
    _finish(res, prob)
    res.wall_s = time.perf_counter() - t0
    return res


def _truncated_normal(rng: np.random.Generator, n: int) -> np.ndarray:
    z = rng.standard_normal((n, latent.DIM))
    bad = (np.abs(z) > Z_MAX).any(axis=1)
    while bad.any():
        z[bad] = rng.standard_normal((int(bad.sum()), latent.DIM))
        bad = (np.abs(z) > Z_MAX).any(axis=1)
    return z


def _next_temperature(ll: np.ndarray, phi: float, ess_fraction: float) -> float:
    """The φ' in (φ, 1] at which the incremental weights' ESS is ess_fraction × N."""
    ll = np.where(np.isfinite(ll), ll, -np.inf)
    n = len(ll)

    def ess(d: float) -> float:
        w = d * ll
        w = np.exp(w - w.max())
        return float(w.sum() ** 2 / (w * w).sum()) / n

    if ess(1.0 - phi) >= ess_fraction:
        return 1.0
    lo, hi = 0.0, 1.0 - phi
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ess(mid) >= ess_fraction else (lo, mid)
    return phi + max(lo, 1e-12)


def _systematic(p: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    n = len(p)
    edges = np.cumsum(p)
    edges[-1] = 1.0
    return np.searchsorted(edges, (rng.random() + np.arange(n)) / n)


def _take(res: SMCResult, idx: np.ndarray) -> None:
    res.z, res.log_lik = res.z[idx], res.log_lik[idx]
    res.rms_px, res.onset_ms = res.rms_px[idx], res.onset_ms[idx]


def _move(res: SMCResult, prob: _Problem, phi: float, scale: float,
          rng: np.random.Generator) -> float:
    """One random-walk Metropolis step of every particle at temperature φ (one launch);
    returns the acceptance rate."""
    n, d = res.z.shape
    cov = np.cov(res.z, rowvar=False) + 1e-10 * np.eye(d)
    step = rng.multivariate_normal(np.zeros(d), cov * (2.38 ** 2 / d) * scale ** 2, size=n)
    prop = res.z + step
    inside = (np.abs(prop) <= Z_MAX).all(axis=1)
    prop = np.where(inside[:, None], prop, res.z)
    lik = prob.evaluate(prop)
    with np.errstate(invalid="ignore"):
        log_a = (phi * (lik.log_lik - res.log_lik)
                 - 0.5 * ((prop ** 2).sum(axis=1) - (res.z ** 2).sum(axis=1)))
    take = inside & np.isfinite(lik.log_lik) & (np.log(rng.random(n)) < log_a)
    res.z = np.where(take[:, None], prop, res.z)
    res.log_lik = np.where(take, lik.log_lik, res.log_lik)
    res.rms_px = np.where(take, lik.rms_px, res.rms_px)
    res.onset_ms = np.where(take, lik.onset_ms, res.onset_ms)
    return float(take.mean())


def _finish(res: SMCResult, prob: _Problem) -> None:
    from ..plane.asymmetry import asymmetry_factors
    from ..plane.classify import default_classifier

    q = asymmetry_factors(prob.ensemble(res.z))
    res.q = np.stack([q["Q_lr"], q["Q_ap"]], axis=1)
    res.labels = default_classifier().predict(q["Q_lr"], q["Q_ap"]).labels.astype(str)
