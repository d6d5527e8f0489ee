"""Alignment of a model waveform set to an experimental one (docs/model.md §3, thesis section 5.2).

Unbiased cross-correlation R(τ) = 1/count(τ) Σ_n x_e(n) x_m(n+τ) (count = N − |τ| for equal
lengths), of the mean-removed signals, summed over all channels so that one delay serves
every channel and the left/right phase is kept [choice, docs/model.md §3]. The delay is the first
peak of R, refined by the parabola τ* = τ_p − ½ (R_r − R_l)/(R_r − 2R_p + R_l). Delays of
either sign: "first" means the significant local maximum nearest to τ = 0 (within
`peak_fraction` of the range of R from its maximum), which for periodic signals picks the
shift smaller than half a period. A positive delay means the model lags the experiment,
x_m(n + τ) ≈ x_e(n). The fractional shift is applied to the model by cubic (Keys, a = −½)
interpolation.

Everything is vectorized: `exp` is (samples, channels) and `model` (..., samples, channels);
one delay per leading index. By default the aligned pairs of a batch share one length (the
smallest common window); with `own_window=True` each member keeps all of its own common
samples, so that a member's numbers do not depend on which other members share its batch
(the tuning objective).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.fft import irfft, next_fast_len, rfft


@dataclass(frozen=True)
class Alignment:
    """Delay (samples and ms, shape (...)) and the aligned pair, each (..., L, channels).

    `exp` is the experimental signal from sample `start` (...) on; `model` is the model
    resampled at n + delay for the same samples.
    """

    delay_samples: np.ndarray
    delay_ms: np.ndarray
    exp: np.ndarray
    model: np.ndarray
    start: np.ndarray
    length: np.ndarray | None = None  # (...) samples of each pair (NaN after, own_window)


def cross_correlation(exp: np.ndarray, model: np.ndarray, max_lag: int
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Unbiased cross-correlation summed over channels: (lags (2M−1,), R (..., 2M−1)).

    `exp` (Ne, C) or (..., Ne, C), `model` (..., Nm, C); means removed per channel.
    """
    exp = np.asarray(exp, dtype=np.float64)
    model = np.asarray(model, dtype=np.float64)
    ne, nm = exp.shape[-2], model.shape[-2]
    xe = exp - exp.mean(axis=-2, keepdims=True)
    xm = model - model.mean(axis=-2, keepdims=True)
    n_fft = next_fast_len(ne + nm)
    c = irfft(np.conj(rfft(xe, n_fft, axis=-2)) * rfft(xm, n_fft, axis=-2), n_fft, axis=-2)
    c = c.sum(axis=-1)  # (..., n_fft): index τ ≥ 0 at τ, τ < 0 at n_fft + τ
    lags = np.arange(-max_lag + 1, max_lag)
    # Overlap of n ∈ [0, Ne) with n + τ ∈ [0, Nm): the unbiased normalisation.
    count = np.minimum(ne, nm - lags) - np.maximum(0, -lags)
    return lags, c[..., lags % n_fft] / count


def find_delay(lags: np.ndarray, r: np.ndarray, peak_fraction: float = 0.2) -> np.ndarray:
    """First significant peak of R nearest to zero lag, parabolically refined (samples)."""
    rl, rp, rr = r[..., :-2], r[..., 1:-1], r[..., 2:]
    is_peak = (rp > rl) & (rp >= rr)
    r_max = r.max(axis=-1, keepdims=True)
    r_min = r.min(axis=-1, keepdims=True)
    significant = rp >= r_max - peak_fraction * (r_max - r_min)
    cand = is_peak & significant
    inner = lags[1:-1]
    score = np.where(cand, np.abs(inner) + 1e-3 * (inner < 0), np.inf)
    i = np.argmin(score, axis=-1)
    none = ~np.isfinite(np.take_along_axis(score, i[..., None], axis=-1)[..., 0])
    # No interior peak (monotone R over the lag range): fall back to the global maximum.
    i = np.where(none, np.clip(np.argmax(r[..., 1:-1], axis=-1), 0, inner.size - 1), i)
    a = np.take_along_axis(rl, i[..., None], axis=-1)[..., 0]
    b = np.take_along_axis(rp, i[..., None], axis=-1)[..., 0]
    c = np.take_along_axis(rr, i[..., None], axis=-1)[..., 0]
    denom = a - 2.0 * b + c
    with np.errstate(divide="ignore", invalid="ignore"):
        shift = np.where(denom < 0, -0.5 * (c - a) / denom, 0.0)
    return inner[i] + np.clip(shift, -1.0, 1.0)


def lag_mse(exp: np.ndarray, model: np.ndarray, lo: int, hi: int) -> np.ndarray:
    """Mean squared difference Σ_n,c (exp[n, c] − model[n + τ, c])² / (Ne C) at every integer
    lag τ = lo, ..., hi (..., hi − lo + 1), `exp` (Ne, C) compared whole: `model`
    (..., Nm, C) must hold samples 0 ≤ n + τ < Nm for all of them (Nm ≥ Ne + hi, lo ≥ 0).
    Raw signals (no means removed); one FFT cross term and cumulative sums of the squares."""
    exp = np.asarray(exp, dtype=np.float64)
    model = np.asarray(model, dtype=np.float64)
    ne, nm = exp.shape[-2], model.shape[-2]
    if lo < 0 or nm < ne + hi:
        raise ValueError(f"lags {lo}..{hi} need model samples 0..{ne + hi - 1}, model has {nm}")
    n_fft = next_fast_len(nm + ne)
    cross = irfft(np.conj(rfft(exp, n_fft, axis=-2)) * rfft(model, n_fft, axis=-2), n_fft,
                  axis=-2).sum(axis=-1)
    lags = np.arange(lo, hi + 1)
    cum_m = np.concatenate([np.zeros(model.shape[:-2] + (1,)),
                            np.cumsum(np.sum(model ** 2, axis=-1), axis=-1)], axis=-1)
    sq = float(np.sum(exp ** 2)) + cum_m[..., lags + ne] - cum_m[..., lags]
    return (sq - 2.0 * cross[..., lags]) / (ne * exp.shape[-1])


def least_squares_delay(exp: np.ndarray, model: np.ndarray | list[np.ndarray], lo: int,
                        hi: int) -> np.ndarray:
    """Delay τ ∈ [lo, hi] (samples) of the model against the whole of `exp` (Ne, C) that
    minimizes the mean squared difference (`lag_mse`): the maximum-likelihood delay under
    Gaussian noise on the raw edges, every member compared on the same samples of `exp`.
    `model` (..., Nm, C) with Nm ≥ Ne + hi + 1, or P such arrays, the j-th sampled j/P of a
    sample later (from a finer trajectory): searched in steps of 1/P, then refined by the
    parabola through the smallest and its neighbours. Unlike the largest cross-correlation
    (`find_delay`) it is not drawn towards the lag of the largest swing (an amplitude that
    still changes), and it does not compare members on different windows of the data.
    Between whole samples at the camera's rate the squared difference is rough (the
    closure's kinks), so P > 1 finds the sub-sample optimum."""
    phases = model if isinstance(model, list) else [model]
    n_ph = len(phases)
    # Interleaved: entry i P + j is lag lo + i + j / P.
    mse = np.stack([lag_mse(exp, m, lo, hi) for m in phases], axis=-1)
    mse = mse.reshape(mse.shape[:-2] + (-1,))
    taus = lo + np.arange(mse.shape[-1]) / n_ph
    i = np.clip(np.argmin(mse, axis=-1), 1, taus.size - 2)
    a, b, c = (np.take_along_axis(mse, (i + o)[..., None], axis=-1)[..., 0] for o in (-1, 0, 1))
    denom = a - 2.0 * b + c
    with np.errstate(divide="ignore", invalid="ignore"):
        shift = np.where(denom > 0, 0.5 * (a - c) / denom, 0.0)
    return np.clip(taus[i] + np.clip(shift, -1.0, 1.0) / n_ph, lo, taus[-1])


def _cubic_weights(u: np.ndarray) -> np.ndarray:
    """Keys cubic convolution (a = −½) weights for taps −1, 0, 1, 2 at fraction u."""
    u2, u3 = u * u, u * u * u
    return np.stack([-0.5 * u3 + u2 - 0.5 * u,
                     1.5 * u3 - 2.5 * u2 + 1.0,
                     -1.5 * u3 + 2.0 * u2 + 0.5 * u,
                     0.5 * u3 - 0.5 * u2], axis=-1)


def shift_signal(x: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """Sample `x` (..., N, C) at fractional `positions` (..., L) by cubic interpolation.

    Positions must lie in [1, N − 3] for all four taps to be inside; they are clipped.
    """
    n = x.shape[-2]
    pos = np.clip(positions, 1.0, n - 2.0 - 1e-9)
    i0 = np.floor(pos).astype(np.int64)
    w = _cubic_weights(pos - i0)  # (..., L, 4)
    out = np.zeros(positions.shape + (x.shape[-1],))
    for tap in range(4):
        idx = np.clip(i0 + tap - 1, 0, n - 1)
        out += w[..., tap, None] * np.take_along_axis(x, idx[..., None], axis=-2)
    return out


def align(exp: np.ndarray, model: np.ndarray, fs_hz: float, max_lag: int | None = None,
          peak_fraction: float = 0.2, own_window: bool = False) -> Alignment:
    """Delay of `model` against `exp` and the aligned pair (docs/model.md §3).

    `exp` (Ne, C), `model` (..., Nm, C); `max_lag` (samples, default min(Ne, Nm)//4) bounds
    |τ|. The aligned pair keeps the L samples where both exist with full interpolation
    support, L the same for every leading index (the smallest over the batch). With
    `own_window` every leading index keeps its own L_i = `length[...]` samples: the arrays
    are (..., max L_i, C), NaN after sample L_i, and each pair equals what aligning that
    member alone gives.
    """
    exp = np.asarray(exp, dtype=np.float64)
    model = np.asarray(model, dtype=np.float64)
    if exp.ndim == 1:
        exp = exp[:, None]
    if model.ndim == 1:
        model = model[:, None]
    ne, nm = exp.shape[-2], model.shape[-2]
    if exp.shape[-1] != model.shape[-1]:
        raise ValueError(f"channel counts differ: exp {exp.shape[-1]}, model {model.shape[-1]}")
    if max_lag is None:
        max_lag = max(2, min(ne, nm) // 4)
    lags, r = cross_correlation(exp, model, max_lag)
    delay = find_delay(lags, r, peak_fraction)
    lead = delay.shape
    # Samples n of exp with 1 ≤ n + τ ≤ Nm − 3 (cubic support) and 0 ≤ n < Ne.
    start = np.maximum(0, np.ceil(1.0 - delay)).astype(np.int64)
    stop = np.minimum(ne, np.floor(nm - 3.0 - delay).astype(np.int64) + 1)
    lengths = stop - start
    length = int(np.min(lengths)) if delay.size else 0
    if length < 4:
        raise ValueError(f"signals too short to align: {length} common samples at delay "
                         f"{np.ravel(delay)[:1]} samples")
    if own_window:
        length = int(np.max(lengths))
    else:
        lengths = np.full(lead, length, dtype=np.int64)
    n_idx = start[..., None] + np.arange(length)  # (..., L)
    inside = np.arange(length) < lengths[..., None]  # (..., L)
    # Past a member's own window the indices are clipped; those samples become NaN below.
    n_idx = np.minimum(n_idx, ne - 1)
    model_b = np.broadcast_to(model, lead + model.shape[-2:])
    exp_b = np.broadcast_to(exp, lead + exp.shape[-2:])
    model_al = shift_signal(model_b, n_idx + delay[..., None])
    exp_al = np.take_along_axis(exp_b, n_idx[..., None], axis=-2)
    if own_window:
        model_al = np.where(inside[..., None], model_al, np.nan)
        exp_al = np.where(inside[..., None], exp_al, np.nan)
    return Alignment(delay, delay * 1e3 / fs_hz, exp_al, model_al, start, lengths)
