"""The per-channel summary of a simulation: first-harmonic frequency and amplitude
(interpolated FFT, thesis eqs. 5.1-5.4) on the tail window, and whether vibration is
sustained (the tail window's peak-to-peak has not fallen below half the previous one's,
nor below an absolute floor)."""

from __future__ import annotations

from typing import Any

import numpy as np

SUSTAIN_RATIO = 0.5
SUSTAIN_FLOOR_CM = 1e-4


def tail_window(n_samples: int, fs_hz: float, window_ms: float = 256.0) -> int:
    """Samples in the analysis window: 256 ms, or the second half of shorter runs."""
    return int(min(round(window_ms * fs_hz / 1000.0), n_samples // 2))


def sustained_mask(edges: np.ndarray, fs_hz: float, window_ms: float = 20.0,
                   ratio: float = SUSTAIN_RATIO, floor_cm: float = SUSTAIN_FLOOR_CM
                   ) -> np.ndarray:
    """(..., samples, channels) -> (..., channels) bool: the last `window_ms` keeps at least
    `ratio` of the previous window's peak-to-peak and at least `floor_cm`."""
    w = max(2, min(int(round(window_ms * fs_hz / 1000.0)), edges.shape[-2] // 2))
    last = edges[..., -w:, :]
    prev = edges[..., -2 * w:-w, :]
    p_last = np.ptp(last, axis=-2)
    p_prev = np.ptp(prev, axis=-2)
    ok = (p_last >= ratio * p_prev) & (p_last >= floor_cm)
    return ok & np.all(np.isfinite(last), axis=-2)


def summarize(result, member: int = 0, window_ms: float = 256.0) -> dict[str, Any]:
    """summary.json content for one member of a SimulationResult."""
    from .analysis.spectra import interpolated_fft

    edges = result.edges[member]
    ps = result.ensemble.member(member)
    diverged = bool(result.diverged[member])
    n_win = tail_window(edges.shape[0], result.fs_hz, window_ms)
    channels: dict[str, Any] = {}
    tail = edges[-n_win:]
    finite = np.all(np.isfinite(tail))
    sus = sustained_mask(edges[None], result.fs_hz)[0] if not diverged else np.zeros(
        len(result.channels), bool)
    if finite and n_win >= 8:
        n_fft = max(512, int(2 ** np.ceil(np.log2(n_win))))
        h = interpolated_fft(tail.T, result.fs_hz, n_fft=n_fft)
        f0, a0 = h.f0_hz, h.a0
    else:
        f0 = a0 = np.full(len(result.channels), np.nan)
    for c, name in enumerate(result.channels):
        channels[name] = {
            "f0_hz": _num(f0[c]),
            "amplitude_cm": _num(a0[c]),
            "peak_to_peak_cm": _num(np.ptp(tail[:, c])) if finite else None,
            "sustained": bool(sus[c]),
        }
    regime, lr = None, None
    if n_win >= 16:
        from .analysis.regimes import classify_regimes

        reg = classify_regimes(tail[None], result.fs_hz, np.array([diverged]))
        regime, lr = str(reg.regime[0]), str(reg.lr_ratio[0])
    return {
        "channels": channels,
        "regime": regime,
        "lr_ratio": lr,
        "diverged": diverged,
        "diverged_at_ms": _num(result.diverged_at_ms[member]) if diverged else None,
        "window_ms": n_win * 1000.0 / result.fs_hz,
        "dt_ms": result.dt_ms,
        "fs_hz": result.fs_hz,
        "duration_ms": float(result.time_ms[-1] + 1000.0 / result.fs_hz),
        "parameters": ps.to_dict(),
    }


def _num(x: Any) -> float | None:
    x = float(x)
    return x if np.isfinite(x) else None
