"""Fundamental frequency of short clips (1.5 to 3 cycles, e.g. 30 frames
at 4000 fps), where an FFT has far too coarse a resolution (fs/N = 133 Hz for N = 30).

Method: a nonlinear least-squares fit of an offset plus a sum of harmonics,

    x(t) ≈ c0 + Σ_{h=1..H} [a_h cos(2π h f t) + b_h sin(2π h f t)],

solved by variable projection (for a fixed f the model is linear: the residual sum of squares
RSS(f) is a projection), minimised over f by a grid search followed by zooming grids and a
final parabola. The first pass uses H = 1 (a single sinusoid cannot be fitted equally well by
half its frequency, so it has no octave ambiguity); the second pass refines with `harmonics`
harmonics inside ±20 % of the first estimate (glottal waveforms are not sinusoids, and
ignoring their harmonics biases f on a 1.5-cycle clip by several percent).

Uncertainty: Gauss-Newton, var(f) = σ² [JᵀJ]⁻¹_ff with σ² = RSS/(N − p); since the Hessian
of RSS is 2 JᵀJ at the minimum, var(f) = 2 σ² / RSS''(f), read off the final parabola.
Everything is vectorized over the leading axes of `x`.
"""

from __future__ import annotations

import numpy as np

from ..errors import WaveformError
from ..waveform import Waveform

_COARSE_POINTS = 256
_ZOOM_POINTS = 9
_ZOOM_ROUNDS = 6


def _basis(f_hz: np.ndarray, t_s: np.ndarray, harmonics: int) -> np.ndarray:
    """Design matrices (..., N, 1 + 2H) for frequencies `f_hz` (...,)."""
    h = np.arange(1, harmonics + 1)
    arg = 2.0 * np.pi * f_hz[..., None, None] * h * t_s[:, None]  # (..., N, H)
    ones = np.ones(arg.shape[:-1] + (1,))
    return np.concatenate([ones, np.cos(arg), np.sin(arg)], axis=-1)


def _rss(x: np.ndarray, f_hz: np.ndarray, t_s: np.ndarray, harmonics: int) -> np.ndarray:
    """Residual sum of squares of the best fit at each frequency.

    `x` is (M, N), `f_hz` is (M, K) or (K,) (shared grid); returns (M, K). The residual is
    formed explicitly (not as |x|² − |Qᵀx|²) so that it stays accurate for noise-free clips.
    """
    q, _ = np.linalg.qr(_basis(f_hz, t_s, harmonics))  # (..., K, N, p)
    if f_hz.ndim == 1:
        coef = np.einsum("knp,mn->mkp", q, x)
        fit = np.einsum("knp,mkp->mkn", q, coef)
    else:
        coef = np.einsum("mknp,mn->mkp", q, x)
        fit = np.einsum("mknp,mkp->mkn", q, coef)
    r = x[:, None, :] - fit
    return np.einsum("mkn,mkn->mk", r, r)


def _zoom(x: np.ndarray, f0: np.ndarray, step: np.ndarray, t_s: np.ndarray, harmonics: int,
          lo: float, hi: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Refine per-row minima `f0` (M,) on shrinking local grids; return f, RSS, RSS''."""
    offsets = np.arange(_ZOOM_POINTS) - _ZOOM_POINTS // 2
    for _ in range(_ZOOM_ROUNDS):
        grid = np.clip(f0[:, None] + step[:, None] * offsets, lo, hi)
        rss = _rss(x, grid, t_s, harmonics)
        i = np.argmin(rss, axis=1)
        f0 = grid[np.arange(len(f0)), i]
        step = step / 3.0
    # Final parabola through the minimum and its neighbours on an even grid.
    grid = np.clip(f0[:, None] + step[:, None] * np.array([-1.0, 0.0, 1.0]), lo, hi)
    rl, rp, rr = _rss(x, grid, t_s, harmonics).T
    denom = rl - 2.0 * rp + rr
    h = grid[:, 2] - grid[:, 1]
    ok = (denom > 0) & (h > 0)
    shift = np.where(ok, 0.5 * (rl - rr) / np.where(ok, denom, 1.0), 0.0)
    shift = np.clip(shift, -1.0, 1.0)
    f = f0 + shift * np.where(h > 0, h, 0.0)
    curvature = np.where(ok, denom / np.where(h > 0, h, 1.0) ** 2, 0.0)  # RSS'' in 1/Hz²
    rss_min = rp - 0.25 * (rl - rr) * shift
    return f, np.maximum(rss_min, 0.0), curvature


def short_clip_f0(x: np.ndarray, fs_hz: float, fmin_hz: float = 50.0,
                  fmax_hz: float = 1000.0, harmonics: int = 3) -> tuple[float, float]:
    """Fundamental frequency (Hz) and its 1-σ uncertainty (Hz) of a short clip.

    `x` is (..., samples); the fit runs along the last axis, vectorized over the leading ones
    (then the two results are arrays of the leading shape). Works on 1.5-3 cycles (30 samples
    at 4000 Hz: within 2 % on glottal-like clips, much better on tones). `harmonics` is the
    number of harmonics in the refining fit; it is reduced so that the model keeps fewer
    parameters than samples and stays below Nyquist. A constant clip gives (nan, inf).
    """
    x = np.asarray(x, dtype=np.float64)
    lead = x.shape[:-1]
    n = x.shape[-1]
    if n < 8:
        raise ValueError(f"short_clip_f0 needs at least 8 samples, got {n}")
    if not fmin_hz > 0 or not fmax_hz > fmin_hz:
        raise ValueError(f"need 0 < fmin_hz < fmax_hz, got {fmin_hz}, {fmax_hz}")
    xm = x.reshape(-1, n)
    xm = xm - xm.mean(axis=1, keepdims=True)
    t_s = np.arange(n) / float(fs_hz)
    lo = float(fmin_hz)
    hi = float(min(fmax_hz, 0.49 * fs_hz))

    # Pass 1: one sinusoid on a log grid (no octave ambiguity).
    grid = np.geomspace(lo, hi, _COARSE_POINTS)
    rss = _rss(xm, grid, t_s, 1)
    i = np.argmin(rss, axis=1)
    f1 = grid[i]
    step = f1 * (grid[1] / grid[0] - 1.0)
    f1, _, _ = _zoom(xm, f1, step, t_s, 1, lo, hi)

    # Pass 2: harmonics, inside ±20 % of the first estimate.
    f_top = 1.2 * float(np.max(f1)) if f1.size else hi
    h_max = max(1, int(min(harmonics, (n - 2) // 4, np.floor(0.49 * fs_hz / f_top))))
    f, rss_min, curv = _zoom(xm, f1, 0.2 * f1 / (_ZOOM_POINTS // 2), t_s, h_max,
                             lo, hi)
    p = 2 + 2 * h_max  # offset, H harmonics (2 each), and f itself
    sigma2 = rss_min / max(n - p, 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        unc = np.where(curv > 0, np.sqrt(2.0 * sigma2 / curv), np.inf)
    energy = np.einsum("mn,mn->m", xm, xm)
    flat = energy <= 1e-24 * n
    f = np.where(flat, np.nan, f)
    unc = np.where(flat, np.inf, unc)
    if lead == ():
        return float(f[0]), float(unc[0])
    return f.reshape(lead), unc.reshape(lead)


def require_cycles(wf: Waveform, min_cycles: float) -> float:
    """The number of cycles of `wf`'s fundamental, at least `min_cycles`: the short-clip f0
    of the total glottal gap (right edges minus left edges, the signal the clip's f0 is
    measured on; one edge that barely moves or is mis-segmented does not decide it), over
    at most its first 512 samples.

    Raises:
        WaveformError: Fewer than `min_cycles` cycles (naming the file's rows and the f0
            found), or fewer than 8 samples (the f0 fit needs 8).
    """
    data, fs_hz = wf.data, wf.fs_hz
    where = wf.path or wf.source
    n = data.shape[0]
    if n < 8:
        raise WaveformError(f"{where}: column time_ms, row {n}: only {n} rows (need 8)")
    half = len(wf.channels) // 2
    x = data[:, half:].sum(axis=1) - data[:, :half].sum(axis=1)
    if np.ptp(x) <= 1e-12 * max(float(np.abs(x).max()), 1e-300):
        x = data[:, int(np.argmax(np.ptp(data, axis=0)))]  # a gap held constant: one edge
    # The f0 fit needs only a few cycles: at most the first 512 samples keep it cheap.
    f0, _ = short_clip_f0(x[: min(n, 512)], fs_hz, fmin_hz=min(50.0, 0.25 * fs_hz),
                          fmax_hz=0.45 * fs_hz)
    cycles = float(f0 * n / fs_hz) if np.isfinite(f0) else 0.0
    if cycles < min_cycles:
        raise WaveformError(f"{where}: rows 1-{n}: the total glottal gap holds fewer than "
                            f"{min_cycles:g} cycles ({cycles:.2f} of f0 ≈ {f0:.4g} Hz over "
                            f"{1e3 * n / fs_hz:.4g} ms)")
    return cycles
