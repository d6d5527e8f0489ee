"""Measurement noise of edge waveforms, and a periodicity test that allows for it.

A camera sees the edges with segmentation noise (the shipped twins: 1 pixel rms plus pixel
quantization). The noise is white up to the Nyquist frequency, whereas the vibration puts its
power into a few spectral lines (the harmonics of f0, aliased where they pass fs/2) and, when
irregular, into a broadened low-frequency band.

- `noise_floor`: σ per channel from the median of the Hann periodogram over the bins above
  the drift (DC and the main lobe, bins 0-2) and below Nyquist. For white noise of variance
  σ² every bin's power |X_k|² is exponential with mean σ² Σw², so its median is ln 2 σ² Σw²;
  the lines of a vibration occupy a minority of the bins and leave the median to the noise.
  On a noise-free simulation the estimate is the leakage between the lines (1e-5 to 3e-3 cm
  on the shipped sets); on a broadband irregular orbit it includes that orbit's continuum.
- `periodic_residual`: the ratio of the residual variance of the best periodic fit (an offset
  and `harmonics` harmonics of one fundamental, aliased harmonics included, the fundamental
  refined by least squares, the fit shared by the member's channels) to the variance of white
  noise read off the same residual's periodogram median. A periodic orbit plus white noise
  leaves a white residual: ratio ≈ 1 (relative spread ≈ 1.4/√(bins × channels)). Anything
  the periodic model cannot follow (a subharmonic pattern, intermittent bursts, a drifting
  f0) stays in the residual as lines or a coloured band, which raise its variance above its
  median level: ratio > 1.
"""

from __future__ import annotations

import numpy as np

_LN2 = float(np.log(2.0))


def _hann(n: int) -> np.ndarray:
    return 0.5 - 0.5 * np.cos(2.0 * np.pi * np.arange(n) / n)


def _hann_spectrum(x: np.ndarray) -> np.ndarray:
    """The DFT (..., samples // 2 + 1) of each row of `x` (..., samples), mean removed,
    Hann window (periodic) applied: the periodogram `noise_floor` reads."""
    return np.fft.rfft((x - x.mean(axis=-1, keepdims=True)) * _hann(x.shape[-1]), axis=-1)


def _median_noise_var(x: np.ndarray, band: tuple[float, float] = (0.0, 1.0),
                      spec: np.ndarray | None = None) -> np.ndarray:
    """White-noise variance of the rows of `x` (..., samples) from the periodogram median
    over the bins of `band` (fractions of the Nyquist frequency); `spec`: their
    `_hann_spectrum` where the caller has it."""
    n = x.shape[-1]
    w = _hann(n)
    if spec is None:
        spec = _hann_spectrum(x)
    power = (spec.real**2 + spec.imag**2)[..., 3:-1]
    k = power.shape[-1]
    if k < 8:
        return np.zeros(x.shape[:-1])
    power = power[..., int(band[0] * k):max(int(band[1] * k), int(band[0] * k) + 1)]
    return np.median(power, axis=-1) / (_LN2 * float(np.sum(w * w)))


def noise_floor(x: np.ndarray, axis: int = -2) -> np.ndarray:
    """σ of white measurement noise (the signal's units) along `axis` (samples) of `x`;
    the result has `x`'s shape without that axis. Zero for windows under 22 samples, where
    the periodogram has too few bins to tell noise from lines."""
    x = np.moveaxis(np.asarray(x, dtype=np.float64), axis, -1)
    return np.sqrt(_median_noise_var(x))


def noise_floor_spectrum(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """`noise_floor` of the rows of `x` (..., samples) (the last axis is the samples) and
    the Hann spectrum it was read from, (..., samples // 2 + 1) complex (mean removed,
    periodic Hann window, numpy's DFT convention): one FFT for callers that need both."""
    x = np.asarray(x, dtype=np.float64)
    spec = _hann_spectrum(x)
    return np.sqrt(_median_noise_var(x, spec=spec)), spec


def whiteness(x: np.ndarray, axis: int = -2) -> np.ndarray:
    """The noise floor of the upper half of the band over that of the lower half, per
    channel (`x`'s shape without `axis`): ≈ 1 for white noise (relative spread ≈ 0.1 at 512
    samples), well below 1 where the floor is the continuum of an irregular orbit (0.2-0.3
    on the noise-free nominal set, H2, N4 and U1)."""
    x = np.moveaxis(np.asarray(x, dtype=np.float64), axis, -1)
    lo = _median_noise_var(x, (0.0, 0.5))
    hi = _median_noise_var(x, (0.5, 1.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(lo > 0, np.sqrt(hi / lo), 0.0)


def _fit(x: np.ndarray, f_hz: np.ndarray, fs_hz: float, harmonics: int
         ) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares periodic fits of `x` (samples, channels) at each of the fundamentals
    `f_hz` (G,): (residual sum of squares over channels (G,), residuals of the best (N, C))."""
    n = x.shape[0]
    phase = (2.0 * np.pi / fs_hz) * (np.arange(n)[:, None] * np.arange(1, harmonics + 1))
    rss = np.empty(len(f_hz))
    best, best_res = np.inf, x
    for g, f in enumerate(f_hz):  # 2-D products: BLAS (a stacked matmul is not)
        arg = f * phase
        a = np.concatenate([np.ones((n, 1)), np.cos(arg), np.sin(arg)], axis=1)
        ata = a.T @ a
        # A tiny ridge keeps the normal equations solvable where two aliased harmonics
        # coincide.
        ata[np.diag_indices_from(ata)] += 1e-10 * np.trace(ata)
        res = x - a @ np.linalg.solve(ata, a.T @ x)
        rss[g] = float(np.sum(res * res))
        if rss[g] < best:
            best, best_res = rss[g], res
    return rss, best_res


def periodic_residual(x: np.ndarray, fs_hz: float, f_hz: float, harmonics: int | None = None,
                      search: float = 0.005) -> tuple[np.ndarray, np.ndarray, float]:
    """The periodic fit of one member `x` (samples, channels) with its fundamental within
    `f_hz`·(1 ± `search`) (module docstring): (residual variance per channel, corrected for
    the fitted parameters (C,); the white-noise variance of the residual per channel (C,);
    the refined fundamental in Hz). `harmonics` defaults to min(32, samples // 16); the
    excess ratio is the sum of the first over the sum of the second."""
    x = np.asarray(x, dtype=np.float64)
    n = x.shape[0]
    h = max(1, min(32, n // 16)) if harmonics is None else int(harmonics)
    # Coarse grid with three harmonics (a wide valley), then the full model on a fine grid,
    # then a parabola through the fine minimum and its neighbours.
    f = float(f_hz)
    for hh, half, points in ((min(3, h), search, 21), (h, 0.1 * search, 9)):
        grid = f * (1.0 + np.linspace(-half, half, points))
        rss, _ = _fit(x, grid, fs_hz, hh)
        i = int(np.argmin(rss))
        f = float(grid[i])
    step = float(grid[1] - grid[0])
    if 0 < i < len(grid) - 1:
        lo, mid, hi = rss[i - 1:i + 2]
        den = lo - 2.0 * mid + hi
        if den > 0:
            f += float(np.clip(0.5 * (lo - hi) / den, -1.0, 1.0)) * step
    _, res = _fit(x, np.array([f]), fs_hz, h)
    dof = (n - (2 * h + 1)) / n
    return np.var(res, axis=0) / dof, _median_noise_var(res.T), f
