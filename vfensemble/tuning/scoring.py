"""The pure scoring of model traces against one experimental waveform (docs/model.md §3
and 4): `score(experiment, model, diverged)` -> `Evaluation`. No simulation, budget, archive
or callback here: the same inputs give the same numbers (`objective.Objective` simulates,
counts and keeps the archive).

Every member keeps its own aligned window (`align(..., own_window=True)`: one delay for all
channels, the largest unbiased cross-correlation), cut to the stage's FFT length (128 or 512
points) and zero-padded to it when shorter, so a member's numbers do not depend on the other
members of its batch and equal `analysis.error_variables(exp, member, n_fft=...)`:

- f̃ = (1/C) Σ ([f0]_exp − [f0]_model) (Hz), first harmonics by the interpolated FFT
  (thesis eqs. 5.1-5.4);
- h̃ = [h]_exp − [h]_model per channel (cm), h the mean peak-to-peak over cycles (eq. 4.6);
- Ã = [A0]_exp − [A0]_model per channel (cm);

and an aligned time-domain error e_time (rms of the difference, cm), a spectral error
e_spec (L2 distance of the amplitude spectra, cm, rms over channels), the L/R phase
differences of the first harmonics and the closed fraction of each segment.

Short clips (fewer than 3 cycles, e.g. BAGLS: 30 frames at 4000 fps): f0 comes from
`analysis.short_clip_f0`, A0 and phase from a least-squares sinusoid at that f0, and h from
the peak-to-peak of the clip when it holds fewer than two closures.

Objective (dimensionless, smaller is better; tolerances ε_f, ε_h, ε_A of the thesis):
J = (f̃/ε_f)² + mean_c (h̃_c/ε_h)² + mean_c (Ã_c/ε_A)² + w (e_time/ε_A)² + (e_spec/ε_A)²,
w = 1 by default (`Experiment.time_weight`, `tune --time-weight`). Only e_time is the
likelihood of the data under Gaussian camera noise: h̃ (peak-to-peak of noisy edges) and the
amplitude spectra carry a noise bias that a model can trade against its shape (docs/tuning.md,
tuning; `data/synthetic/lookalikes/`). The likelihood itself is `Evaluation.misfit_cm2`
(the squared difference summed over the window, scaled to `n_fft` samples per channel),
which the region (`region.py`) uses: aligned at its own delay, the one of least squared
difference (the maximum-likelihood delay), not J's largest cross-correlation, which a
waveform whose amplitude still changes (an onset in the window) draws towards the lag of
the largest swing.

Members that do not sustain vibration (diverged, decaying, or with no first harmonic) get
J = 1e4 (2 − min(p/p_exp, 1)), p the model's peak-to-peak: worse than any vibrating member,
still graded towards vibration.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..analysis import (
    align,
    amplitude_spectrum,
    interpolated_fft,
    least_squares_delay,
    short_clip_f0,
)
from ..analysis.alignment import shift_signal
from ..analysis.comparison import peak_to_peak_h
from ..analysis.regimes import sustained
from ..errors import SpecError
from ..waveform import Waveform

PENALTY = 1e4
# Alignment by the largest unbiased cross-correlation over the lag range, not the thesis'
# first peak (docs/model.md §3, `analysis.align`'s default): for a subharmonic waveform the
# peak nearest zero lag is half a pattern off (docs/tuning.md).
PEAK_FRACTION = 0.0
CLOSED_FRACTION = 0.02  # a segment is closed where its gap is below 2 % of its largest gap


@dataclass(frozen=True)
class Tolerances:
    """ε_f (Hz), ε_h and ε_A (cm) of the thesis' fine stage (docs/model.md §4)."""

    f_hz: float = 1.0
    h_cm: float = 0.01
    a_cm: float = 0.01

    def __post_init__(self) -> None:
        for name in ("f_hz", "h_cm", "a_cm"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise SpecError(f"tolerance {name} = {v!r} must be a finite number > 0")

    def met(self, f_err_hz, h_err_max_cm, a_err_max_cm, sustained=True):
        """THE definition of "tolerances met" (every stage and the report use it):
        a vibrating member with |f̃| ≤ ε_f, max|h̃| ≤ ε_h and max|Ã| ≤ ε_A. Scalars or
        arrays; NaN errors (no vibration) never meet them."""
        with np.errstate(invalid="ignore"):
            out = (np.asarray(sustained, dtype=bool) & (np.abs(f_err_hz) <= self.f_hz)
                   & (np.asarray(h_err_max_cm) <= self.h_cm)
                   & (np.asarray(a_err_max_cm) <= self.a_cm))
        return bool(out) if np.ndim(out) == 0 else out

    def met_row(self, row: dict) -> bool:
        """`met` on a report row (`Evaluation.row`)."""
        if not row or not row.get("sustained"):
            return False
        return self.met(row["f_err_hz"], row["h_err_max_cm"], row["A_err_max_cm"])


@dataclass(frozen=True)
class Lengths:
    """Simulated time, experiment window and FFT length of a stage (thesis chapter 4)."""

    name: str
    sim_ms: float
    exp_ms: float
    n_fft: int
    transient_ms: float  # model samples dropped before the comparison (onset)


COARSE = Lengths("coarse", 90.0, 64.0, 128, 20.0)
FINE = Lengths("fine", 280.0, 256.0, 512, 20.0)
# Option: the fine lengths with a 60 ms onset dropped instead of 20 (the same 4 ms margin
# for the delay). Some Appendix A sets settle slowly: on the P1 twin the generating set's own
# J is 2.59 with 20 ms dropped (its model window is still in the onset) and 0.62 with 60 ms
# (the 1-pixel noise floor is 0.49), so only then does J tell P1's basin from others.
SETTLED = Lengths("fine, settled", 320.0, 256.0, 512, 60.0)
SHORT_TRANSIENT_MS = 40.0  # short clips: the model must be past its onset


def adapt(spec: Lengths, target: Waveform) -> Lengths:
    """The stage's lengths, shortened to a shorter experiment (the same margin for the delay
    and the same onset dropped) and with the FFT length of the window actually used."""
    dur_ms = target.data.shape[0] * 1000.0 / target.fs_hz
    if dur_ms >= spec.exp_ms:
        return spec
    margin = spec.sim_ms - spec.exp_ms - spec.transient_ms
    short = dur_ms * target.fs_hz / 1000.0 < 64
    transient = SHORT_TRANSIENT_MS if short else spec.transient_ms
    # A short clip needs a period of slack on either side for the delay search.
    margin = max(margin, 12.0) if short else margin
    n = target.data.shape[0]
    return Lengths(f"{spec.name} (adapted)", transient + dur_ms + margin, dur_ms,
                   min(spec.n_fft, n), transient)


@dataclass
class Evaluation:
    """Per-member results of one objective call (N members, C channels, n segments)."""

    objective: np.ndarray  # (N,)
    sustained: np.ndarray  # (N,) bool
    f_tilde_hz: np.ndarray  # (N,)
    h_tilde_cm: np.ndarray  # (N, C)
    a_tilde_cm: np.ndarray  # (N, C)
    time_rms_cm: np.ndarray  # (N,)
    spectral_cm: np.ndarray  # (N,)
    phase_lr_err_deg: np.ndarray  # (N, n): model − exp L/R phase difference, wrapped
    closed_err: np.ndarray  # (N, n): model − exp closed fraction per segment
    delay_ms: np.ndarray  # (N,)
    exp_f0_hz: np.ndarray  # (N, C)
    model_f0_hz: np.ndarray  # (N, C)
    exp_a0_cm: np.ndarray
    model_a0_cm: np.ndarray
    exp_h_cm: np.ndarray
    model_h_cm: np.ndarray
    exp_phase_rad: np.ndarray  # (N, C) first-harmonic phases at the window's first sample
    model_phase_rad: np.ndarray
    window: np.ndarray  # (N,) samples of the member's own aligned window (0: none)
    aligned_model: np.ndarray | None = None  # (N, L, C) when requested
    aligned_exp: np.ndarray | None = None
    # (N, R) when requested: the vector whose squared norm is J (`Objective.compare`);
    # NaN rows for members that do not vibrate.
    residual: np.ndarray | None = None
    # (N,) the likelihood's misfit: Σ (x_e − x_m)² over the member's window aligned at the
    # maximum-likelihood delay (`analysis.least_squares_delay`; `misfit_window` samples),
    # cm², scaled to n_fft samples per channel (NaN for members that do not vibrate); with
    # `residuals`, `misfit_residual` (N, n_fft C) is the vector whose squared norm it is.
    misfit_cm2: np.ndarray | None = None
    misfit_residual: np.ndarray | None = None
    misfit_window: np.ndarray | None = None
    # (N, P) parameter vectors of the members as compared: the ensemble's, masses × 1/r²
    # under the f0 profile (`Objective(fit_f0=True)`), r the time stretch (N,).
    values: np.ndarray | None = None
    stretch: np.ndarray | None = None

    def __len__(self) -> int:
        return self.objective.shape[0]

    def best(self) -> int:
        return int(np.argmin(self.objective))

    def within(self, tol: Tolerances) -> np.ndarray:
        """Members meeting all three thesis tolerances (`Tolerances.met`), judged on the
        numbers `row` reports."""
        h = np.array([_max_abs(r) for r in self.h_tilde_cm])
        a = np.array([_max_abs(r) for r in self.a_tilde_cm])
        return np.atleast_1d(tol.met(self.f_tilde_hz, h, a, self.sustained))

    def row(self, i: int) -> dict:
        """Member i's error variables as plain floats and lists (for report.json)."""
        def lst(a: np.ndarray) -> list:
            return [None if not np.isfinite(v) else float(v) for v in a[i]]
        return {
            "objective": float(self.objective[i]),
            "sustained": bool(self.sustained[i]),
            "f_err_hz": float(self.f_tilde_hz[i]),
            "h_err_max_cm": _max_abs(self.h_tilde_cm[i]),
            "A_err_max_cm": _max_abs(self.a_tilde_cm[i]),
            "h_err_cm": lst(self.h_tilde_cm), "A_err_cm": lst(self.a_tilde_cm),
            "time_rms_cm": float(self.time_rms_cm[i]),
            "misfit_cm2": (None if self.misfit_cm2 is None or not np.isfinite(
                self.misfit_cm2[i]) else float(self.misfit_cm2[i])),
            "spectral_cm": float(self.spectral_cm[i]),
            "phase_lr_err_deg": lst(self.phase_lr_err_deg),
            "closed_fraction_err": lst(self.closed_err),
            "delay_ms": float(self.delay_ms[i]),
            "window_samples": int(self.window[i]),
            "exp_f0_hz": lst(self.exp_f0_hz), "model_f0_hz": lst(self.model_f0_hz),
            "exp_A0_cm": lst(self.exp_a0_cm), "model_A0_cm": lst(self.model_a0_cm),
            "exp_h_cm": lst(self.exp_h_cm), "model_h_cm": lst(self.model_h_cm),
        }


@dataclass(frozen=True)
class Experiment:
    """What a score is computed against: the experiment's window (L, C) in cm, its sample
    rate, the stage's lengths (already `adapt`ed), the tolerances and the weight w of the
    time-domain term of J. Build with `experiment(...)`."""

    exp: np.ndarray
    fs: float
    lengths: Lengths
    tol: Tolerances
    time_weight: float
    short: bool
    f0_hz: float  # the experiment's mean f0 (NaN when it has none)

    @property
    def exp_ptp(self) -> float:
        return float(np.ptp(self.exp, axis=0).max())


def experiment(target: Waveform, lengths: Lengths, tol: Tolerances,
               time_weight: float = 1.0) -> Experiment:
    """The experiment of `target` on `lengths` (shortened to a shorter waveform)."""
    if not (np.isfinite(time_weight) and time_weight > 0):
        raise SpecError(f"--time-weight: must be a finite number > 0, got {time_weight!r}")
    lg = adapt(lengths, target)
    fs = float(target.fs_hz)
    n_exp = int(round(lg.exp_ms * fs / 1000.0))
    exp = np.asarray(target.data, dtype=np.float64)[:n_exp]
    f_short = _short_f0(exp, fs)
    # Fewer than three cycles of the fundamental: a short clip.
    short = not (np.isfinite(f_short) and f_short * exp.shape[0] / fs >= 3.0)
    if short:
        f0 = f_short
    else:
        n_w = min(lg.n_fft, exp.shape[0])
        f0 = float(np.nanmean(interpolated_fft(exp[:n_w], fs, n_fft=lg.n_fft, axis=-2).f0_hz))
    return Experiment(exp, fs, lg, tol, float(time_weight), short, f0)


def noise_floor(xp: Experiment, noise_cm: float, realizations: int = 16,
                seed: int = 0) -> float:
    """Median J of the experiment against itself plus Gaussian noise of `noise_cm` rms: the
    objective a perfect model would reach through measurement noise alone. 0 when the noise
    is not known."""
    if not (np.isfinite(noise_cm) and noise_cm > 0):
        return 0.0
    rng = np.random.default_rng(seed)
    noisy = xp.exp[None] + noise_cm * rng.standard_normal((realizations,) + xp.exp.shape)
    return float(np.median(score(xp, noisy, np.zeros(realizations, dtype=bool)).objective))


def likelihood_window(xp: Experiment) -> tuple[int, int]:
    """(n_w, span): the likelihood compares the experiment's first n_w = min(n_fft, Ne)
    samples, the same for every member, with the model at a delay in a range of span + 1
    samples: a period of the experiment and two samples (a settled model reaches every phase
    in it), or n_w / 4 when the experiment has no f0."""
    n_w = min(xp.lengths.n_fft, xp.exp.shape[0])
    period = xp.fs / xp.f0_hz if np.isfinite(xp.f0_hz) and xp.f0_hz > 0 else np.nan
    span = int(np.ceil(period)) + 2 if np.isfinite(period) else max(2, n_w // 4)
    return n_w, span


def score(xp: Experiment, model: np.ndarray, diverged: np.ndarray, keep_aligned: bool = False,
          residuals: bool = False, likelihood_model: np.ndarray | None = None
          ) -> Evaluation:
    """Error variables of `model` (N, samples, C) against the experiment.

    The likelihood's misfit compares the experiment's first n_w samples
    (`likelihood_window`) with the model at its maximum-likelihood delay
    (`analysis.least_squares_delay`): `likelihood_model` (N, n_w, C), the model so aligned,
    where the caller has it (`Objective`'s f0 profile resamples it from a finer
    trajectory), else the cubic interpolation of `model` at the delay found in it; then
    the window is shortened where `model` is too short to reach every delay in the range
    (n_w ≤ samples − span − 4, the same for every member of an experiment).

    With `residuals`, also the vector r (N, R) with J = |r|² for every vibrating member
    (the least-squares form of J that `local.polish` linearizes):
    [f̃/ε_f, h̃_c/(ε_h √C), Ã_c/(ε_A √C), (x_e − x_m)(n, c)/(ε_A √(L C)) over the
    member's own window (zero past it), (|X_e| − |X_m|)(f, c)/(ε_A √C)], and the
    likelihood's `misfit_residual` (x_e − x_m)(n, c) √(n_fft / n_w) (cm, zero past the
    window), whose squared norm is `misfit_cm2`."""
    n_mem, _, c = model.shape
    nseg = c // 2
    finite = np.isfinite(model).all(axis=(1, 2)) & ~np.asarray(diverged, dtype=bool)
    safe = np.where(finite[:, None, None], model, 0.0)
    ok = sustained(model, diverged)  # the project's one rule (analysis.regimes)
    out = _penalized(xp, safe)
    idx = np.flatnonzero(ok)
    n_res = 1 + 2 * c + xp.lengths.n_fft * c + (xp.lengths.n_fft // 2 + 1) * c
    n_t = xp.lengths.n_fft
    out.misfit_cm2 = np.full(n_mem, np.nan)
    out.misfit_window = np.zeros(n_mem, dtype=np.int64)
    if residuals:
        out.residual = np.full((n_mem, n_res), np.nan)
        out.misfit_residual = np.full((n_mem, n_t * c), np.nan)
    if idx.size == 0:
        return out
    max_lag = max(2, min(xp.exp.shape[0], model.shape[1]) // (2 if xp.short else 4))
    # Each member keeps its own aligned window (own_window), cut to the stage's FFT
    # length: a member's numbers never depend on the batch it was simulated in, so the
    # search and the final report agree.
    al = align(xp.exp, safe[idx], xp.fs, max_lag=max_lag, own_window=True,
               peak_fraction=PEAK_FRACTION)
    win = np.minimum(al.length, xp.lengths.n_fft)
    feats: dict[str, np.ndarray] = {}
    res_vec = np.full((idx.size, n_res), np.nan) if residuals else None
    for w_len in np.unique(win):
        g = np.flatnonzero(win == w_len)
        part = _features(xp, al.exp[g, :w_len], al.model[g, :w_len], nseg)
        if res_vec is not None:
            res_vec[g] = _residual(xp, part, al.exp[g, :w_len] - al.model[g, :w_len])
        part.pop("spec_diff")
        for k, v in part.items():
            if k not in feats:
                feats[k] = np.full((idx.size,) + v.shape[1:], np.nan)
            feats[k][g] = v
    # The likelihood at its own, maximum-likelihood delay (J keeps the thesis' alignment),
    # on the same samples of the data for every member.
    diff = _likelihood_difference(xp, safe[idx], None if likelihood_model is None
                                  else likelihood_model[idx])
    n_w = diff.shape[1]
    # Scaled to n_fft samples per channel, so that experiments of other lengths compare.
    misfit = np.sum(diff ** 2, axis=(1, 2)) * n_t / n_w
    if residuals:
        mis_vec = np.zeros((idx.size, n_t, c))
        mis_vec[:, :n_w] = diff * np.sqrt(n_t / n_w)
    f_t, h_t, a_t = feats["f_tilde_hz"], feats["h_tilde_cm"], feats["a_tilde_cm"]
    tol = xp.tol
    j = ((f_t / tol.f_hz) ** 2 + np.nanmean((h_t / tol.h_cm) ** 2, axis=1)
         + np.nanmean((a_t / tol.a_cm) ** 2, axis=1)
         + xp.time_weight * (feats["time_rms_cm"] / tol.a_cm) ** 2
         + (feats["spectral_cm"] / tol.a_cm) ** 2)
    good = np.isfinite(feats["model_f0_hz"]).all(axis=1) & np.isfinite(j)
    sel = idx[good]
    out.objective[sel] = j[good]
    out.sustained[sel] = True
    for name, val in feats.items():
        getattr(out, name)[idx] = val
    out.misfit_cm2[sel] = misfit[good]
    if res_vec is not None:
        out.residual[sel] = res_vec[good]
        # (n_t * c, not -1: no member may be scored, as on a clip of 3-4 cycles whose FFT
        # line the models a little lower do not reach)
        out.misfit_residual[sel] = mis_vec[good].reshape(int(good.sum()), n_t * c)
    out.delay_ms[idx] = al.delay_ms
    out.window[idx] = win
    out.misfit_window[sel] = n_w
    if keep_aligned:
        n_w = int(win.max())
        out.aligned_model = np.full((n_mem, n_w, c), np.nan)
        out.aligned_exp = np.full((n_mem, n_w, c), np.nan)
        past = (np.arange(n_w)[None, :] >= win[:, None])[..., None]
        out.aligned_model[idx] = np.where(past, np.nan, al.model[:, :n_w])
        out.aligned_exp[idx] = np.where(past, np.nan, al.exp[:, :n_w])
    return out


def _penalized(xp: Experiment, safe: np.ndarray) -> Evaluation:
    """The Evaluation of members (N, samples, C) none of which sustains vibration: J the
    penalty graded by the last third's swing against the experiment's, every error NaN."""
    n_mem, _, c = safe.shape
    nseg = c // 2
    # How far a member that does not sustain falls short: the last third's swing.
    p2 = np.ptp(safe[:, 2 * safe.shape[1] // 3:], axis=1).max(axis=1)
    nan = np.full((n_mem, c), np.nan)
    return Evaluation(
        objective=PENALTY * (2.0 - np.minimum(p2 / max(xp.exp_ptp, 1e-12), 1.0)),
        sustained=np.zeros(n_mem, bool), f_tilde_hz=np.full(n_mem, np.nan),
        h_tilde_cm=nan.copy(), a_tilde_cm=nan.copy(), time_rms_cm=np.full(n_mem, np.nan),
        spectral_cm=np.full(n_mem, np.nan), phase_lr_err_deg=np.full((n_mem, nseg), np.nan),
        closed_err=np.full((n_mem, nseg), np.nan), delay_ms=np.full(n_mem, np.nan),
        exp_f0_hz=nan.copy(), model_f0_hz=nan.copy(), exp_a0_cm=nan.copy(),
        model_a0_cm=nan.copy(), exp_h_cm=nan.copy(), model_h_cm=nan.copy(),
        exp_phase_rad=nan.copy(), model_phase_rad=nan.copy(),
        window=np.zeros(n_mem, dtype=np.int64))


def _likelihood_difference(xp: Experiment, safe: np.ndarray,
                           aligned: np.ndarray | None) -> np.ndarray:
    """x_e − x_m (G, n_w, C) of the likelihood (`score`): the experiment's first n_w
    samples against `aligned` (G, n_w, C), the model at its maximum-likelihood delay, or,
    without it, the cubic interpolation of `safe` (G, samples, C) at the delay found in it
    (n_w shortened to samples − span − 4 where `safe` cannot reach every delay, and the
    delays to samples − 6 where it is shorter than a period and the window: a member as
    short as a 30-frame clip, as the noise floor's noisy copies of it are)."""
    if aligned is None:
        n_w, span = likelihood_window(xp)
        span = max(0, min(span, safe.shape[1] - 6))
        n_w = max(1, min(n_w, safe.shape[1] - span - 4))
        # Delays 1 ... span + 1: the cubic needs a model sample before the first position.
        tau = least_squares_delay(xp.exp[:n_w], safe, 1, span + 1)
        lik = shift_signal(safe, np.arange(n_w)[None, :] + tau[:, None])
    else:
        lik = np.where(np.isfinite(aligned), aligned, 0.0)
        n_w = lik.shape[1]
    return xp.exp[None, :n_w] - lik


def _features(xp: Experiment, e_w: np.ndarray, m_w: np.ndarray, nseg: int) -> dict[str, np.ndarray]:
    """Error variables of aligned pairs (G, L, C) sharing one window length L."""
    fe, ae, pe = _harmonics(xp, e_w)
    fm, am, pm = _harmonics(xp, m_w)
    he = _h(xp, e_w, fe)
    hm = _h(xp, m_w, fm)
    n_fft = max(xp.lengths.n_fft, e_w.shape[1])
    _, se, _ = amplitude_spectrum(e_w, xp.fs, n_fft=n_fft, axis=-2)
    _, sm, _ = amplitude_spectrum(m_w, xp.fs, n_fft=n_fft, axis=-2)
    d_ph = _phase_lr(pm, nseg) - _phase_lr(pe, nseg)
    return {
        "f_tilde_hz": np.mean(fe - fm, axis=1), "h_tilde_cm": he - hm,
        "a_tilde_cm": ae - am,
        "time_rms_cm": np.sqrt(np.mean((e_w - m_w) ** 2, axis=(1, 2))),
        "spectral_cm": np.sqrt(np.sum((se - sm) ** 2, axis=1).mean(axis=1)),
        "spec_diff": se - sm,
        "phase_lr_err_deg": np.degrees(np.angle(np.exp(1j * d_ph))),
        "closed_err": _closed_fraction(m_w) - _closed_fraction(e_w),
        "exp_f0_hz": fe, "model_f0_hz": fm, "exp_a0_cm": ae, "model_a0_cm": am,
        "exp_h_cm": he, "model_h_cm": hm, "exp_phase_rad": pe, "model_phase_rad": pm,
    }

def _residual(xp: Experiment, part: dict[str, np.ndarray], diff: np.ndarray) -> np.ndarray:
    """r (G, R) of `compare` for pairs sharing one window, `diff` = x_e − x_m (G, L, C)."""
    g, w_len, c = diff.shape
    tol = xp.tol
    time = np.zeros((g, xp.lengths.n_fft, c))
    time[:, :w_len] = diff * np.sqrt(xp.time_weight) / (tol.a_cm * np.sqrt(w_len * c))
    h = np.where(np.isfinite(part["h_tilde_cm"]), part["h_tilde_cm"], 0.0)
    return np.concatenate([part["f_tilde_hz"][:, None] / tol.f_hz,
                           h / (tol.h_cm * np.sqrt(c)),
                           part["a_tilde_cm"] / (tol.a_cm * np.sqrt(c)),
                           time.reshape(g, -1),
                           part["spec_diff"].reshape(g, -1) / (tol.a_cm * np.sqrt(c))],
                          axis=1)

def _harmonics(xp: Experiment, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """First-harmonic (f0 Hz, A0, phase rad) of (N, L, C), each (N, C)."""
    if not xp.short:
        n_fft = max(xp.lengths.n_fft, x.shape[-2])  # zero-padded when shorter
        h = interpolated_fft(x, xp.fs, n_fft=n_fft, axis=-2)
        return h.f0_hz, h.a0, h.phi0
    xc = np.moveaxis(x, -1, -2)  # (N, C, L)
    f, _ = short_clip_f0(xc, xp.fs, fmin_hz=50.0, fmax_hz=min(1000.0, 0.45 * xp.fs))
    a, ph = sinusoid_fit(xc, np.asarray(f), xp.fs)
    return np.asarray(f), a, ph

def _h(xp: Experiment, x: np.ndarray, f0: np.ndarray) -> np.ndarray:
    """h (eq. 4.6) per member and channel; the clip's peak-to-peak where it holds fewer
    than one complete cycle between closures."""
    out = np.empty(x.shape[0:1] + x.shape[2:])
    for i in range(x.shape[0]):
        f = float(np.nanmedian(f0[i])) if np.isfinite(f0[i]).any() else np.nan
        h = peak_to_peak_h(x[i], xp.fs, f) if np.isfinite(f) else np.full(x.shape[2],
                                                                           np.nan)
        out[i] = np.where(np.isfinite(h), h, np.ptp(x[i], axis=0))
    return out



def _max_abs(x: np.ndarray) -> float:
    """max |x| over the finite entries; NaN when there are none (a non-vibrating member)."""
    x = np.abs(x[np.isfinite(x)])
    return float(x.max()) if x.size else float("nan")


def _short_f0(x: np.ndarray, fs_hz: float) -> float:
    """The experiment's f0 (Hz) by the short-clip fit of its largest channel (NaN: none)."""
    ch = int(np.argmax(np.ptp(x, axis=0)))
    seg = x[: min(x.shape[0], 512), ch]
    f, _ = short_clip_f0(seg, fs_hz, fmin_hz=50.0, fmax_hz=min(1000.0, 0.45 * fs_hz))
    return float(f)


def sinusoid_fit(x: np.ndarray, f_hz: np.ndarray, fs_hz: float
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Amplitude and cosine phase (rad, at the first sample) of the least-squares sinusoid
    at `f_hz` (...) with an offset, for `x` (..., L); NaN where f is not finite."""
    t = np.arange(x.shape[-1]) / fs_hz
    f = np.where(np.isfinite(f_hz), f_hz, 100.0)
    w = 2.0 * np.pi * f[..., None] * t
    basis = np.stack([np.ones_like(w), np.cos(w), np.sin(w)], axis=-1)  # (..., L, 3)
    gram = np.einsum("...li,...lj->...ij", basis, basis)
    rhs = np.einsum("...li,...l->...i", basis, x)
    coef = np.linalg.solve(gram, rhs[..., None])[..., 0]
    amp = np.hypot(coef[..., 1], coef[..., 2])
    # x ≈ a cos wt + b sin wt = A cos(wt − atan2(b, a)): numpy's DFT phase convention.
    phase = -np.arctan2(coef[..., 2], coef[..., 1])
    bad = ~np.isfinite(f_hz)
    return np.where(bad, np.nan, amp), np.where(bad, np.nan, phase)


def _phase_lr(phase: np.ndarray, nseg: int) -> np.ndarray:
    """φ(e^L_i) − φ(e^R_i) per segment (rad) from the channel phases (N, 2n): the left
    excursion is −y^L, a phase shift of π."""
    return phase[:, :nseg] + np.pi - phase[:, nseg:]


def _closed_fraction(x: np.ndarray) -> np.ndarray:
    """Fraction of samples with segment i closed, (N, n), for x (N, L, 2n)."""
    nseg = x.shape[-1] // 2
    gap = x[..., nseg:] - x[..., :nseg]
    top = np.maximum(gap.max(axis=1, keepdims=True), 1e-12)
    return (gap <= CLOSED_FRACTION * top).mean(axis=1)
