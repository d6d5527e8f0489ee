"""The per-channel summary of a simulation: first-harmonic frequency and amplitude
(interpolated FFT, thesis eqs. 5.1-5.4) on the tail window, whether each channel's vibration
is sustained over it (`analysis.regimes.sustained`, the project's one definition), and the
regime of the window. A run too short for a quantity gives it as null with the reason
under `unavailable` (a regime needs 16 samples and 4 cycles, `sustained` 16 samples, an
FFT 3 cycles)."""

from __future__ import annotations

from typing import Any

import numpy as np


def tail_window(n_samples: int, fs_hz: float, window_ms: float = 256.0) -> int:
    """Samples in the analysis window: 256 ms, or the second half of shorter runs."""
    return int(min(round(window_ms * fs_hz / 1000.0), n_samples // 2))


def summarize(result, member: int = 0, window_ms: float = 256.0) -> dict[str, Any]:
    """summary.json content for one member of a SimulationResult."""
    from ..analysis.regimes import MIN_SAMPLES, UNAVAILABLE, classify_regimes, sustained
    from ..analysis.spectra import interpolated_fft

    edges = result.edges[member]
    ps = result.ensemble.member(member)
    diverged = bool(result.diverged[member])
    n_win = tail_window(edges.shape[0], result.fs_hz, window_ms)
    channels: dict[str, Any] = {}
    tail = edges[-n_win:]
    finite = np.all(np.isfinite(tail))
    unavailable: dict[str, str] = {}
    n_ch = len(result.channels)
    sus: list[bool | None]
    if n_win >= MIN_SAMPLES:
        # One channel at a time: (channels, samples, 1).
        sus = [bool(v) for v in sustained(tail.T[:, :, None], np.full(n_ch, diverged))]
    else:  # thirds of a few samples say nothing about a decay
        sus = [None] * n_ch
        unavailable["sustained"] = (f"the tail window holds {n_win} samples "
                                    f"(need {MIN_SAMPLES})")
    f0 = a0 = np.full(n_ch, np.nan)
    if finite and n_win >= 8:
        n_fft = max(512, int(2 ** np.ceil(np.log2(n_win))))
        h = interpolated_fft(tail.T, result.fs_hz, n_fft=n_fft)
        f0, a0 = h.f0_hz, h.a0
        if np.any(h.too_short):
            unavailable["f0_hz"] = unavailable["amplitude_cm"] = (
                f"the {n_win * 1000.0 / result.fs_hz:g} ms tail window holds fewer than 3 "
                "cycles of the first harmonic (interpolated FFT)")
    elif finite:
        unavailable["f0_hz"] = unavailable["amplitude_cm"] = (
            f"the tail window holds {n_win} samples (need 8)")
    for c, name in enumerate(result.channels):
        channels[name] = {
            "f0_hz": _num(f0[c]),
            "amplitude_cm": _num(a0[c]),
            "peak_to_peak_cm": _num(np.ptp(tail[:, c])) if finite else None,
            "sustained": sus[c],
        }
    regime, lr = None, None
    if n_win >= 1:
        reg = classify_regimes(tail[None], result.fs_hz, np.array([diverged]))
        regime, lr = str(reg.regime[0]), str(reg.lr_ratio[0])
        if reg.code[0] == UNAVAILABLE:
            regime, lr = None, None
            unavailable["regime"] = (
                f"the tail window holds {n_win} samples (need {MIN_SAMPLES})"
                if n_win < MIN_SAMPLES else
                f"the tail window holds fewer than 4 cycles "
                f"({n_win * 1000.0 / result.fs_hz:g} ms)")
    else:
        unavailable["regime"] = f"the tail window holds {n_win} samples (need {MIN_SAMPLES})"
    return {
        "channels": channels,
        "regime": regime,
        "lr_ratio": lr,
        "unavailable": unavailable,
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
