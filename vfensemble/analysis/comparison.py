"""The thesis' error variables between an experimental and a model waveform set
(docs/model.md §4, thesis chapter 4), after alignment (docs/model.md §3).

Over the channels (α, i) (six for the seven-mass model):

- f̃ = (1/C) Σ_α Σ_i ([f0^α_i]_exp − [f0^α_i]_model), first-harmonic frequencies (Hz) by the
  interpolated FFT (thesis eqs. 5.1-5.4);
- h̃^α_i = [h^α_i]_exp − [h^α_i]_model, h the mean peak-to-peak over complete cycles (thesis
  eq. 4.6), in the waveform's units;
- Ã^α_i = [A0^α_i]_exp − [A0^α_i]_model, first-harmonic amplitudes, same units.

The model may be one waveform set (samples, channels) or a batch (members, samples,
channels): the alignment and spectra are vectorized, the cycle segmentation for h runs per
member.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..waveform import Waveform
from .alignment import align
from .cycles import cycle_boundaries
from .cycles import mean_peak_to_peak as _h
from .spectra import interpolated_fft


def _as_array(x: Waveform | np.ndarray, fs_hz: float | None) -> tuple[np.ndarray, float]:
    if isinstance(x, Waveform):
        return np.asarray(x.data, dtype=np.float64), float(x.fs_hz)
    if fs_hz is None:
        raise ValueError("fs_hz is required when passing arrays")
    return np.asarray(x, dtype=np.float64), float(fs_hz)


def peak_to_peak_h(data: np.ndarray, fs_hz: float, f0_hz: float) -> np.ndarray:
    """h per channel (docs/model.md, eq. 4.6) of `data` (samples, channels), cycles at the minima of
    the summed channel (cycles of length 1/f0); NaN when fewer than one complete cycle."""
    data = np.asarray(data, dtype=np.float64)
    # Cycle reference: the channel with the largest excursion, sign-corrected so that its
    # minima are the closures of either fold (left edges are negative).
    ref = np.argmax(np.ptp(data, axis=0))
    ref_sig = data[:, ref] if np.mean(data[:, ref]) >= 0 else -data[:, ref]
    b = cycle_boundaries(ref_sig, fs_hz, f0_hz)
    return _h(data, b)


def error_variables(exp: Waveform | np.ndarray, model: Waveform | np.ndarray,
                    fs_hz: float | None = None, *, n_fft: int | None = None,
                    window: str = "rect", fmin_hz: float = 50.0, max_lag: int | None = None,
                    aligned: bool = True, peak_fraction: float = 0.2) -> dict[str, Any]:
    """The thesis' error variables f̃ (Hz), h̃ and Ã per channel (docs/model.md §4).

    Experiment minus model, after aligning the model onto the experiment with one delay for
    all channels (docs/model.md §3).

    Args:
        exp: (samples, channels) array or a `Waveform`.
        model: (samples, channels), (members, samples, channels) or a `Waveform`, at the
            experiment's sampling rate and in its units.
        fs_hz: Sampling rate (Hz); needed when neither input is a `Waveform`.
        n_fft: Crop or zero-pad the compared window to this length (128 in the thesis'
            coarse stage, 512 in the fine one); None: the common samples as they are.
        window: "rect" (the thesis' interpolated FFT) or "hann".
        fmin_hz: Lowest fundamental searched (Hz).
        max_lag: Largest alignment delay (samples); None: a quarter of the shorter signal.
        aligned: Align first (False: compare from sample 0).
        peak_fraction: As in `align`: the first correlation peak above this fraction of
            the largest (0: the largest correlation).

    Returns:
        Arrays with the model's leading shape (...): `f_tilde_hz` (...), `h_tilde`
        (..., C) and `a_tilde` (..., C) in the waveform's units, `delay_ms` (...), and
        the features of both sides (`exp_f0_hz`, `exp_a0`, `exp_h`, `model_f0_hz`,
        `model_a0`, `model_h`).

    Raises:
        ValueError: Different sampling rates or channel counts, an experiment that is not
            2-D, or signals too short to align.
    """
    xe, fs_e = _as_array(exp, fs_hz)
    xm, fs_m = _as_array(model, fs_hz if fs_hz is not None else fs_e)
    if abs(fs_e - fs_m) > 1e-9 * fs_e:
        raise ValueError(f"sampling rates differ: exp {fs_e} Hz, model {fs_m} Hz")
    fs = fs_e
    if xe.ndim != 2:
        raise ValueError(f"exp must be (samples, channels), got shape {xe.shape}")
    if xm.shape[-1] != xe.shape[-1]:
        raise ValueError(f"channel counts differ: exp {xe.shape[-1]}, model {xm.shape[-1]}")
    if aligned:
        al = align(xe, xm, fs, max_lag=max_lag, peak_fraction=peak_fraction)
        e_w, m_w, delay_ms = al.exp, al.model, al.delay_ms
    else:
        n = min(xe.shape[0], xm.shape[-2])
        e_w = np.broadcast_to(xe[:n], xm.shape[:-2] + (n, xe.shape[-1]))
        m_w = xm[..., :n, :]
        delay_ms = np.zeros(xm.shape[:-2])
    if n_fft is not None and e_w.shape[-2] > n_fft:
        e_w, m_w = e_w[..., :n_fft, :], m_w[..., :n_fft, :]
    kw = dict(n_fft=n_fft, window=window, fmin_hz=fmin_hz, axis=-2)
    he = interpolated_fft(e_w, fs, **kw)
    hm = interpolated_fft(m_w, fs, **kw)
    lead = m_w.shape[:-2]
    flat_e = e_w.reshape((-1,) + e_w.shape[-2:])
    flat_m = m_w.reshape((-1,) + m_w.shape[-2:])
    f0e = he.f0_hz.reshape(-1, e_w.shape[-1])
    f0m = hm.f0_hz.reshape(-1, m_w.shape[-1])
    h_e = np.stack([peak_to_peak_h(a, fs, float(np.nanmedian(f))) for a, f in
                    zip(flat_e, f0e, strict=True)]).reshape(lead + (e_w.shape[-1],))
    h_m = np.stack([peak_to_peak_h(a, fs, float(np.nanmedian(f))) for a, f in
                    zip(flat_m, f0m, strict=True)]).reshape(lead + (m_w.shape[-1],))
    return {
        "f_tilde_hz": np.mean(he.f0_hz - hm.f0_hz, axis=-1),
        "h_tilde": h_e - h_m,
        "a_tilde": he.a0 - hm.a0,
        "delay_ms": delay_ms,
        "exp_f0_hz": he.f0_hz, "exp_a0": he.a0, "exp_h": h_e,
        "model_f0_hz": hm.f0_hz, "model_a0": hm.a0, "model_h": h_m,
        "window_samples": int(e_w.shape[-2]),
    }
