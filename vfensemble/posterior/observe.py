"""What the estimator sees: the camera model on an ensemble, and the summary features of a
waveform (the six visible edges y^α_i of thesis 4.1/5.1, in cm).

Camera (thesis 5.1, the clinical system: 2000 frames/s, a glottal length of about 256 px):
per member, the first frame at its drawn time after the start from rest (the onset and a
random phase, resolved to the simulation's output step), `frames` frames at the frame
rate, Gaussian segmentation noise of `noise_px` rms, quantized to the member's pixel
(glottal length / pixels), written back in cm.

Features (`FEATURES`, 65 per waveform), all from the first harmonic of the glottal
opening g(t) = mean_i (y^R_i − y^L_i) as the reference, so that the random start phase and
the camera's scale drop out where they should:

- log f0 of g (interpolated FFT, thesis eqs. 5.1-5.4) and log of its first-harmonic
  amplitude |G1| (cm);
- per channel c and harmonic h = 1..3, the complex amplitude of the least-squares harmonic
  fit at h·f0 divided by |G1| e^{i h φ_G1} (real and imaginary parts): amplitude ratios
  and phases relative to the opening, what left/right and anterior/posterior asymmetry
  change (eqs. 5.11-5.13);
- per channel the mean position / |G1|, the rms of what the harmonic fit leaves / |G1|
  (irregularity, noise), the channel's own f0 minus g's (Hz/f0: a fold that vibrates at
  its own frequency), the log peak-to-peak / |G1|;
- per segment the fraction of frames closed (y^R − y^L below 2 % of its largest value).
"""

from __future__ import annotations

import numpy as np

from .prior import Camera

HARMONICS = 3
CHANNELS = ("left_ventral", "left_medial", "left_dorsal", "right_ventral", "right_medial",
            "right_dorsal")


def _feature_names() -> tuple[str, ...]:
    names = ["log_f0", "log_g1"]
    for c in CHANNELS:
        for h in range(1, HARMONICS + 1):
            names += [f"{c}_h{h}_re", f"{c}_h{h}_im"]
    for what in ("offset", "resid", "df0", "log_ptp"):
        names += [f"{c}_{what}" for c in CHANNELS]
    names += [f"closed_{s}" for s in ("ventral", "medial", "dorsal")]
    return tuple(names)


FEATURES = _feature_names()


def camera_frames(fine: np.ndarray, fine_fs_hz: float, camera: Camera, glottal_px: np.ndarray,
                  noise_px: np.ndarray, start_ms: np.ndarray, rng: np.random.Generator
                  ) -> np.ndarray:
    """Frames (N, frames, C) in cm of finely sampled edges `fine` (N, samples, C) whose
    first sample is the start from rest (module docstring)."""
    step = int(round(fine_fs_hz / camera.frame_rate_hz))
    first = np.rint(np.asarray(start_ms) * fine_fs_hz / 1000.0).astype(np.int64)
    idx = first[:, None] + step * np.arange(camera.frames)[None, :]
    if idx.max() >= fine.shape[1]:
        raise ValueError(f"camera: the edges hold {fine.shape[1]} samples, the frames need "
                         f"{idx.max() + 1}")
    y = np.take_along_axis(fine, idx[:, :, None], axis=1)
    px_cm = camera.glottal_length_cm / np.asarray(glottal_px, dtype=np.float64)
    noise = np.asarray(noise_px, dtype=np.float64)[:, None, None]
    noisy = y / px_cm[:, None, None] + noise * rng.standard_normal(y.shape)
    return np.rint(noisy) * px_cm[:, None, None]


def features(x: np.ndarray, fs_hz: float) -> np.ndarray:
    """The summary features (N, len(FEATURES)) of waveforms x (N, L, 6) in cm (module
    docstring); rows of a waveform without a first harmonic hold NaN."""
    with np.errstate(all="ignore"):
        return _features(np.asarray(x, dtype=np.float64), fs_hz)


def _features(x: np.ndarray, fs_hz: float) -> np.ndarray:
    from ..analysis import interpolated_fft

    _, length, c = x.shape
    if c != len(CHANNELS):
        raise ValueError(f"features: expected {len(CHANNELS)} channels, got {c}")
    nseg = c // 2
    gap = (x[..., nseg:] - x[..., :nseg]).mean(axis=-1)  # (N, L) the opening
    hg = interpolated_fft(gap, fs_hz, axis=-1)
    f0 = hg.freq_hz[..., 0]
    f0_safe = np.where(np.isfinite(f0), f0, 100.0)
    t = np.arange(length) / fs_hz
    w = 2.0 * np.pi * f0_safe[:, None] * t[None, :]  # (N, L)
    basis = [np.ones_like(w)]
    for h in range(1, HARMONICS + 1):
        basis += [np.cos(h * w), np.sin(h * w)]
    b = np.stack(basis, axis=-1)  # (N, L, 1 + 2H)
    gram = np.einsum("nli,nlj->nij", b, b)
    coef = np.linalg.solve(gram, np.einsum("nli,nlc->nic", b, x))  # (N, 1 + 2H, C)
    coef_g = np.linalg.solve(gram, np.einsum("nli,nl->ni", b, gap)[..., None])[..., 0]
    fit = np.einsum("nli,nic->nlc", b, coef)
    # x ≈ a cos + b sin = Re[(a − i b) e^{iωt}]: the complex amplitude a − i b.
    cplx = coef[:, 1::2, :] - 1j * coef[:, 2::2, :]  # (N, H, C)
    g1 = coef_g[:, 1] - 1j * coef_g[:, 2]  # (N,)
    mag = np.maximum(np.abs(g1), 1e-9)
    rot = (g1 / mag)[:, None] ** np.arange(1, HARMONICS + 1)[None, :]  # (N, H)
    rel = cplx / (mag[:, None, None] * rot[:, :, None])  # (N, H, C)
    hc = interpolated_fft(x, fs_hz, axis=-2).freq_hz[..., 0]  # (N, C) each channel's f0
    closed = (np.moveaxis(x[..., nseg:] - x[..., :nseg], -1, -2)
              <= 0.02 * np.maximum((x[..., nseg:] - x[..., :nseg]).max(axis=1), 1e-12)[
                  ..., None]).mean(axis=-1)  # (N, nseg)
    cols = [np.log(f0_safe)[:, None], np.log(mag)[:, None]]
    for ch in range(c):
        for h in range(HARMONICS):
            cols += [rel[:, h, ch].real[:, None], rel[:, h, ch].imag[:, None]]
    cols.append(coef[:, 0, :] / mag[:, None])
    cols.append(np.sqrt(np.mean((x - fit) ** 2, axis=1)) / mag[:, None])
    cols.append(np.nan_to_num((hc - f0_safe[:, None]) / f0_safe[:, None]))
    cols.append(np.log(np.maximum(np.ptp(x, axis=1), 1e-9) / mag[:, None]))
    cols.append(closed)
    out = np.concatenate(cols, axis=1)
    # No first harmonic: no f0, or an opening that does not move (below 1e-6 cm).
    out[~np.isfinite(f0) | (np.abs(g1) < 1e-6)] = np.nan
    return out


def mirror(x: np.ndarray) -> np.ndarray:
    """The waveform (..., L, 6) of the mirrored larynx (left and right folds exchanged):
    y^L_i → −y^R_i, y^R_i → −y^L_i. Its (Q_lr, Q_ap) are those of the original."""
    nseg = x.shape[-1] // 2
    return -np.concatenate([x[..., nseg:], x[..., :nseg]], axis=-1)


def mirror_features(f: np.ndarray) -> np.ndarray:
    """`features(mirror(x))` from `features(x)` (N, F): the opening is unchanged, the left
    and right channels' entries exchange, harmonic amplitudes and offsets change sign."""
    idx = {name: i for i, name in enumerate(FEATURES)}
    out = f.copy()
    nseg = len(CHANNELS) // 2
    for a, b in zip(CHANNELS[:nseg], CHANNELS[nseg:], strict=True):
        for suffix, sign in ([(f"_h{h}_{p}", -1.0) for h in range(1, HARMONICS + 1)
                              for p in ("re", "im")]
                             + [("_offset", -1.0), ("_resid", 1.0), ("_df0", 1.0),
                                ("_log_ptp", 1.0)]):
            ia, ib = idx[a + suffix], idx[b + suffix]
            out[:, ia] = sign * f[:, ib]
            out[:, ib] = sign * f[:, ia]
    return out
