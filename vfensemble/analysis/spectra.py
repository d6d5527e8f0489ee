"""Amplitude spectra and the interpolated FFT (docs/model.md, eqs. 5.1-5.4).

Conventions: numpy's DFT, mean removed, A_k = 2|X_k| / Σw in the signal's units; the
rectangular window is the thesis' barycenter scheme, a Hann window is offered beside it;
a window holding fewer than `min_cycles` periods is flagged `too_short` and returns NaN.
The formulas, the phase convention and the measured accuracy on tones: docs/analysis.md,
"Spectra and the interpolated FFT".
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

WINDOWS = ("rect", "hann")


def _window(name: str, n: int) -> np.ndarray:
    if name == "rect":
        return np.ones(n)
    if name == "hann":
        return 0.5 - 0.5 * np.cos(2.0 * np.pi * np.arange(n) / n)  # periodic (DFT-even)
    raise ValueError(f"window must be one of {WINDOWS}, got {name!r}")


def amplitude_spectrum(x: np.ndarray, fs_hz: float, n_fft: int | None = None,
                       window: str = "rect", axis: int = -1
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One-sided amplitude spectrum: (f_hz (K,), amplitude (..., K, ...), phase_rad).

    The mean is removed, the window applied, the signal zero-padded to `n_fft` (default: its
    length), A_k = 2|X_k|/Σw in the signal's units (docs/model.md §3).
    """
    x = np.moveaxis(np.asarray(x, dtype=np.float64), axis, -1)
    n = x.shape[-1]
    n_fft = n if n_fft is None else int(n_fft)
    if n_fft < n:
        raise ValueError(f"n_fft ({n_fft}) is shorter than the window ({n} samples)")
    w = _window(window, n)
    xw = (x - x.mean(axis=-1, keepdims=True)) * w
    spec = np.fft.rfft(xw, n=n_fft, axis=-1)
    amp = 2.0 * np.abs(spec) / w.sum()
    f = np.fft.rfftfreq(n_fft, 1.0 / fs_hz)
    return f, np.moveaxis(amp, -1, axis), np.moveaxis(np.angle(spec), -1, axis)


def interpolate_peak(spec: np.ndarray, k: np.ndarray, window: str = "rect",
                     n: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Barycenter interpolation of a DFT peak: (δ in bins, |X| at the true peak, phase).

    The core routine (thesis eqs. 5.1-5.4). `spec` is the complex DFT (..., N or N/2+1) along
    the last axis, `k` integer peak bins of shape (...) or (..., P) with 1 ≤ k ≤ len−2.
    `n` is the DFT length N (for the rectangular phase factor (N−1)/N; default: 2(len−1),
    the length of an rfft). Returns arrays of k's shape; the magnitude is in |X| units
    (divide by Σw/2 for a real signal's amplitude, by Σw for a complex exponential's).
    """
    k = np.asarray(k)
    squeeze = k.ndim == spec.ndim - 1
    kk = k[..., None] if squeeze else k
    if n is None:
        n = 2 * (spec.shape[-1] - 1)
    pk = np.take_along_axis(spec, kk, axis=-1)
    a_l = np.abs(np.take_along_axis(spec, kk - 1, axis=-1))
    a_r = np.abs(np.take_along_axis(spec, kk + 1, axis=-1))
    a_p = np.abs(pk)
    left = a_l > a_r
    a_n = np.where(left, a_l, a_r)
    sign = np.where(left, -1.0, 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        if window == "rect":
            # Barycenter with the Dirichlet kernel of length N (|W(d)| = |sin πd / sin(πd/N)|):
            # with r = A_n/A_k and a = π/N, tan(a|δ|) = r sin a / (1 + r cos a). As N → ∞
            # this is the printed |δ| = A_n/(A_n + A_k) (thesis eq. 5.1; the two differ by
            # < 2e-8 relative at N = 512) and it is exact for a complex exponential.
            a = np.pi / n
            r = a_n / a_p
            d = np.arctan2(r * np.sin(a), 1.0 + r * np.cos(a)) / a
        elif window == "hann":
            alpha = a_n / a_p
            d = np.clip((2.0 * alpha - 1.0) / (alpha + 1.0), 0.0, 1.0)
        else:
            raise ValueError(f"window must be one of {WINDOWS}, got {window!r}")
        d = np.where(np.isfinite(d), d, 0.0)
        delta = sign * d
        if window == "rect":
            # A = A_k πδ / sin πδ (thesis eq. 5.3) with the finite-N kernel: N sin(πδ/N)/sin πδ.
            small = np.abs(delta) < 1e-12
            ratio = np.where(small, 1.0, n * np.sin(a * delta)
                             / np.where(small, 1.0, np.sin(np.pi * delta)))
            mag = a_p * ratio
            phase = np.angle(pk) - np.pi * delta * (n - 1) / n
        else:
            # np.sinc(δ) = sin(πδ)/(πδ): A = A_k (1 − δ²) πδ / sin πδ.
            mag = a_p * (1.0 - delta**2) / np.sinc(delta)
            phase = np.angle(pk) - np.pi * delta
    phase = np.angle(np.exp(1j * phase))  # wrap to (−π, π]
    if squeeze:
        return delta[..., 0], mag[..., 0], phase[..., 0]
    return delta, mag, phase


def _dtft_peak(xw: np.ndarray, k: np.ndarray, n_fft: int, iterations: int = 8
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Maximise |DTFT| of the windowed rows `xw` (..., L) within ±1 bin of `k` (...).

    Used when the window is zero-padded (L < N): there the N-point barycenter formulas do
    not hold, but the DTFT peak is still exact for a complex exponential. Newton's method on
    P(ν) = |X(ν)|², X(ν) = Σ_n x_n e^{−j2πνn/N}, from the parabola through |X| at the bins
    k − 1, k, k + 1: P' and P'' come from the same exponentials as X (X' and X'' weight the
    samples by −jω_n and −ω_n²), so each step costs one DTFT evaluation where a bracketing
    search needs dozens; steps are limited to a quarter bin and to [k − 1, k + 1], and where
    P is not concave the step goes uphill by a quarter bin. Returns (δ in bins of N, |X|,
    phase).
    """
    w = 2.0 * np.pi * np.arange(xw.shape[-1]) / n_fft  # rad per bin of ν, per sample

    def dtft(nu: np.ndarray) -> np.ndarray:
        return np.einsum("...n,...n->...", xw, np.exp(-1j * nu[..., None] * w))

    kf = k.astype(np.float64)
    a_l, a_p, a_r = (np.abs(dtft(kf + s)) for s in (-1.0, 0.0, 1.0))
    den = a_l - 2.0 * a_p + a_r
    with np.errstate(divide="ignore", invalid="ignore"):
        p = np.where(den < 0, 0.5 * (a_l - a_r) / den, 0.0)
    nu = kf + np.clip(np.nan_to_num(p), -0.5, 0.5)
    for _ in range(iterations):
        xe = xw * np.exp(-1j * nu[..., None] * w)
        x0 = xe.sum(axis=-1)
        x1 = -1j * (xe @ w)
        x2 = -(xe @ (w * w))
        d1 = 2.0 * np.real(np.conj(x0) * x1)
        d2 = 2.0 * np.real(np.conj(x1) * x1 + np.conj(x0) * x2)
        with np.errstate(divide="ignore", invalid="ignore"):
            step = np.where(d2 < 0, -d1 / d2, 0.25 * np.sign(d1))
        step = np.clip(np.nan_to_num(step), -0.25, 0.25)
        nu = np.clip(nu + step, kf - 1.0, kf + 1.0)
        if np.all(np.abs(step) < 1e-13):
            break
    x_peak = dtft(nu)
    # Phase of a cosine at the first sample: the window's own phase at d = 0 is zero.
    return nu - k, np.abs(x_peak), np.angle(x_peak)


@dataclass(frozen=True)
class Harmonics:
    """First K harmonics of every signal: arrays (..., K) except `too_short` (...)."""

    freq_hz: np.ndarray
    amplitude: np.ndarray
    phase_rad: np.ndarray
    too_short: np.ndarray
    resolution_hz: float
    n_fft: int
    window: str

    @property
    def f0_hz(self) -> np.ndarray:
        return self.freq_hz[..., 0]

    @property
    def a0(self) -> np.ndarray:
        return self.amplitude[..., 0]

    @property
    def phi0(self) -> np.ndarray:
        return self.phase_rad[..., 0]


def interpolated_fft(x: np.ndarray, fs_hz: float, *, n_fft: int | None = None,
                     window: str = "rect", fmin_hz: float = 50.0, harmonics: int = 1,
                     min_cycles: float = 3.0, axis: int = -1) -> Harmonics:
    """Frequency (Hz), amplitude (signal units) and phase (rad, at the first sample of the
    window, cosine phase) of the first `harmonics` harmonics (thesis eqs. 5.1-5.4).

    The first harmonic is the largest spectral peak at or above `fmin_hz` (so that a slow
    drift is never taken for it); harmonic h is the largest of the three bins nearest to
    h·f1, interpolated the same way. Vectorized over every axis except `axis` (samples).
    A window shorter than `min_cycles` periods of its first harmonic is flagged `too_short`
    and its values are NaN: its resolution fs/L cannot resolve the peak.
    """
    x = np.moveaxis(np.asarray(x, dtype=np.float64), axis, -1)
    n = x.shape[-1]
    n_fft = n if n_fft is None else int(n_fft)
    if n_fft < n:
        raise ValueError(f"n_fft ({n_fft}) is shorter than the window ({n} samples); "
                         "pass a longer FFT or a shorter --window-ms")
    if n < 4:
        raise ValueError(f"window too short for an FFT: {n} samples")
    w = _window(window, n)
    xw = (x - x.mean(axis=-1, keepdims=True)) * w
    spec = np.fft.rfft(xw, n=n_fft, axis=-1)
    mag = np.abs(spec)
    n_bins = mag.shape[-1]
    k_min = max(1, int(np.ceil(fmin_hz * n_fft / fs_hz)))
    if k_min > n_bins - 2:
        raise ValueError(f"fmin_hz = {fmin_hz} is above the highest usable bin at fs = "
                         f"{fs_hz} Hz, N = {n_fft}")
    k1 = k_min + np.argmax(mag[..., k_min:n_bins - 1], axis=-1)
    padded = n < n_fft

    def peak(kb: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if padded:
            return _dtft_peak(xw, kb, n_fft)
        return interpolate_peak(spec, kb, window, n_fft)

    d1, m1, p1 = peak(k1)
    f1 = (k1 + d1) * fs_hz / n_fft
    ks = [k1]
    ds, ms, ps = [d1], [m1], [p1]
    for h in range(2, harmonics + 1):
        centre = np.rint(h * f1 * n_fft / fs_hz).astype(np.int64)
        cand = np.clip(centre[..., None] + np.array([-1, 0, 1]), 1, n_bins - 2)
        best = np.argmax(np.take_along_axis(mag, cand, axis=-1), axis=-1)
        kh = np.take_along_axis(cand, best[..., None], axis=-1)[..., 0]
        d, m, p = peak(kh)
        ks.append(kh)
        ds.append(d)
        ms.append(m)
        ps.append(p)
    k = np.stack(ks, axis=-1)
    freq = (k + np.stack(ds, axis=-1)) * fs_hz / n_fft
    amp = 2.0 * np.stack(ms, axis=-1) / w.sum()
    phase = np.stack(ps, axis=-1)
    too_short = f1 * n / fs_hz < min_cycles
    for arr in (freq, amp, phase):
        arr[too_short] = np.nan
    return Harmonics(freq, amp, phase, too_short, fs_hz / n, n_fft, window)
