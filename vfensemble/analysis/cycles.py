"""Cycle segmentation and per-cycle metrics of a waveform set.

Signals are (samples, channels) with the project's channel order (left fold first, then
right, each ventral..dorsal; docs/model.md §2: right fold positive, left negative). For
segment i the glottal gap is g_i = y^R_i − y^L_i (zero when the two edges are in contact,
where both equal the contact position) and the lateral excursions are e^R_i = y^R_i,
e^L_i = −y^L_i.

- Cycles: the fundamental period T0 = 1/f0 (interpolated FFT of the total gap Σ_i g_i, a
  glottal-area proxy) and the glottal closures: one boundary per cycle at the minimum of the
  total gap, minima at least 0.6 T0 apart.
- h (thesis eq. 4.6): h = (1/N_c) Σ_j [max_j − min_j], the mean peak-to-peak over the N_c
  complete cycles, per channel.
- Open/closed quotient per segment and cycle: the fraction of the cycle's samples with the
  gap above / at most `closed_fraction` × the gap's largest value [choice: 2 %, so that a
  calibrated experimental contour, whose gap never reaches exactly zero, still closes];
  contact fraction: the closed fraction of all samples of the complete cycles.
- Phase difference left/right per segment (degrees): φ(e^L_i) − φ(e^R_i) of the first
  harmonics, wrapped to (−180, 180]; positive when the left fold leads. Amplitude ratio
  A(e^L_i)/A(e^R_i).
- ASI and PAI as OpenHSV defines them, per cycle: ASI = min(max_L, max_R)/max(max_L, max_R),
  PAI = |argmax_L − argmax_R| / cycle length, with max_α the largest excursion e^α_i in the
  cycle; mean and standard deviation over the cycles.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import find_peaks

from .spectra import interpolated_fft


def _fold_pairs(channels: list[str]) -> list[tuple[str, int, int]]:
    """(segment name, left column, right column) for each segment."""
    n = len(channels) // 2
    if len(channels) != 2 * n or n == 0:
        raise ValueError(f"expected left and right channels, got {channels}")
    pairs = []
    for i in range(n):
        left, right = channels[i], channels[n + i]
        if not (left.startswith("left_") and right.startswith("right_")):
            raise ValueError(f"channel order must be left_* then right_*, got {channels}")
        pairs.append((left[len("left_"):], i, n + i))
    return pairs


def cycle_boundaries(total_gap: np.ndarray, fs_hz: float, f0_hz: float) -> np.ndarray:
    """Sample indices of the glottal closures: one minimum of `total_gap` per period."""
    g = np.asarray(total_gap, dtype=np.float64)
    if not np.isfinite(f0_hz) or f0_hz <= 0:
        return np.array([], dtype=np.int64)
    distance = max(1, int(0.6 * fs_hz / f0_hz))
    ptp = float(np.ptp(g))
    if ptp <= 0:
        return np.array([], dtype=np.int64)
    # Prominence keeps ripples inside the open phase from splitting a cycle.
    idx, _ = find_peaks(-g, distance=distance, prominence=0.1 * ptp)
    return idx.astype(np.int64)


def mean_peak_to_peak(x: np.ndarray, boundaries: np.ndarray) -> np.ndarray:
    """h of thesis eq. 4.6 for each column of `x` (samples, channels) over complete cycles."""
    x = np.asarray(x, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    if len(boundaries) < 2:
        return np.full(x.shape[1], np.nan)
    b = np.asarray(boundaries)
    # reduceat over [b_j, b_{j+1}): the last segment (after the last boundary) is dropped.
    mx = np.maximum.reduceat(x[b[0]:b[-1]], b[:-1] - b[0], axis=0)
    mn = np.minimum.reduceat(x[b[0]:b[-1]], b[:-1] - b[0], axis=0)
    return (mx - mn).mean(axis=0)


@dataclass(frozen=True)
class CycleMetrics:
    """Per-channel and per-segment cycle metrics of one waveform set."""

    f0_hz: float
    boundaries: np.ndarray
    h: dict[str, float]
    segments: dict[str, dict[str, float]]


def cycle_metrics(data: np.ndarray, fs_hz: float, channels: list[str], *,
                  f0_hz: float | None = None, closed_fraction: float = 0.02,
                  n_fft: int | None = None, window: str = "rect",
                  fmin_hz: float = 50.0) -> CycleMetrics:
    """Cycle metrics of `data` (samples, channels) in the file's units (module docstring)."""
    data = np.asarray(data, dtype=np.float64)
    pairs = _fold_pairs(channels)
    left = np.stack([-data[:, li] for _, li, _ in pairs], axis=1)   # excursions e^L
    right = np.stack([data[:, ri] for _, _, ri in pairs], axis=1)   # excursions e^R
    gap = right + left  # y^R − y^L
    total = gap.sum(axis=1)
    if f0_hz is None:
        f0_hz = float(interpolated_fft(total, fs_hz, n_fft=n_fft, window=window,
                                       fmin_hz=fmin_hz).f0_hz)
    b = cycle_boundaries(total, fs_hz, f0_hz)
    h_all = mean_peak_to_peak(data, b)
    h = {name: float(v) for name, v in zip(channels, h_all, strict=True)}
    spec_l = interpolated_fft(left, fs_hz, n_fft=n_fft, window=window, fmin_hz=fmin_hz, axis=0)
    spec_r = interpolated_fft(right, fs_hz, n_fft=n_fft, window=window, fmin_hz=fmin_hz,
                              axis=0)
    segments: dict[str, dict[str, float]] = {}
    for i, (seg, _, _) in enumerate(pairs):
        g = gap[:, i]
        # Closed: gap at most a fraction of its largest value (an incomplete closure whose gap
        # stays above that never counts as contact).
        closed = g <= closed_fraction * max(float(np.max(g)), 0.0)
        d_phi = np.angle(np.exp(1j * (spec_l.phi0[i] - spec_r.phi0[i])))
        out = {
            "phase_lr_deg": float(np.degrees(d_phi)),
            "amplitude_ratio_lr": float(spec_l.a0[i] / spec_r.a0[i]),
        }
        if len(b) >= 2:
            starts, stops = b[:-1], b[1:]
            oq, asi, pai = [], [], []
            for s, e in zip(starts, stops, strict=True):
                oq.append(1.0 - closed[s:e].mean())
                ml, mr = left[s:e, i], right[s:e, i]
                hi, lo = max(ml.max(), mr.max()), min(ml.max(), mr.max())
                asi.append(lo / hi if hi > 0 else np.nan)
                pai.append(abs(int(np.argmax(ml)) - int(np.argmax(mr))) / (e - s))
            out.update({
                "open_quotient": float(np.mean(oq)),
                "closed_quotient": float(1.0 - np.mean(oq)),
                "open_quotient_std": float(np.std(oq)),
                "contact_fraction": float(closed[b[0]:b[-1]].mean()),
                "asi": float(np.nanmean(asi)),
                "asi_std": float(np.nanstd(asi)),
                "pai": float(np.mean(pai)),
                "pai_std": float(np.std(pai)),
                "cycles": int(len(starts)),
            })
        else:
            out.update({k: float("nan") for k in (
                "open_quotient", "closed_quotient", "open_quotient_std", "contact_fraction",
                "asi", "asi_std", "pai", "pai_std")})
            out["cycles"] = 0
        segments[seg] = out
    return CycleMetrics(float(f0_hz), b, h, segments)
