"""The exact likelihood of a waveform: the six edges as the camera saw them, given a member's
simulated edges, with the first frame's time after the start from rest marginalized.

The camera (docs/posterior.md, section 1) samples the edges at its frame rate from a first
frame t0 after the start from rest, adds Gaussian noise of `noise_px` pixels rms and rounds
to the pixel. Per sample the rounded Gaussian is, by Sheppard's correction, a Gaussian of
variance σ² = (noise_px² + 1/12) px²; the samples are independent, so for frames y (F, C)
and a member's edges x(t)

    log L(t0) = -SSE(t0) / (2σ²) - (F C / 2) log(2π σ²),
    SSE(t0) = Σ_k Σ_c (y[k, c] - x(t0 + k / fs)[c])².

t0 is uniform on `onset_ms`; log L = log ∫ L(t0) dt0 / (hi - lo). SSE is evaluated on the
simulation's output grid for every t0 at once (cross-correlations by FFT) and the integral
is taken by Laplace's method around each local minimum (a parabola through the grid point
and its neighbours): the peak in t0 is much narrower than the grid (a few µs against
50 µs), and SSE is quadratic in a shift that is small against a period.

The pixel (cm) is read off the waveform itself: a quantized waveform's values are integer
multiples of it (`pixel_cm`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Sheppard's correction: the variance of rounding to the pixel, in px².
ROUNDING_VAR_PX2 = 1.0 / 12.0


@dataclass(frozen=True)
class EdgeLikelihood:
    """Per member: `log_lik` (N,) (−inf for a member without finite edges), the best first
    frame `onset_ms` (N,) and the rms misfit there `rms_px` (N,) in camera pixels."""

    log_lik: np.ndarray
    onset_ms: np.ndarray
    rms_px: np.ndarray


def pixel_cm(frames: np.ndarray, where: str = "waveform") -> float:
    """The pixel (cm) a quantized waveform (F, C) is a whole multiple of.

    Raises:
        ValueError: Values that lie on no common lattice (an unquantized waveform), named.
    """
    y = np.asarray(frames, dtype=np.float64)
    u = np.unique(np.abs(y[np.isfinite(y)]))
    steps = np.diff(u)
    steps = steps[steps > 1e-9]
    if steps.size == 0:
        raise ValueError(f"{where}: constant edges; no pixel to read")
    step = float(steps.min())
    off = np.abs(y / step - np.rint(y / step))
    if off.max() > 1e-4:
        raise ValueError(f"{where}: the edges are not quantized to a pixel (value "
                         f"{y.flat[int(off.argmax())]:.6g} cm is {off.max():.3f} of the "
                         f"smallest step {step:.6g} cm off its lattice)")
    return step


def edge_log_likelihood(edges: np.ndarray, edges_fs_hz: float, frames: np.ndarray,
                        fs_hz: float, px_cm: float, noise_px: float,
                        onset_ms: tuple[float, float]) -> EdgeLikelihood:
    """The likelihood (module docstring) of frames (F, C) cm at `fs_hz` for every member's
    edges (N, T, C) cm sampled at `edges_fs_hz` from the start from rest (t = 0).

    `edges_fs_hz` must be a whole multiple of `fs_hz`, and the edges must reach the last
    frame of the latest onset."""
    x = np.asarray(edges, dtype=np.float64)
    y = np.asarray(frames, dtype=np.float64)
    n, t_len, c = x.shape
    f_len = y.shape[0]
    step = int(round(edges_fs_hz / fs_hz))
    if step < 1 or abs(step * fs_hz - edges_fs_hz) > 1e-6 * edges_fs_hz:
        raise ValueError(f"likelihood: edges at {edges_fs_hz:g} Hz are not a whole multiple "
                         f"of the frame rate {fs_hz:g} Hz")
    lo = int(np.ceil(onset_ms[0] * edges_fs_hz / 1000.0 - 1e-9))
    hi = int(np.floor(onset_ms[1] * edges_fs_hz / 1000.0 + 1e-9))
    span = step * (f_len - 1) + 1
    if hi + span > t_len:
        raise ValueError(f"likelihood: the edges hold {t_len} samples, onsets up to "
                         f"{onset_ms[1]:g} ms need {hi + span}")
    finite = np.isfinite(x).all(axis=(1, 2))
    x = np.where(finite[:, None, None], x, 0.0)
    sse = _sse(x, y, step, lo, hi)  # (N, O)
    var = px_cm ** 2 * (noise_px ** 2 + ROUNDING_VAR_PX2)
    h_ms = 1000.0 / edges_fs_hz
    # Local minima of SSE over the onset grid, each integrated by Laplace's method.
    left, mid, right = sse[:, :-2], sse[:, 1:-1], sse[:, 2:]
    curv = 0.5 * (left - 2.0 * mid + right)  # SSE ≈ s_min + curv (δ / h)²
    slope = 0.5 * (right - left)
    is_min = (mid <= left) & (mid <= right) & (curv > 0)
    s_min = np.where(is_min, mid - slope ** 2 / (4.0 * np.where(is_min, curv, 1.0)), np.inf)
    terms = np.where(is_min, -s_min / (2.0 * var) + np.log(h_ms)
                     + 0.5 * np.log(2.0 * np.pi * var / np.where(is_min, curv, 1.0)), -np.inf)
    top = terms.max(axis=1)
    safe = np.where(np.isfinite(top), top, 0.0)
    with np.errstate(divide="ignore"):  # a member without a minimum: log 0
        log_int = safe + np.log(np.exp(terms - safe[:, None]).sum(axis=1))
    log_lik = (log_int - np.log(onset_ms[1] - onset_ms[0])
               - 0.5 * f_len * c * np.log(2.0 * np.pi * var))
    best = np.argmin(np.where(is_min, s_min, np.inf), axis=1)
    ok = finite & np.isfinite(top)
    rows = np.arange(n)
    delta = np.where(is_min[rows, best], -slope[rows, best] / (2.0 * np.where(
        is_min[rows, best], curv[rows, best], 1.0)), 0.0)
    onset = (lo + 1 + best + delta) * h_ms
    rms = np.sqrt(np.maximum(s_min[rows, best], 0.0) / (f_len * c)) / px_cm
    return EdgeLikelihood(np.where(ok, log_lik, -np.inf), np.where(ok, onset, np.nan),
                          np.where(ok, rms, np.nan))


def _sse(x: np.ndarray, y: np.ndarray, step: int, lo: int, hi: int) -> np.ndarray:
    """SSE (N, hi - lo + 1) of frames y (F, C) against x (N, T, C) sampled every `step`
    samples from first sample o = lo..hi: Σy² − 2 Σ y x(o + step k) + Σ x(o + step k)²,
    the sums over k by FFT correlation."""
    n, t_len, c = x.shape
    f_len = y.shape[0]
    span = step * (f_len - 1) + 1
    nfft = 1 << int(np.ceil(np.log2(t_len + span)))
    comb = np.zeros(span)
    comb[::step] = 1.0
    cross = np.zeros((n, nfft // 2 + 1), dtype=np.complex128)
    for ch in range(c):  # a channel at a time: (N, nfft) spectra, not (N, nfft, C)
        y_up = np.zeros(span)
        y_up[::step] = y[:, ch]
        cross += np.fft.rfft(x[:, :, ch], nfft, axis=1) * np.conj(np.fft.rfft(y_up, nfft))
    energy = np.fft.rfft((x * x).sum(axis=2), nfft, axis=1) * np.conj(np.fft.rfft(comb, nfft))
    corr = np.fft.irfft(cross, nfft, axis=1)[:, lo:hi + 1]
    power = np.fft.irfft(energy, nfft, axis=1)[:, lo:hi + 1]
    return float((y * y).sum()) - 2.0 * corr + power
